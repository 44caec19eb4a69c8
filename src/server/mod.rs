//! The service: HTTP (axum) and gRPC (tonic) front ends over one bounded worker pool, sharing
//! one error type and one set of Prometheus metrics. Graceful shutdown on SIGTERM/SIGINT.

pub mod auth;
pub mod body;
pub mod conn;
pub mod error;
pub mod grpc;
pub mod http;
pub mod metrics;
pub mod openapi;
pub mod pool;
pub mod queue;
pub mod share;

use crate::detect::yolox::YoloxConfig;
use crate::pipeline::Config as PipelineConfig;
use error::ApiError;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Builds a worker's detector instead of loading YOLOX from `ServerConfig::model`: for
/// embedding other backends, and for fault-injection tests.
#[derive(Clone)]
pub struct DetectorFactory(
    pub Arc<dyn Fn() -> crate::Result<Box<dyn crate::detect::Detector>> + Send + Sync>,
);

impl std::fmt::Debug for DetectorFactory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("DetectorFactory")
    }
}

#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub http_addr: SocketAddr,
    pub grpc_addr: SocketAddr,
    pub workers: usize,
    pub queue: usize,
    pub max_body_bytes: usize,
    /// Request body bytes held at once across all HTTP requests (uploading, queued or
    /// running); a request that would exceed it gets 503 with Retry-After. At least
    /// `max_body_bytes`.
    pub max_inflight_body_bytes: usize,
    /// Applied when the client sends no deadline; 0: none.
    pub default_timeout_ms: u64,
    /// Open connections and read timeouts.
    pub conn: conn::ConnLimits,
    pub model: YoloxConfig,
    pub pipeline: PipelineConfig,
    /// `None`: each worker loads YOLOX from `model`.
    pub detector: Option<DetectorFactory>,
    /// API keys (none: every caller is admitted).
    pub auth: auth::AuthConfig,
    /// An idle worker returns freed heap memory to the system (`malloc_trim`), 0.5 s into an
    /// idle spell and again at 1, 2 ... 64 s.
    pub trim_when_idle: bool,
}

/// A worker could not load its pipeline (model or runtime missing, broken or failing its
/// warm-up run): `serve` stops with this error and `ryolo serve` exits with status 2.
#[derive(Debug, thiserror::Error)]
#[error("cannot load the model: {}", .0.chain())]
pub struct ModelLoadFailed(pub crate::Error);

pub struct State {
    pub pool: Arc<pool::Pool>,
    pub metrics: Arc<metrics::Metrics>,
    pub config: ServerConfig,
    /// `max_inflight_body_bytes` in KiB permits.
    pub body_budget: Arc<tokio::sync::Semaphore>,
    /// `conn.max_connections` slots, shared by both listeners.
    pub connection_slots: Arc<tokio::sync::Semaphore>,
    /// Who may call.
    pub access: auth::Access,
}

/// Bound listeners, so tests can ask for port 0 and learn the ports.
pub struct Bound {
    pub http: tokio::net::TcpListener,
    pub grpc: tokio::net::TcpListener,
}

impl Bound {
    pub async fn bind(cfg: &ServerConfig) -> std::io::Result<Bound> {
        Ok(Bound {
            http: tokio::net::TcpListener::bind(cfg.http_addr).await?,
            grpc: tokio::net::TcpListener::bind(cfg.grpc_addr).await?,
        })
    }
}

/// Runs both front ends until `shutdown` resolves, then drains: stops accepting, answers what
/// is in flight, stops the workers.
pub async fn serve(
    cfg: ServerConfig,
    bound: Bound,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let access = auth::Access::start(&cfg.auth)?;
    let metrics = Arc::new(metrics::Metrics::new());
    let (pool, mut fatal) = pool::Pool::start(
        pool::PoolConfig {
            workers: cfg.workers,
            queue: cfg.queue,
            model: cfg.model.clone(),
            detector: cfg.detector.clone(),
            pipeline: cfg.pipeline.clone(),
            share_window: cfg.auth.share_window,
            trim_when_idle: cfg.trim_when_idle,
        },
        metrics.clone(),
    );
    let state = State::new(cfg, pool.clone(), metrics, access);
    let acceptor = |listener, front| conn::Acceptor {
        listener,
        front,
        slots: state.connection_slots.clone(),
        limits: state.config.conn,
        metrics: state.metrics.clone(),
    };
    let stop = broadcast(shutdown);
    let stopped = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|v| *v).await;
    };

    let app = http_app(state.clone());
    let http = acceptor(bound.http, conn::Front::Http);
    let http_task = tokio::spawn(serve_http(http, app, stopped(stop.clone())));

    let grpc = acceptor(bound.grpc, conn::Front::Grpc);
    let grpc_task = tokio::spawn(serve_grpc(state.clone(), grpc, stopped(stop))?);
    let served = async { tokio::join!(http_task, grpc_task) };
    let (h, g) = tokio::select! {
        r = served => r,
        Some(e) = fatal.recv() => {
            tracing::error!(error = %e.chain(), "cannot load the model");
            pool.close();
            return Err(ModelLoadFailed(e).into());
        }
    };
    h??;
    g??;
    pool.close();
    tracing::info!("stopped");
    Ok(())
}

impl State {
    fn new(
        cfg: ServerConfig,
        pool: Arc<pool::Pool>,
        metrics: Arc<metrics::Metrics>,
        access: auth::Access,
    ) -> Arc<State> {
        let budget_kib = cfg
            .max_inflight_body_bytes
            .max(cfg.max_body_bytes)
            .div_ceil(1024);
        let slots = cfg.conn.max_connections.max(1);
        Arc::new(State {
            pool,
            metrics,
            config: cfg,
            body_budget: Arc::new(tokio::sync::Semaphore::new(budget_kib)),
            connection_slots: Arc::new(tokio::sync::Semaphore::new(slots)),
            access,
        })
    }

    /// Admits a caller by its `Authorization` value (HTTP header or gRPC metadata), or refuses
    /// it with 401, counted in the rejections.
    pub fn authorize(&self, authorization: Option<&[u8]>) -> Result<share::Caller, ApiError> {
        self.access
            .check(authorization)
            .map(|name| name.map_or_else(share::Caller::anonymous, |n| share::Caller(n.into())))
            .inspect_err(|e| self.count(e))
    }

    /// A caller about to send a frame: 401 as `authorize`, or 429 when its key holds its
    /// share of the pool (both from the headers, before the body is read).
    pub fn admit_caller(&self, authorization: Option<&[u8]>) -> Result<share::Caller, ApiError> {
        let caller = self.authorize(authorization)?;
        self.pool
            .check_share(&caller)
            .inspect_err(|e| self.count(e))?;
        Ok(caller)
    }

    fn count(&self, e: &ApiError) {
        self.metrics.rejections.with_label_values(&[e.code()]).inc();
    }
}

/// A flag that turns true when `shutdown` resolves, for both front ends to watch.
fn broadcast(
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> tokio::sync::watch::Receiver<bool> {
    let (tx, rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        shutdown.await;
        tracing::info!("shutting down: draining in-flight requests");
        let _ = tx.send(true);
    });
    rx
}

/// The HTTP routes with request ids and tracing: every request gets an `x-request-id` (the
/// client's, or a new UUID), echoed in the response and carried by the request's log span.
fn http_app(state: Arc<State>) -> axum::Router {
    use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
    http::router(state)
        .layer(PropagateRequestIdLayer::x_request_id())
        .layer(
            tower_http::trace::TraceLayer::new_for_http().make_span_with(|req: &axum::http::Request<axum::body::Body>| {
                let id = req.headers().get("x-request-id").and_then(|v| v.to_str().ok()).unwrap_or("-");
                tracing::info_span!("http", method = %req.method(), path = %req.uri().path(), request_id = %id)
            }),
        )
        .layer(SetRequestIdLayer::x_request_id(MakeRequestUuid))
}

/// The gRPC server (the service, health that follows readiness, reflection) on `acceptor`'s
/// connections until `shutdown` resolves.
fn serve_grpc(
    state: Arc<State>,
    acceptor: conn::Acceptor,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<impl std::future::Future<Output = Result<(), tonic::transport::Error>>> {
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    // Both reflection versions: grpcurl and older tools still ask v1alpha.
    let reflection_builder = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(crate::proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection = reflection_builder().build_v1()?;
    let reflection_alpha = reflection_builder().build_v1alpha()?;
    let svc = crate::proto::ryolo_server::RyoloServer::new(grpc::Service {
        state: state.clone(),
    })
    .max_decoding_message_size(state.config.max_body_bytes)
    .max_encoding_message_size(64 << 20);
    // The key is checked from the metadata, before a message is read; health and reflection
    // stay open (probes carry no key).
    let gate = state.clone();
    let svc =
        tonic::service::interceptor::InterceptedService::new(svc, move |req: tonic::Request<()>| {
            let key = req.metadata().get("authorization").map(|v| v.as_bytes());
            let caller = gate.admit_caller(key).map_err(|e| e.to_status())?;
            let mut req = req;
            req.extensions_mut().insert(caller);
            Ok(req)
        });
    let pool = state.pool.clone();
    tokio::spawn(async move {
        type Svc = crate::proto::ryolo_server::RyoloServer<grpc::Service>;
        health_reporter.set_not_serving::<Svc>().await;
        while !pool.is_ready() {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        health_reporter.set_serving::<Svc>().await;
    });
    let incoming = futures::stream::unfold(acceptor, |a| async {
        let c = a.accept().await;
        Some((Ok::<_, std::io::Error>(c), a))
    });
    let conn = state.config.conn;
    let guard = body::Guard {
        budget: state.body_budget.clone(),
        read_timeout: conn.body_read_timeout(),
    };
    Ok(tonic::transport::Server::builder()
        // Connections whose peer stops answering pings are closed.
        .http2_keepalive_interval(Some(Duration::from_secs(30)))
        .http2_keepalive_timeout(Some(conn.header_read_timeout()))
        .layer(guard)
        .add_service(health_service)
        .add_service(reflection)
        .add_service(reflection_alpha)
        .add_service(svc)
        .serve_with_incoming_shutdown(incoming, shutdown))
}

/// The HTTP accept loop (HTTP/1 and h2c): hyper with the header read timeout, the body read
/// timeout on every request body, and graceful shutdown (idle connections close at once,
/// requests in flight are answered).
async fn serve_http(
    acceptor: conn::Acceptor,
    app: axum::Router,
    shutdown: impl std::future::Future<Output = ()>,
) -> std::io::Result<()> {
    use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
    let mut builder = hyper_util::server::conn::auto::Builder::new(TokioExecutor::new());
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(acceptor.limits.header_read_timeout());
    builder.http2().timer(TokioTimer::new());
    let svc = tower::ServiceBuilder::new()
        .layer(tower_http::timeout::RequestBodyTimeoutLayer::new(
            acceptor.limits.body_read_timeout(),
        ))
        .service(app);
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    tokio::pin!(shutdown);
    loop {
        let io = tokio::select! {
            c = acceptor.accept() => c,
            _ = &mut shutdown => break,
        };
        let hyper_svc = hyper_util::service::TowerToHyperService::new(svc.clone());
        let conn = builder
            .serve_connection_with_upgrades(TokioIo::new(io), hyper_svc)
            .into_owned();
        tokio::spawn(graceful.watch(conn));
    }
    drop(acceptor);
    graceful.shutdown().await;
    Ok(())
}

/// Resolves on SIGTERM or SIGINT.
pub async fn signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .expect("SIGTERM handler");
        tokio::select! {
            _ = ctrl_c => {},
            _ = term.recv() => {},
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}

/// The longest deadline a request may ask for; longer ones are clamped (and an `Instant` that
/// far out could overflow).
pub const MAX_TIMEOUT: Duration = Duration::from_secs(24 * 3600);

/// `now + d`, with `d` clamped to `MAX_TIMEOUT`.
pub fn deadline_after(d: Duration) -> Instant {
    Instant::now() + d.min(MAX_TIMEOUT)
}
