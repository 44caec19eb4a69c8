//! `ryolo serve`: the server's settings; the server itself is `ryolo::server`.

use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

use super::ModelArgs;

#[derive(Args)]
pub struct ServeArgs {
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
    /// API keys, one `name:key` a line: callers must send `Authorization: Bearer KEY` (gRPC:
    /// `authorization` metadata). Re-read on SIGHUP and when it changes. Unset: no keys.
    #[arg(long, env = "RYOLO_API_KEYS_FILE")]
    api_keys: Option<PathBuf>,
    /// How often the key file is checked for a change.
    #[arg(long, env = "RYOLO_API_KEYS_POLL_MS", default_value_t = 2000)]
    api_keys_poll_ms: u64,
    /// `/metrics` needs a key too (default: open, like the probes).
    #[arg(long, env = "RYOLO_METRICS_NEED_KEY")]
    metrics_need_key: bool,
    /// A key that sent a request within this long keeps its share of the pool (workers plus
    /// queue, split equally between active keys); a key alone may use all of it.
    #[arg(long, env = "RYOLO_SHARE_WINDOW_MS", default_value_t = 5000)]
    share_window_ms: u64,
    /// Give freed heap memory back to the system whenever the queue empties (glibc
    /// `malloc_trim`; `false` keeps it, as glibc does by default).
    #[arg(long, env = "RYOLO_TRIM_WHEN_IDLE", default_value_t = true, action = clap::ArgAction::Set)]
    trim_when_idle: bool,
    /// Log as JSON lines.
    #[arg(long, env = "RYOLO_LOG_JSON")]
    log_json: bool,
    #[command(flatten)]
    model: ModelArgs,
}

pub fn serve(a: ServeArgs) -> anyhow::Result<ExitCode> {
    init_logging(a.log_json);
    let cfg = a.server_config()?;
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
        tracing::info!(http = %bound.http.local_addr()?, grpc = %bound.grpc.local_addr()?, workers = cfg.workers, queue = cfg.queue, "listening");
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

/// Logs to stderr, filtered by `RYOLO_LOG` (default `info`), as JSON lines or text.
fn init_logging(json: bool) {
    let filter =
        tracing_subscriber::EnvFilter::try_from_env("RYOLO_LOG").unwrap_or_else(|_| "info".into());
    if json {
        tracing_subscriber::fmt()
            .json()
            .with_env_filter(filter)
            .init();
    } else {
        tracing_subscriber::fmt().with_env_filter(filter).init();
    }
}

impl ServeArgs {
    /// The server's settings; workers default to the cores over the inference threads.
    fn server_config(&self) -> anyhow::Result<ryolo::server::ServerConfig> {
        let a = self;
        let mut pipeline = a.model.config()?;
        pipeline.limits.max_points = a.max_points;
        pipeline.limits.max_image_pixels = a.max_image_pixels;
        let cores = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        let workers = a
            .workers
            .unwrap_or((cores / a.model.intra_threads.max(1)).max(1));
        Ok(ryolo::server::ServerConfig {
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
            trim_when_idle: a.trim_when_idle,
            auth: ryolo::server::auth::AuthConfig {
                keys_file: a.api_keys.clone(),
                poll: std::time::Duration::from_millis(a.api_keys_poll_ms),
                metrics_need_key: a.metrics_need_key,
                share_window: std::time::Duration::from_millis(a.share_window_ms),
            },
        })
    }
}
