//! ryolo-loadtest: an open-loop (fixed arrival rate) or closed-loop (N clients) load generator
//! for ryolo's HTTP and gRPC front ends, with HDR latency histograms, latency budgets that set
//! the exit code, and a capacity search. Latency is measured from each request's *scheduled*
//! start, so queueing in the client is not hidden (no coordinated omission). Rejections (429,
//! 504, errors) are counted apart, never mixed into the latency figures.

mod capacity;
mod lanes;
mod load;
mod memory;
mod report;
mod target;

use clap::{Parser, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq)]
pub(crate) enum Protocol {
    Http,
    Grpc,
}

#[derive(Parser, Debug, Clone)]
#[command(name = "ryolo-loadtest", version, about)]
pub(crate) struct Args {
    /// Server URL: http://HOST:PORT (HTTP port for --protocol http, gRPC port for grpc).
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// API key sent as `Authorization: Bearer KEY` (gRPC metadata alike).
    #[arg(long, env = "RYOLO_API_KEY", hide_env_values = true)]
    pub api_key: Option<String>,
    #[arg(long, value_enum, default_value = "http")]
    pub protocol: Protocol,
    /// KITTI-layout folder: frames are sent in turn (velodyne, image_2, calib).
    #[arg(long)]
    pub kitti: PathBuf,
    /// At most this many frames are loaded (and cycled).
    #[arg(long, default_value_t = 8)]
    pub frames: usize,
    /// Pipeline mode sent with each request.
    #[arg(long, default_value = "ryolo")]
    pub mode: String,
    /// Open loop: requests per second (requests start on schedule whatever the earlier did).
    #[arg(long, conflicts_with = "concurrency")]
    pub rate: Option<f64>,
    /// Closed loop: this many clients, each sending its next request when the last returned.
    #[arg(long)]
    pub concurrency: Option<usize>,
    /// Run time in seconds (bounded: the run always stops by itself).
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Stop after this many requests.
    #[arg(long)]
    pub max_requests: Option<u64>,
    /// Client-side timeout per request (also sent as the request's deadline).
    #[arg(long, default_value_t = 10_000)]
    pub timeout_ms: u64,
    /// Budget: 99th percentile of successful requests, ms.
    #[arg(long)]
    pub p99_ms: Option<f64>,
    /// Budget: share of requests that are not 200 (429s included), 0..1.
    #[arg(long)]
    pub max_error_rate: Option<f64>,
    /// Step the open-loop rate up (from --rate, x1.25 a step) and report the highest rate that
    /// stays within the budgets.
    #[arg(long)]
    pub find_capacity: bool,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write latency over time (each 200: scheduled start vs latency) as an SVG scatter plot.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Allow a target that is not a loopback address.
    #[arg(long)]
    pub allow_remote: bool,
    /// The server's /metrics URL: its resident memory (process_resident_memory_bytes) is
    /// sampled during the run and reported (a soak test's leak check).
    #[arg(long)]
    pub metrics_url: Option<String>,
    /// Seconds between memory samples.
    #[arg(long, default_value_t = 5.0)]
    pub sample_every: f64,
    /// Budget: growth of the server's resident memory over the run, MiB (last sample minus
    /// the first taken after the first tenth of the run, when allocators have warmed up).
    #[arg(long, requires = "metrics_url")]
    pub max_rss_growth_mb: Option<f64>,
    /// Load with several API keys at once: `NAME=RATE[,p99=MS][,errors=SHARE]`, repeated; each
    /// lane runs open loop at its rate with its own budgets (else the global ones) and report.
    #[arg(long = "lane", conflicts_with_all = ["rate", "concurrency", "find_capacity"])]
    pub lanes: Vec<lanes::Lane>,
    /// The keys of the lanes, by name, in the server's key file format (`name:key` a line);
    /// without it every lane sends --api-key.
    #[arg(long, requires = "lanes")]
    pub keys: Option<PathBuf>,
}

async fn main_async(args: Args) -> anyhow::Result<bool> {
    if !args.allow_remote && !target::is_loopback(&args.url) {
        anyhow::bail!(
            "{} is not a loopback address; pass --allow-remote to load another host",
            args.url
        );
    }
    args.mode
        .parse::<ryolo::api::Mode>()
        .map_err(|e| anyhow::anyhow!(e))?;
    if args.rate.is_none()
        && args.concurrency.is_none()
        && !args.find_capacity
        && args.lanes.is_empty()
    {
        anyhow::bail!("give --rate R (open loop), --concurrency N (closed loop) or --lane");
    }
    let frames = Arc::new(target::load_frames(&args.kitti, args.frames)?);
    if !args.lanes.is_empty() {
        return lanes::run_lanes(&args, frames).await;
    }
    let client = target::connect(&args).await?;
    if args.find_capacity {
        return capacity::find_capacity(&args, frames, client).await;
    }
    let r = load::run_once(&args, frames, client, args.rate).await;
    if let Some(p) = &args.plot {
        let title = format!(
            "{} {} latency over time (ms, from scheduled start)",
            r.protocol, r.mode
        );
        std::fs::write(p, report::svg(&r.over_time, &title))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print!("{}", report::table(&r));
    }
    Ok(r.budget_ok)
}

fn main() -> ExitCode {
    let args = Args::parse();
    let rt = tokio::runtime::Runtime::new().expect("tokio runtime");
    match rt.block_on(main_async(args)) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
