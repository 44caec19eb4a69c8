//! ryolo-loadtest: an open-loop (fixed arrival rate) or closed-loop (N clients) load generator
//! for ryolo's HTTP and gRPC front ends, with HDR latency histograms, latency budgets that set
//! the exit code, and a capacity search. Latency is measured from each request's *scheduled*
//! start, so queueing in the client is not hidden (no coordinated omission). Rejections (429,
//! 504, errors) are counted apart, never mixed into the latency figures.

use clap::{Parser, ValueEnum};
use hdrhistogram::Histogram;
use ryolo::api::Options;
use ryolo::client::ClientError;
use ryolo::proto::ryolo_client::RyoloClient;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq)]
enum Protocol {
    Http,
    Grpc,
}

#[derive(Parser, Debug, Clone)]
#[command(name = "ryolo-loadtest", version, about)]
struct Args {
    /// Server URL: http://HOST:PORT (HTTP port for --protocol http, gRPC port for grpc).
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    url: String,
    #[arg(long, value_enum, default_value = "http")]
    protocol: Protocol,
    /// KITTI-layout folder: frames are sent in turn (velodyne, image_2, calib).
    #[arg(long)]
    kitti: PathBuf,
    /// At most this many frames are loaded (and cycled).
    #[arg(long, default_value_t = 8)]
    frames: usize,
    /// Pipeline mode sent with each request.
    #[arg(long, default_value = "ryolo")]
    mode: String,
    /// Open loop: requests per second (requests start on schedule whatever the earlier did).
    #[arg(long, conflicts_with = "concurrency")]
    rate: Option<f64>,
    /// Closed loop: this many clients, each sending its next request when the last returned.
    #[arg(long)]
    concurrency: Option<usize>,
    /// Run time in seconds (bounded: the run always stops by itself).
    #[arg(long, default_value_t = 10.0)]
    duration: f64,
    /// Stop after this many requests.
    #[arg(long)]
    max_requests: Option<u64>,
    /// Client-side timeout per request (also sent as the request's deadline).
    #[arg(long, default_value_t = 10_000)]
    timeout_ms: u64,
    /// Budget: 99th percentile of successful requests, ms.
    #[arg(long)]
    p99_ms: Option<f64>,
    /// Budget: share of requests that are not 200 (429s included), 0..1.
    #[arg(long)]
    max_error_rate: Option<f64>,
    /// Step the open-loop rate up (from --rate, x1.25 a step) and report the highest rate that
    /// stays within the budgets.
    #[arg(long)]
    find_capacity: bool,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Write latency over time (each 200: scheduled start vs latency) as an SVG scatter plot.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Allow a target that is not a loopback address.
    #[arg(long)]
    allow_remote: bool,
    /// The server's /metrics URL: its resident memory (process_resident_memory_bytes) is
    /// sampled during the run and reported (a soak test's leak check).
    #[arg(long)]
    metrics_url: Option<String>,
    /// Seconds between memory samples.
    #[arg(long, default_value_t = 5.0)]
    sample_every: f64,
    /// Budget: growth of the server's resident memory over the run, MiB (last sample minus
    /// the first taken after the first tenth of the run, when allocators have warmed up).
    #[arg(long, requires = "metrics_url")]
    max_rss_growth_mb: Option<f64>,
}

/// The server's resident memory over the run.
#[derive(Serialize, Debug, Clone, Default)]
struct Memory {
    /// (seconds from start, MiB)
    samples: Vec<(f64, f64)>,
    baseline_mb: f64,
    last_mb: f64,
    max_mb: f64,
    growth_mb: f64,
}

async fn resident_mb(url: &str) -> Option<f64> {
    let text = reqwest::get(url).await.ok()?.text().await.ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix("process_resident_memory_bytes "))?
        .trim()
        .parse::<f64>()
        .ok()
        .map(|b| b / (1024.0 * 1024.0))
}

/// Samples until `stop` flips; returns the samples.
async fn sample_memory(
    url: String,
    every: Duration,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> Vec<(f64, f64)> {
    let t0 = Instant::now();
    let mut v = Vec::new();
    loop {
        if let Some(mb) = resident_mb(&url).await {
            v.push((t0.elapsed().as_secs_f64(), mb));
        }
        if stop.load(std::sync::atomic::Ordering::SeqCst) {
            return v;
        }
        tokio::time::sleep(every).await;
        if stop.load(std::sync::atomic::Ordering::SeqCst) {
            // One last sample at the end of the run.
            if let Some(mb) = resident_mb(&url).await {
                v.push((t0.elapsed().as_secs_f64(), mb));
            }
            return v;
        }
    }
}

fn memory_report(samples: Vec<(f64, f64)>, duration: f64) -> Memory {
    let base = samples
        .iter()
        .find(|(t, _)| *t >= duration / 10.0)
        .or(samples.first())
        .map(|s| s.1)
        .unwrap_or(0.0);
    let last = samples.last().map(|s| s.1).unwrap_or(0.0);
    Memory {
        baseline_mb: base,
        last_mb: last,
        max_mb: samples.iter().map(|s| s.1).fold(0.0, f64::max),
        growth_mb: last - base,
        samples,
    }
}

struct Frame {
    points: Vec<u8>,
    image: Vec<u8>,
    calib: String,
}

fn load_frames(dir: &std::path::Path, n: usize) -> anyhow::Result<Vec<Frame>> {
    let root = if dir.join("velodyne").is_dir() {
        dir.to_path_buf()
    } else {
        dir.join("training")
    };
    let mut ids: Vec<String> = std::fs::read_dir(root.join("velodyne"))?
        .filter_map(|e| e.ok()?.path().file_stem()?.to_str().map(String::from))
        .collect();
    ids.sort();
    ids.truncate(n.max(1));
    ids.iter()
        .map(|id| {
            Ok(Frame {
                points: std::fs::read(root.join("velodyne").join(format!("{id}.bin")))?,
                image: std::fs::read(root.join("image_2").join(format!("{id}.png")))?,
                calib: std::fs::read_to_string(root.join("calib").join(format!("{id}.txt")))?,
            })
        })
        .collect()
}

/// What one request ended as.
enum Outcome {
    Ok { timings: Vec<(String, f64)> },
    Status(u16),
    Error(String),
}

#[derive(Default)]
struct Tally {
    hist: Option<Histogram<u64>>,
    status: BTreeMap<String, u64>,
    stages: BTreeMap<String, Vec<f64>>,
    over_time: Vec<(f64, f64)>,
    last_error: Option<String>,
}

#[derive(Serialize, Debug, Clone)]
struct Report {
    protocol: String,
    mode: String,
    target_rate: Option<f64>,
    concurrency: Option<usize>,
    duration_s: f64,
    sent: u64,
    completed: u64,
    throughput_rps: f64,
    /// Responses by outcome: "200", "429", "504", other statuses, "error".
    status: BTreeMap<String, u64>,
    error_rate: f64,
    /// Latency of the 200s, ms.
    latency_ms: BTreeMap<String, f64>,
    /// Median of the server's own per-stage timings (from the responses), ms.
    server_stages_ms: BTreeMap<String, f64>,
    budget_ok: bool,
    budget_failures: Vec<String>,
    /// The last transport error seen, if any.
    last_error: Option<String>,
    /// The server's resident memory, with --metrics-url.
    #[serde(skip_serializing_if = "Option::is_none")]
    memory: Option<Memory>,
    #[serde(skip)]
    over_time: Vec<(f64, f64)>,
}

async fn send(client: &Client, frame: &Frame, args: &Args) -> Outcome {
    let r = match client {
        Client::Http(c) => {
            let bundle = ryolo::client::FrameBytes {
                points: &frame.points,
                image: &frame.image,
                calib: &frame.calib,
            };
            let opts = Options {
                mode: args.mode.parse().unwrap_or_default(),
                ..Options::default()
            };
            match c.detect(&bundle, &opts).await {
                Ok(r) => Ok(r
                    .timings_ms
                    .stages()
                    .iter()
                    .map(|(k, v)| (k.to_string(), *v))
                    .collect()),
                Err(ClientError::Server { status, .. }) => Err(Outcome::Status(status)),
                Err(e) => Err(Outcome::Error(e.to_string())),
            }
        }
        Client::Grpc(c) => {
            let mut c = c.clone();
            let mut req = tonic::Request::new(ryolo::proto::DetectRequest {
                frame_id: String::new(),
                points: frame.points.clone(),
                image: frame.image.clone(),
                calib: frame.calib.clone(),
                calib_velo: String::new(),
                options: Some(ryolo::proto::Options {
                    mode: args.mode.clone(),
                    ..Default::default()
                }),
            });
            req.set_timeout(Duration::from_millis(args.timeout_ms));
            match c.detect(req).await {
                Ok(r) => Ok(r.into_inner().timings_ms.into_iter().collect()),
                Err(s) => Err(match s.code() {
                    tonic::Code::ResourceExhausted => Outcome::Status(429),
                    tonic::Code::DeadlineExceeded => Outcome::Status(504),
                    tonic::Code::Unavailable => Outcome::Status(503),
                    tonic::Code::InvalidArgument => Outcome::Status(400),
                    tonic::Code::Internal => Outcome::Status(500),
                    _ => Outcome::Error(s.to_string()),
                }),
            }
        }
    };
    match r {
        Ok(timings) => Outcome::Ok { timings },
        Err(o) => o,
    }
}

#[derive(Clone)]
enum Client {
    Http(ryolo::client::HttpClient),
    Grpc(RyoloClient<tonic::transport::Channel>),
}

fn record(t: &Mutex<Tally>, scheduled: Instant, start: Instant, o: Outcome) {
    let mut t = t.lock().unwrap();
    match o {
        Outcome::Ok { timings, .. } => {
            // From the scheduled start: waiting in the client counts.
            let us = scheduled.elapsed().as_micros().max(1) as u64;
            t.hist.as_mut().unwrap().record(us.min(3_600_000_000)).ok();
            *t.status.entry("200".into()).or_default() += 1;
            for (k, v) in timings {
                t.stages.entry(k).or_default().push(v);
            }
            t.over_time.push((
                scheduled.duration_since(start).as_secs_f64(),
                us as f64 / 1e3,
            ));
        }
        Outcome::Status(s) => *t.status.entry(s.to_string()).or_default() += 1,
        Outcome::Error(e) => {
            *t.status.entry("error".into()).or_default() += 1;
            t.last_error = Some(e);
        }
    }
}

/// What one run shares between its request tasks.
#[derive(Clone)]
struct Run {
    frames: Arc<Vec<Frame>>,
    client: Client,
    args: Args,
    tally: Arc<Mutex<Tally>>,
    start: Instant,
    end: Instant,
    max: u64,
}

impl Run {
    async fn send_and_record(&self, k: usize, scheduled: Instant) {
        let o = send(
            &self.client,
            &self.frames[k % self.frames.len()],
            &self.args,
        )
        .await;
        record(&self.tally, scheduled, self.start, o);
    }
}

/// Open loop: a request starts every 1/rate seconds whatever the earlier ones did; returns how
/// many were sent, once all have ended.
async fn open_loop(run: &Run, rate: f64) -> u64 {
    let period = Duration::from_secs_f64(1.0 / rate.max(1e-3));
    let mut handles = Vec::new();
    let mut i: u64 = 0;
    loop {
        let scheduled = run.start + period.mul_f64(i as f64);
        if scheduled >= run.end || i >= run.max {
            break;
        }
        tokio::time::sleep_until(scheduled.into()).await;
        let run = run.clone();
        handles.push(tokio::spawn(async move {
            run.send_and_record(i as usize, scheduled).await
        }));
        i += 1;
    }
    for h in handles {
        h.await.ok();
    }
    i
}

/// Closed loop: `clients` tasks, each sending its next request when its last returned; returns
/// how many were sent, once all have ended.
async fn closed_loop(run: &Run, clients: usize) -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering::SeqCst};
    let sent = Arc::new(AtomicU64::new(0));
    let handles: Vec<_> = (0..clients)
        .map(|w| {
            let (run, sent) = (run.clone(), sent.clone());
            tokio::spawn(async move {
                let mut k = w;
                while Instant::now() < run.end {
                    if sent.fetch_add(1, SeqCst) >= run.max {
                        sent.fetch_sub(1, SeqCst);
                        break;
                    }
                    run.send_and_record(k, Instant::now()).await;
                    k += clients;
                }
            })
        })
        .collect();
    for h in handles {
        h.await.ok();
    }
    sent.load(SeqCst)
}

/// Latency quantiles of the successful requests, ms (empty when there were none).
fn latency_summary(h: &Histogram<u64>, ok: u64) -> BTreeMap<String, f64> {
    let mut latency = BTreeMap::new();
    if ok > 0 {
        for (name, q) in [("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("p99.9", 0.999)] {
            latency.insert(name.to_string(), h.value_at_quantile(q) as f64 / 1e3);
        }
        latency.insert("max".into(), h.max() as f64 / 1e3);
        latency.insert("mean".into(), h.mean() / 1e3);
    }
    latency
}

/// The server's median time per stage over the successful requests.
fn median_stages(stages: &BTreeMap<String, Vec<f64>>) -> BTreeMap<String, f64> {
    stages
        .iter()
        .map(|(k, v)| {
            let mut v = v.clone();
            v.sort_by(|a, b| a.total_cmp(b));
            (k.clone(), v[v.len() / 2])
        })
        .collect()
}

/// Each budget the run broke, in words (empty: within all of them).
fn budget_failures(
    args: &Args,
    latency: &BTreeMap<String, f64>,
    error_rate: f64,
    ok: u64,
    memory: Option<&Memory>,
) -> Vec<String> {
    let mut failures = Vec::new();
    if let (Some(b), Some(p99)) = (args.p99_ms, latency.get("p99")) {
        if *p99 > b {
            failures.push(format!("p99 {p99:.1} ms > {b} ms"));
        }
    }
    if let Some(b) = args.max_error_rate {
        if error_rate > b {
            failures.push(format!("error rate {error_rate:.3} > {b}"));
        }
    }
    if ok == 0 {
        failures.push("no successful request".into());
    }
    if let (Some(b), Some(m)) = (args.max_rss_growth_mb, memory) {
        if m.samples.len() < 2 {
            failures.push("no memory samples from --metrics-url".into());
        } else if m.growth_mb > b {
            failures.push(format!(
                "resident memory grew {:.1} MiB > {b} MiB",
                m.growth_mb
            ));
        }
    }
    failures
}

async fn run_once(
    args: &Args,
    frames: Arc<Vec<Frame>>,
    client: Client,
    rate: Option<f64>,
) -> Report {
    let start = Instant::now();
    let run = Run {
        frames,
        client,
        args: args.clone(),
        tally: Arc::new(Mutex::new(Tally {
            hist: Some(Histogram::new_with_bounds(1, 3_600_000_000, 3).unwrap()),
            ..Default::default()
        })),
        start,
        end: start + Duration::from_secs_f64(args.duration),
        max: args.max_requests.unwrap_or(u64::MAX),
    };
    let sampling_stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sampler = args.metrics_url.clone().map(|url| {
        tokio::spawn(sample_memory(
            url,
            Duration::from_secs_f64(args.sample_every.max(0.1)),
            sampling_stop.clone(),
        ))
    });
    let sent = match rate {
        Some(rate) => open_loop(&run, rate).await,
        None => closed_loop(&run, args.concurrency.unwrap_or(1).max(1)).await,
    };
    let elapsed = start.elapsed().as_secs_f64();
    sampling_stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let memory = match sampler {
        Some(h) => Some(memory_report(h.await.unwrap_or_default(), elapsed)),
        None => None,
    };
    let t = run.tally.lock().unwrap();
    let completed: u64 = t.status.values().sum();
    let ok = t.status.get("200").copied().unwrap_or(0);
    let latency = latency_summary(t.hist.as_ref().unwrap(), ok);
    let error_rate = if completed > 0 {
        1.0 - ok as f64 / completed as f64
    } else {
        0.0
    };
    let failures = budget_failures(args, &latency, error_rate, ok, memory.as_ref());
    Report {
        protocol: format!("{:?}", args.protocol).to_lowercase(),
        mode: args.mode.clone(),
        target_rate: rate,
        concurrency: if rate.is_none() {
            args.concurrency.or(Some(1))
        } else {
            None
        },
        duration_s: elapsed,
        sent,
        completed,
        throughput_rps: ok as f64 / elapsed,
        status: t.status.clone(),
        error_rate,
        latency_ms: latency,
        server_stages_ms: median_stages(&t.stages),
        budget_ok: failures.is_empty(),
        budget_failures: failures,
        last_error: t.last_error.clone(),
        memory,
        over_time: t.over_time.clone(),
    }
}

fn table(r: &Report) -> String {
    let mut s = format!(
        "{} {} | {} | {:.1} s: sent {}, completed {}, ok/s {:.2}, error rate {:.3}\n",
        r.protocol,
        r.mode,
        match (r.target_rate, r.concurrency) {
            (Some(x), _) => format!("open loop {x:.2} req/s"),
            (_, Some(c)) => format!("closed loop {c} clients"),
            _ => String::new(),
        },
        r.duration_s,
        r.sent,
        r.completed,
        r.throughput_rps,
        r.error_rate
    );
    s.push_str(&format!("  status: {:?}\n", r.status));
    s.push_str("  latency ms (200s, from scheduled start): ");
    s.push_str(
        &r.latency_ms
            .iter()
            .map(|(k, v)| format!("{k} {v:.1}"))
            .collect::<Vec<_>>()
            .join(", "),
    );
    s.push_str("\n  server stages ms (median): ");
    s.push_str(
        &[
            "queue",
            "decode",
            "segmentation",
            "detection",
            "fusion",
            "total",
        ]
        .iter()
        .filter_map(|k| r.server_stages_ms.get(*k).map(|v| format!("{k} {v:.1}")))
        .collect::<Vec<_>>()
        .join(", "),
    );
    if let Some(m) = &r.memory {
        s.push_str(&format!(
            "\n  server memory MiB: {:.1} after warm-up, {:.1} at the end (growth {:+.1}), max {:.1}, {} samples",
            m.baseline_mb,
            m.last_mb,
            m.growth_mb,
            m.max_mb,
            m.samples.len()
        ));
    }
    s.push_str(&format!(
        "\n  budget: {}\n",
        if r.budget_ok {
            "ok".to_string()
        } else {
            r.budget_failures.join("; ")
        }
    ));
    s
}

/// A dependency-free SVG scatter plot of latency (ms) against time (s).
fn svg(points: &[(f64, f64)], title: &str) -> String {
    let (w, h, m) = (800.0, 400.0, 50.0);
    let tmax = points.iter().map(|p| p.0).fold(1e-3, f64::max);
    let lmax = points.iter().map(|p| p.1).fold(1e-3, f64::max) * 1.05;
    let mut s = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{w}' height='{h}'><rect width='100%' height='100%' fill='white'/>\
         <text x='{m}' y='20' font-family='sans-serif' font-size='14'>{title}</text>\
         <line x1='{m}' y1='{}' x2='{}' y2='{}' stroke='black'/><line x1='{m}' y1='{m}' x2='{m}' y2='{}' stroke='black'/>\
         <text x='{}' y='{}' font-size='12' text-anchor='end'>{tmax:.1} s</text><text x='5' y='{}' font-size='12'>{lmax:.0} ms</text>",
        h - m, w - m, h - m, h - m, w - m, h - m + 15.0, m + 5.0
    );
    for (t, l) in points {
        let x = m + t / tmax * (w - 2.0 * m);
        let y = h - m - l / lmax * (h - 2.0 * m);
        s.push_str(&format!(
            "<circle cx='{x:.1}' cy='{y:.1}' r='1.5' fill='steelblue'/>"
        ));
    }
    s.push_str("</svg>\n");
    s
}

fn is_loopback(url: &str) -> bool {
    let host = url
        .split("://")
        .nth(1)
        .unwrap_or(url)
        .split(['/', ':'])
        .next()
        .unwrap_or("");
    let host = if url.contains("://[") { "::1" } else { host };
    host == "localhost"
        || host
            .parse::<std::net::IpAddr>()
            .map(|ip| ip.is_loopback())
            .unwrap_or(false)
}

/// The client for the target: HTTP without retries (a 429 is a result to count, not
/// something to hide), or a gRPC channel.
async fn connect(args: &Args) -> anyhow::Result<Client> {
    Ok(match args.protocol {
        Protocol::Http => {
            let mut c = ryolo::client::HttpClient::new(&args.url);
            c.retries = 0;
            c.timeout = Duration::from_millis(args.timeout_ms);
            Client::Http(c)
        }
        Protocol::Grpc => Client::Grpc(
            RyoloClient::connect(args.url.clone())
                .await?
                .max_decoding_message_size(64 << 20),
        ),
    })
}

/// `--find-capacity`: open-loop runs at rates 1.25x apart until one breaks a budget; true when
/// some rate kept them all.
async fn find_capacity(
    args: &Args,
    frames: Arc<Vec<Frame>>,
    client: Client,
) -> anyhow::Result<bool> {
    let mut rate = args.rate.unwrap_or(1.0);
    let mut best: Option<Report> = None;
    let mut steps = Vec::new();
    for _ in 0..20 {
        let r = run_once(args, frames.clone(), client.clone(), Some(rate)).await;
        if !args.json {
            print!("{}", table(&r));
        }
        steps.push(r.clone());
        if !r.budget_ok {
            break;
        }
        best = Some(r);
        rate *= 1.25;
    }
    let cap = best.as_ref().and_then(|b| b.target_rate);
    if args.json {
        let report = serde_json::json!({"capacity_rps": cap, "steps": steps});
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "capacity: {}",
            cap.map(|c| format!("{c:.2} req/s within the budget"))
                .unwrap_or("none".into())
        );
    }
    Ok(cap.is_some())
}

async fn main_async(args: Args) -> anyhow::Result<bool> {
    if !args.allow_remote && !is_loopback(&args.url) {
        anyhow::bail!(
            "{} is not a loopback address; pass --allow-remote to load another host",
            args.url
        );
    }
    args.mode
        .parse::<ryolo::api::Mode>()
        .map_err(|e| anyhow::anyhow!(e))?;
    if args.rate.is_none() && args.concurrency.is_none() && !args.find_capacity {
        anyhow::bail!("give --rate R (open loop) or --concurrency N (closed loop)");
    }
    let frames = Arc::new(load_frames(&args.kitti, args.frames)?);
    let client = connect(&args).await?;
    if args.find_capacity {
        return find_capacity(&args, frames, client).await;
    }
    let r = run_once(&args, frames, client, args.rate).await;
    if let Some(p) = &args.plot {
        let title = format!(
            "{} {} latency over time (ms, from scheduled start)",
            r.protocol, r.mode
        );
        std::fs::write(p, svg(&r.over_time, &title))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print!("{}", table(&r));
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
