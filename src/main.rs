//! The `ryolo` command line: detect, eval, serve, label.

use clap::{Args, Parser, Subcommand};
use ryolo::api::{Mode, Options};
use ryolo::detect::yolox::{default_model, default_ort_lib, YoloxConfig};
use ryolo::frame::KittiPaths;
use ryolo::pipeline::{Config, Pipeline};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "ryolo",
    version,
    about = "LiDAR-guided R-YOLO: cars, pedestrians and cyclists from a LiDAR scan and a camera image"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the pipeline on one frame and print the JSON result.
    Detect(DetectArgs),
    /// Evaluate on a labelled KITTI folder: 2D AP, small objects, 3D error, timings per mode.
    Eval(EvalArgs),
    /// Serve the pipeline over HTTP and gRPC.
    Serve(ServeArgs),
    /// Label many frames (a whole drive): KITTI label_2, per-point labels and JSON per frame;
    /// in-process or on ryolo servers; resumable, shardable. Exit 0: all done, 1: some frames
    /// failed (listed in the summary), 2: could not start.
    Label(LabelArgs),
    /// Exit 0 if a ryolo server answers ready (for container HEALTHCHECKs: no curl needed).
    Healthcheck(HealthArgs),
    /// List every pipeline parameter (`--set NAME=VALUE`) with its default and meaning.
    Params(ParamsArgs),
}

#[derive(Args)]
struct ParamsArgs {
    /// As the README's markdown table.
    #[arg(long)]
    markdown: bool,
}

#[derive(Args)]
struct HealthArgs {
    /// URL to GET; success is HTTP 200.
    #[arg(
        long,
        env = "RYOLO_HEALTH_URL",
        default_value = "http://127.0.0.1:8080/readyz"
    )]
    url: String,
    #[arg(long, default_value_t = 2000)]
    timeout_ms: u64,
}

fn healthcheck(a: HealthArgs) -> anyhow::Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let r = rt.block_on(async {
        reqwest::Client::new()
            .get(&a.url)
            .timeout(std::time::Duration::from_millis(a.timeout_ms))
            .send()
            .await
    });
    match r {
        Ok(r) if r.status().is_success() => Ok(ExitCode::SUCCESS),
        Ok(r) => {
            eprintln!("{}: HTTP {}", a.url, r.status());
            Ok(ExitCode::FAILURE)
        }
        Err(e) => {
            eprintln!("{}: {e}", a.url);
            Ok(ExitCode::FAILURE)
        }
    }
}

#[derive(Args)]
struct LabelArgs {
    /// A folder of drives in any KITTI layout (object, a raw date folder or drive, tracking
    /// sequences): outputs go to OUT/<drive>/, frames in recording order.
    #[arg(long, conflicts_with_all = ["kitti", "frames", "frames_file"])]
    input: Option<PathBuf>,
    /// KITTI object-layout folder (DIR/velodyne, image_2, calib; or DIR/training/...):
    /// outputs go to OUT/ itself.
    #[arg(long)]
    kitti: Option<PathBuf>,
    /// Comma-separated frame ids (default: every scan in DIR/velodyne).
    #[arg(long, value_delimiter = ',', conflicts_with = "frames_file")]
    frames: Vec<String>,
    /// Frame list: a line per frame, `ID` (with --kitti) or `POINTS IMAGE CALIB` (paths
    /// relative to the list's folder); `-` reads standard input.
    #[arg(long)]
    frames_file: Option<PathBuf>,
    /// Output folder (label_2/, labels/, json/, summary.json).
    #[arg(long)]
    out: PathBuf,
    /// This worker's part of the sorted frame list, I/N (0-based).
    #[arg(long, conflicts_with = "shards")]
    shard: Option<ryolo::label::Shard>,
    /// Number of shards; this worker's index comes from JOB_COMPLETION_INDEX (a Kubernetes
    /// Indexed Job sets it).
    #[arg(long, env = "RYOLO_SHARDS")]
    shards: Option<usize>,
    /// A ryolo server's gRPC URL (repeatable); without it the pipeline runs in-process.
    #[arg(long = "server", value_name = "URL")]
    servers: Vec<String>,
    /// Frames in flight on each server's stream.
    #[arg(long, default_value_t = 4)]
    depth: usize,
    /// In-process pipelines, each a thread with its own ONNX Runtime session
    /// (default: cores / intra-threads).
    #[arg(long)]
    workers: Option<usize>,
    /// Retries of a frame refused with 429/503 or lost on a broken stream, and reconnects to
    /// a server before it is given up.
    #[arg(long, default_value_t = 5)]
    retries: u32,
    /// First retry delay in ms (doubles each time).
    #[arg(long, default_value_t = 200)]
    backoff_ms: u64,
    /// Longest wait for a server's next answer before its stream counts as broken (its frames
    /// are retried).
    #[arg(long, default_value_t = 60_000)]
    timeout_ms: u64,
    #[arg(long, default_value = "ryolo")]
    mode: Mode,
    #[arg(long, default_value_t = Options::default().score_threshold)]
    score_threshold: f32,
    /// Label frames again even if their outputs exist.
    #[arg(long)]
    force: bool,
    /// Also write the rendered view of every Nth frame of each drive to OUT/<drive>/render/
    /// (0: none).
    #[arg(long, default_value_t = 0)]
    render_every: usize,
    /// No progress bar, only errors and the summary.
    #[arg(long)]
    quiet: bool,
    /// One JSON line per frame on stderr instead of the progress bar.
    #[arg(long)]
    log_json: bool,
    #[command(flatten)]
    model: ModelArgs,
}

fn label_jobs(a: &LabelArgs) -> anyhow::Result<Vec<ryolo::label::Job>> {
    use ryolo::label::{drive_jobs, kitti_jobs, list_jobs};
    if let Some(dir) = &a.input {
        return Ok(drive_jobs(&ryolo::frame::discover(dir)?)?);
    }
    Ok(match (&a.frames_file, &a.kitti) {
        (Some(f), kitti) => {
            let (text, base) = if f.as_os_str() == "-" {
                (
                    std::io::read_to_string(std::io::stdin())?,
                    std::env::current_dir()?,
                )
            } else {
                (
                    std::fs::read_to_string(f)
                        .map_err(|e| anyhow::anyhow!("--frames-file {}: {e}", f.display()))?,
                    f.parent().map(PathBuf::from).unwrap_or_default(),
                )
            };
            list_jobs(&text, &base, kitti.as_deref())?
        }
        (None, Some(dir)) => kitti_jobs(dir, &a.frames)?,
        (None, None) => anyhow::bail!("give --input DIR, --kitti DIR, or --frames-file F"),
    })
}

fn label_shard(a: &LabelArgs) -> anyhow::Result<ryolo::label::Shard> {
    if let Some(s) = a.shard {
        return Ok(s);
    }
    let Some(count) = a.shards else {
        return Ok(Default::default());
    };
    let index = std::env::var("JOB_COMPLETION_INDEX").map_err(|_| {
        anyhow::anyhow!("--shards {count} needs JOB_COMPLETION_INDEX (or use --shard I/N)")
    })?;
    format!("{index}/{count}")
        .parse()
        .map_err(|e: String| anyhow::anyhow!("JOB_COMPLETION_INDEX: {e}"))
}

/// What `label` settles before any frame runs; an error here is a usage or setup error.
struct LabelSetup {
    jobs: Vec<ryolo::label::Job>,
    shard: ryolo::label::Shard,
    out: ryolo::label::OutDir,
    config: Config,
    run: ryolo::label::RunOptions,
}

fn label_setup(a: &LabelArgs) -> anyhow::Result<LabelSetup> {
    let shard = label_shard(a)?;
    let jobs = shard.select(label_jobs(a)?);
    let out = ryolo::label::OutDir::create(&a.out)?;
    let config = a.model.config()?;
    let options = Options {
        mode: a.mode,
        score_threshold: a.score_threshold,
        ..Options::default()
    };
    options.validate()?;
    let run = ryolo::label::RunOptions {
        options,
        limits: config.limits,
        render_every: a.render_every,
    };
    Ok(LabelSetup {
        jobs,
        shard,
        out,
        config,
        run,
    })
}

fn label(a: LabelArgs) -> anyhow::Result<ExitCode> {
    use ryolo::label as lb;
    let setup = |e: anyhow::Error| -> anyhow::Result<ExitCode> {
        eprintln!("error: {e:#}");
        Ok(ExitCode::from(2))
    };
    let filter =
        tracing_subscriber::EnvFilter::try_from_env("RYOLO_LOG").unwrap_or_else(|_| "warn".into());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    let s = match label_setup(&a) {
        Ok(s) => s,
        Err(e) => return setup(e),
    };
    let bar = progress_bar(s.jobs.len(), a.quiet || a.log_json);
    let report = outcome_reporter(bar.clone(), a.log_json, a.quiet);
    let t0 = std::time::Instant::now();
    let (todo, mut outcomes) = lb::pending(s.jobs, &s.out, a.force, &report);
    let backend = if a.servers.is_empty() {
        let pipelines = match label_pipelines(&a, &s.config, todo.len()) {
            Ok(p) => p,
            Err(e) => return setup(e),
        };
        outcomes.extend(lb::run_local(&todo, &s.out, pipelines, &s.run, &report));
        "in-process".to_string()
    } else {
        let rt = tokio::runtime::Runtime::new()?;
        let out = std::sync::Arc::new(s.out.clone());
        let remote = lb::run_remote(
            todo,
            out,
            remote_config(&a),
            s.run,
            std::sync::Arc::new(report),
        );
        outcomes.extend(rt.block_on(remote));
        a.servers.join(",")
    };
    bar.finish_and_clear();
    let summary = lb::Summary::new(s.shard, backend, &outcomes, t0.elapsed());
    write_summary(&s.out, s.shard, &summary, a.quiet)?;
    Ok(if summary.totals.failed > 0 {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// The in-process pipelines for `label` (none when nothing is left to do).
fn label_pipelines(a: &LabelArgs, config: &Config, todo: usize) -> anyhow::Result<Vec<Pipeline>> {
    if todo == 0 {
        return Ok(Vec::new());
    }
    (0..label_workers(a, todo))
        .map(|_| Ok(Pipeline::load(&a.model.yolox(), config.clone())?))
        .collect()
}

fn remote_config(a: &LabelArgs) -> ryolo::label::RemoteConfig {
    ryolo::label::RemoteConfig {
        servers: a.servers.clone(),
        depth: a.depth,
        retries: a.retries,
        backoff: std::time::Duration::from_millis(a.backoff_ms),
        timeout: std::time::Duration::from_millis(a.timeout_ms),
    }
}

/// The run's summary: written beside the labels, printed as JSON, told in a line on stderr.
fn write_summary(
    out: &ryolo::label::OutDir,
    shard: ryolo::label::Shard,
    summary: &ryolo::label::Summary,
    quiet: bool,
) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(summary)?;
    let file = out.root.join(ryolo::label::Summary::file_name(shard));
    out.atomic_write(&file, json.as_bytes())?;
    println!("{json}");
    if !quiet {
        let t = &summary.totals;
        eprintln!(
            "{} labelled, {} skipped, {} failed in {:.1} s ({:.2} frames/s)",
            t.labelled, t.skipped, t.failed, t.elapsed_s, t.frames_per_s
        );
    }
    Ok(())
}

/// In-process pipelines for `label`: `--workers`, else one per `--intra-threads` cores, never
/// more than frames to do.
fn label_workers(a: &LabelArgs, todo: usize) -> usize {
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    a.workers
        .unwrap_or((cores / a.model.intra_threads.max(1)).max(1))
        .clamp(1, todo.max(1))
}

fn progress_bar(len: usize, hidden: bool) -> indicatif::ProgressBar {
    if hidden {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len as u64);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} frames  {per_sec}  ETA {eta}  {msg}",
        )
        .expect("template"),
    );
    b
}

/// What `label` says of each frame as it ends: a JSON line with `--log-json`, else failures
/// only (over the progress bar unless `--quiet`).
fn outcome_reporter(
    bar: indicatif::ProgressBar,
    log_json: bool,
    quiet: bool,
) -> impl Fn(&ryolo::label::Outcome) + Send + Sync + 'static {
    use ryolo::label::Status;
    move |o| {
        bar.inc(1);
        if log_json {
            let (status, objects, ms, error) = match &o.status {
                Status::Done { objects, ms } => ("labelled", Some(objects), Some(ms), None),
                Status::Skipped => ("skipped", None, None, None),
                Status::Failed(e) => ("failed", None, None, Some(e)),
            };
            eprintln!(
                "{}",
                serde_json::json!({"frame": o.id, "status": status, "objects": objects, "ms": ms, "attempts": o.attempts, "error": error})
            );
        } else if let Status::Failed(e) = &o.status {
            if quiet {
                eprintln!("frame {} failed: {e}", o.id);
            } else {
                bar.println(format!("frame {} failed: {e}", o.id));
            }
        }
    }
}

#[derive(Args)]
struct ServeArgs {
    #[arg(long, env = "RYOLO_HTTP_ADDR", default_value = "0.0.0.0:8080")]
    http_addr: std::net::SocketAddr,
    #[arg(long, env = "RYOLO_GRPC_ADDR", default_value = "0.0.0.0:50051")]
    grpc_addr: std::net::SocketAddr,
    /// Pipeline workers, each with its own ONNX Runtime session (default: cores / intra-threads).
    #[arg(long, env = "RYOLO_WORKERS")]
    workers: Option<usize>,
    /// Jobs that may wait for a worker; beyond it requests get 429 / RESOURCE_EXHAUSTED.
    #[arg(long, env = "RYOLO_QUEUE", default_value_t = 16)]
    queue: usize,
    /// Largest request body (a full scan plus a PNG is ~3 MB).
    #[arg(long, env = "RYOLO_MAX_BODY_BYTES", default_value_t = 32 << 20)]
    max_body_bytes: usize,
    /// Request body bytes held at once across HTTP requests (uploading, queued or running);
    /// beyond it 503 with Retry-After.
    #[arg(long, env = "RYOLO_MAX_INFLIGHT_BODY_BYTES", default_value_t = 256 << 20)]
    max_inflight_body_bytes: usize,
    /// Open connections across the HTTP and gRPC listeners; more are closed at once (HTTP: 503).
    #[arg(long, env = "RYOLO_MAX_CONNECTIONS", default_value_t = ryolo::server::conn::ConnLimits::default().max_connections)]
    max_connections: usize,
    /// A request's header, or a new connection's first bytes, must arrive within this; also the
    /// longest an idle kept-alive HTTP/1 connection is held.
    #[arg(long, env = "RYOLO_HEADER_READ_TIMEOUT_MS", default_value_t = ryolo::server::conn::ConnLimits::default().header_read_timeout_ms)]
    header_read_timeout_ms: u64,
    /// The longest wait for the next piece of a request body (408 / DEADLINE_EXCEEDED).
    #[arg(long, env = "RYOLO_BODY_READ_TIMEOUT_MS", default_value_t = ryolo::server::conn::ConnLimits::default().body_read_timeout_ms)]
    body_read_timeout_ms: u64,
    /// Deadline for requests that bring none (x-request-timeout-ms / grpc-timeout); 0: none.
    #[arg(long, env = "RYOLO_DEFAULT_TIMEOUT_MS", default_value_t = 10_000)]
    default_timeout_ms: u64,
    /// Most points in one scan.
    #[arg(long, env = "RYOLO_MAX_POINTS", default_value_t = 1_000_000)]
    max_points: usize,
    /// Most pixels in one image (checked from the header, before decoding).
    #[arg(long, env = "RYOLO_MAX_IMAGE_PIXELS", default_value_t = 16_000_000)]
    max_image_pixels: u64,
    /// Log as JSON lines.
    #[arg(long, env = "RYOLO_LOG_JSON")]
    log_json: bool,
    #[command(flatten)]
    model: ModelArgs,
}

fn serve(a: ServeArgs) -> anyhow::Result<ExitCode> {
    let filter =
        tracing_subscriber::EnvFilter::try_from_env("RYOLO_LOG").unwrap_or_else(|_| "info".into());
    if a.log_json {
        tracing_subscriber::fmt()
            .json()
            .with_env_filter(filter)
            .init();
    } else {
        tracing_subscriber::fmt().with_env_filter(filter).init();
    }
    let mut pipeline = a.model.config()?;
    pipeline.limits.max_points = a.max_points;
    pipeline.limits.max_image_pixels = a.max_image_pixels;
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let workers = a
        .workers
        .unwrap_or((cores / a.model.intra_threads.max(1)).max(1));
    let cfg = ryolo::server::ServerConfig {
        http_addr: a.http_addr,
        grpc_addr: a.grpc_addr,
        workers,
        queue: a.queue,
        max_body_bytes: a.max_body_bytes,
        max_inflight_body_bytes: a.max_inflight_body_bytes,
        default_timeout_ms: a.default_timeout_ms,
        conn: ryolo::server::conn::ConnLimits {
            max_connections: a.max_connections,
            header_read_timeout_ms: a.header_read_timeout_ms,
            body_read_timeout_ms: a.body_read_timeout_ms,
        },
        model: a.model.yolox(),
        pipeline,
        detector: None,
    };
    // Fail fast on a missing model or runtime, with a clear message and exit code 2.
    for (what, path) in [
        ("model", &cfg.model.model),
        ("ONNX Runtime library", &cfg.model.ort_lib),
    ] {
        if !path.is_file() {
            eprintln!(
                "error: {what} not found at {} (run scripts/setup.sh)",
                path.display()
            );
            return Ok(ExitCode::from(2));
        }
    }
    let rt = tokio::runtime::Runtime::new()?;
    let served = rt.block_on(async move {
        let bound = ryolo::server::Bound::bind(&cfg).await?;
        tracing::info!(http = %bound.http.local_addr()?, grpc = %bound.grpc.local_addr()?, workers, queue = cfg.queue, "listening");
        ryolo::server::serve(cfg, bound, ryolo::server::signal()).await
    });
    match served {
        Err(e) if e.is::<ryolo::server::ModelLoadFailed>() => {
            eprintln!("error: {e}");
            Ok(ExitCode::from(2))
        }
        r => r.map(|_| ExitCode::SUCCESS),
    }
}

/// Model and runtime options shared by every command that runs the pipeline.
#[derive(Args, Clone)]
pub struct ModelArgs {
    /// The YOLOX ONNX model.
    #[arg(long, env = "RYOLO_MODEL", default_value_os_t = default_model())]
    model: PathBuf,
    /// ONNX Runtime shared library (libonnxruntime.so.1.x).
    #[arg(long, env = "ORT_DYLIB_PATH", default_value_os_t = default_ort_lib())]
    ort_lib: PathBuf,
    /// Threads ONNX Runtime uses inside one inference.
    #[arg(long, env = "RYOLO_INTRA_THREADS", default_value_t = 1)]
    intra_threads: usize,
    /// ONNX Runtime's CPU memory arena: `shrink` (kept, shrunk after every run), `off`, or
    /// `keep` (a worker then keeps the peak memory of its largest input).
    #[arg(long, env = "RYOLO_ORT_ARENA", default_value = "shrink")]
    ort_arena: ryolo::detect::yolox::Arena,
    /// Override a pipeline parameter, NAME=VALUE (repeatable; `--set help` lists them).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
}

impl ModelArgs {
    fn config(&self) -> anyhow::Result<Config> {
        if self.set.iter().any(|s| s == "help") {
            print!("{}", Config::help());
            std::process::exit(0);
        }
        let mut c = Config::default();
        c.apply(&self.set)?;
        Ok(c)
    }

    fn yolox(&self) -> YoloxConfig {
        YoloxConfig {
            model: self.model.clone(),
            ort_lib: self.ort_lib.clone(),
            intra_threads: self.intra_threads,
            arena: self.ort_arena,
        }
    }
}

#[derive(Args)]
struct DetectArgs {
    /// A folder in any KITTI layout (object, raw date folder or drive, tracking); with
    /// --frame NAME or DRIVE/NAME.
    #[arg(long, requires = "frame", conflicts_with_all = ["kitti", "points", "image", "calib"])]
    input: Option<PathBuf>,
    /// KITTI object-layout folder (DIR/velodyne, image_2, calib; or DIR/training/...).
    #[arg(long, requires = "frame", conflicts_with_all = ["points", "image", "calib"])]
    kitti: Option<PathBuf>,
    /// Frame in the folder, e.g. 000008 (or DRIVE/0000000017 with --input).
    #[arg(long)]
    frame: Option<String>,
    /// Velodyne .bin (float32 x,y,z,reflectance).
    #[arg(long, requires_all = ["image", "calib"])]
    points: Option<PathBuf>,
    /// PNG or JPEG image.
    #[arg(long)]
    image: Option<PathBuf>,
    /// KITTI calibration: an object or tracking calib .txt, or a raw drive's
    /// calib_cam_to_cam.txt (then with --calib-velo).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// A raw drive's calib_velo_to_cam.txt, read after --calib.
    #[arg(long, requires = "calib")]
    calib_velo: Option<PathBuf>,
    #[arg(long, default_value = "ryolo")]
    mode: Mode,
    #[arg(long, default_value_t = Options::default().score_threshold)]
    score_threshold: f32,
    #[arg(long, default_value_t = Options::default().nms_threshold)]
    nms_threshold: f32,
    /// Gate detections by the LiDAR clusters (default: on for ryolo, off for full modes).
    #[arg(long)]
    gate: Option<bool>,
    /// Include one label per input point in the JSON.
    #[arg(long)]
    point_labels: bool,
    /// Draw the result (camera view with ROIs, regions, boxes; bird's-eye view below) to PNG.
    #[arg(long)]
    render: Option<PathBuf>,
    /// Print compact JSON on one line.
    #[arg(long)]
    compact: bool,
    #[command(flatten)]
    model: ModelArgs,
}

fn detect(a: DetectArgs) -> anyhow::Result<()> {
    let config = a.model.config()?;
    let frame = match (&a.input, &a.kitti, &a.frame, &a.points) {
        (Some(dir), _, Some(name), _) => {
            let drives = ryolo::frame::discover(dir)?;
            let (_, files) = ryolo::frame::find_frame(&drives, name)?;
            files.load(&config.limits)?
        }
        (None, Some(dir), Some(id), _) => KittiPaths::new(dir, id)?.load(&config.limits)?,
        (None, None, _, Some(p)) => ryolo::frame::FrameFiles {
            name: String::new(),
            points: p.clone(),
            image: a.image.clone().unwrap_or_default(),
            calib: a.calib.iter().chain(&a.calib_velo).cloned().collect(),
        }
        .load(&config.limits)?,
        _ => anyhow::bail!(
            "give --input DIR --frame NAME, --kitti DIR --frame ID, or --points F --image F --calib F"
        ),
    };
    let mut pipeline = Pipeline::load(&a.model.yolox(), config)?;
    let opts = Options {
        mode: a.mode,
        score_threshold: a.score_threshold,
        nms_threshold: a.nms_threshold,
        gate: a.gate,
        point_labels: a.point_labels,
        ..Options::default()
    };
    let out = pipeline.run(&frame, &opts)?;
    if let Some(path) = &a.render {
        ryolo::render::render(&frame, &out.result, &out.labels)
            .save(path)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    let json = if a.compact {
        serde_json::to_string(&out.result)?
    } else {
        serde_json::to_string_pretty(&out.result)?
    };
    println!("{json}");
    Ok(())
}

#[derive(Args)]
struct EvalArgs {
    /// KITTI-layout folder with label_2.
    #[arg(long)]
    kitti: PathBuf,
    /// Comma-separated frame ids (default: every frame with a label file).
    #[arg(long, value_delimiter = ',', conflicts_with = "fold")]
    frames: Vec<String>,
    /// One of the two fixed folds of the shared frames (`a` or `b`, README).
    #[arg(long)]
    fold: Option<String>,
    /// Comma-separated runs: a mode (with its own gate default: on for ryolo), MODE+gate or
    /// MODE+nogate.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "ryolo,full,full-native,full-native+gate"
    )]
    mode: Vec<ryolo::eval::Run>,
    /// The operating threshold: small objects, 3D, point labels and timings.
    #[arg(long, default_value_t = ryolo::eval::Thresholds::default().operating)]
    score_threshold: f32,
    /// The threshold of the AP runs (the whole precision-recall curve).
    #[arg(long, default_value_t = ryolo::eval::Thresholds::default().ap)]
    ap_threshold: f32,
    /// Most detector regions per frame in ryolo runs (the request option `max_regions`, 1-8).
    #[arg(long, default_value_t = Options::default().max_regions)]
    max_regions: usize,
    /// The detector's NMS IoU threshold in every run (the request option `nms_threshold`, 0-1).
    #[arg(long, default_value_t = Options::default().nms_threshold)]
    nms_threshold: f32,
    /// Print the report as JSON instead of markdown.
    #[arg(long)]
    json: bool,
    /// Also say, for each labelled object, the stage where it was lost or found, and for each
    /// false positive what it sat on.
    #[arg(long)]
    explain: bool,
    #[command(flatten)]
    model: ModelArgs,
}

fn eval(a: EvalArgs) -> anyhow::Result<()> {
    let config = a.model.config()?;
    let limits = config.limits;
    let frames = match (&a.fold, a.frames.is_empty()) {
        (Some(f), _) => ryolo::eval::fold(f)
            .ok_or_else(|| anyhow::anyhow!("--fold {f}: the folds are a and b"))?,
        (None, true) => ryolo::frame::kitti_frame_ids(&a.kitti)?,
        (None, false) => a.frames.clone(),
    };
    let base = Options {
        max_regions: a.max_regions,
        nms_threshold: a.nms_threshold,
        ..Options::default()
    };
    // The request option's field names the flag that set it: options.max_regions, --max-regions.
    base.validate().map_err(|e| match &e {
        ryolo::error::Error::Invalid { field, .. } => {
            let flag = field.trim_start_matches("options.").replace('_', "-");
            anyhow::anyhow!("--{flag}: {e}")
        }
        _ => anyhow::anyhow!("{e}"),
    })?;
    let mut pipeline = Pipeline::load(&a.model.yolox(), config)?;
    let thresholds = ryolo::eval::Thresholds {
        ap: a.ap_threshold,
        operating: a.score_threshold,
    };
    let evaluation = ryolo::eval::Evaluation {
        dir: &a.kitti,
        frames: &frames,
        runs: &a.mode,
        base,
        thresholds,
        explain: a.explain,
        limits,
    };
    let report = ryolo::eval::evaluate(&mut pipeline, &evaluation, |id, run, out| {
        eprintln!(
            "{id} {}: {} objects, {:.1} ms",
            run.label(),
            out.result.objects.len(),
            out.result.timings_ms.total
        );
    })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{}", ryolo::eval::markdown(&report));
        if let Some(e) = &report.explain {
            println!("{}", ryolo::eval::explain::markdown(e));
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Detect(a) => detect(a).map(|_| ExitCode::SUCCESS),
        Cmd::Eval(a) => eval(a).map(|_| ExitCode::SUCCESS),
        Cmd::Serve(a) => serve(a),
        Cmd::Label(a) => label(a),
        Cmd::Healthcheck(a) => healthcheck(a),
        Cmd::Params(a) => {
            if a.markdown {
                print!("{}", Config::markdown_table());
            } else {
                print!("{}", Config::help());
            }
            Ok(ExitCode::SUCCESS)
        }
    };
    match r {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
