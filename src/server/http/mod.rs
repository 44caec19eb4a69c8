//! HTTP front end (axum): routes, keys, the request's run and its response; `parse` reads
//! the body.

mod parse;

use super::error::ApiError;
use super::pool::Want;
use super::share::Caller;
use super::State;
use crate::api::{Class, Options};
use axum::extract::{DefaultBodyLimit, Request};
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, MethodRouter};
use axum::{Json, Router};
pub(crate) use parse::bundle;
use parse::{declared_length, drain};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Every route with its one method: the router is built from this list, and a test holds the
/// OpenAPI document to it.
pub fn routes() -> Vec<(&'static str, Method, MethodRouter<Arc<State>>)> {
    vec![
        ("/v1/detect", Method::POST, post(detect)),
        ("/v1/render", Method::POST, post(render)),
        ("/healthz", Method::GET, get(|| async { "ok" })),
        ("/readyz", Method::GET, get(readyz)),
        ("/metrics", Method::GET, get(metrics)),
        ("/v1/info", Method::GET, get(info)),
        ("/openapi.json", Method::GET, get(super::openapi::serve)),
    ]
}

pub fn router(state: Arc<State>) -> Router {
    let limit = state.config.max_body_bytes;
    routes()
        .into_iter()
        .fold(Router::new(), |r, (path, _, handler)| {
            r.route(path, handler)
        })
        .fallback(move |req: Request| async move {
            // Read (and drop) the body first, up to the limit: a client still sending a scan
            // to a mistyped URL then gets the 404, not a reset connection.
            let _ = axum::body::to_bytes(req.into_body(), limit).await;
            ApiError::bad("path", "no such route (see /openapi.json)")
                .with_status(StatusCode::NOT_FOUND)
        })
        .layer(DefaultBodyLimit::max(limit))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            require_key,
        ))
        .with_state(state)
}

/// The most of an unauthenticated request's body read off (and dropped) before its 401 ...
const REFUSED_DRAIN_BYTES: u64 = 16 << 20;
/// ... while no pause between its pieces is longer than this.
const REFUSED_DRAIN_PAUSE: Duration = Duration::from_millis(100);

async fn drain_refused(req: Request) {
    if declared_length(req.headers()).is_some_and(|n| n > REFUSED_DRAIN_BYTES) {
        return;
    }
    let mut data = req.into_body().into_data_stream();
    let mut seen = 0u64;
    while seen <= REFUSED_DRAIN_BYTES {
        let next = futures::StreamExt::next(&mut data);
        match tokio::time::timeout(REFUSED_DRAIN_PAUSE, next).await {
            Ok(Some(Ok(chunk))) => seen += chunk.len() as u64,
            _ => return,
        }
    }
}

/// Paths a caller without a key may use: the probes (the kubelet has no key), and the metrics
/// unless `metrics_need_key`.
fn open_path(state: &State, path: &str) -> bool {
    matches!(path, "/healthz" | "/readyz")
        || (path == "/metrics" && !state.config.auth.metrics_need_key)
}

/// 401 before the body is read for a caller without a valid key (when keys are configured).
async fn require_key(
    axum::extract::State(state): axum::extract::State<Arc<State>>,
    req: Request,
    next: axum::middleware::Next,
) -> Response {
    let mut req = req;
    if !open_path(&state, req.uri().path()) {
        let key = req
            .headers()
            .get(header::AUTHORIZATION)
            .map(|v| v.as_bytes());
        match state.authorize(key) {
            Ok(caller) => {
                req.extensions_mut().insert(caller);
            }
            Err(e) => {
                // What the caller is still sending is read off and dropped first, while it
                // keeps coming, so that it reads the 401 and not a reset connection; a body
                // that stalls, or is declared over `REFUSED_DRAIN_BYTES`, is left unread.
                drain_refused(req).await;
                return e.into_response();
            }
        }
    }
    next.run(req).await
}

impl ApiError {
    fn with_status(self, s: StatusCode) -> Response {
        let mut r = self.into_response();
        *r.status_mut() = s;
        r
    }
}

/// `x-request-timeout-ms` (1 ms or more; values beyond `MAX_TIMEOUT` are clamped to it), else
/// the server's default (0: none).
fn deadline(headers: &HeaderMap, default_ms: u64) -> Result<Option<Instant>, ApiError> {
    let ms = match headers.get("x-request-timeout-ms") {
        Some(v) => {
            let ms = v
                .to_str()
                .ok()
                .and_then(|s| s.trim().parse::<i128>().ok())
                .ok_or_else(|| ApiError::bad("x-request-timeout-ms", "not an integer"))?;
            if ms <= 0 {
                return Err(ApiError::bad(
                    "x-request-timeout-ms",
                    format!("{ms}: the timeout must be at least 1 ms"),
                ));
            }
            ms.min(u64::MAX as i128) as u64
        }
        None if default_ms == 0 => return Ok(None),
        None => default_ms,
    };
    Ok(Some(super::deadline_after(Duration::from_millis(ms))))
}

async fn run(
    state: &State,
    headers: &HeaderMap,
    req: Request,
    want: Want,
) -> Result<super::pool::Reply, ApiError> {
    // The deadline counts from arrival, but a bad header is reported after the body is read:
    // answering before it would make the server close a connection the client is still
    // writing to, and the client would see a reset instead of the 400.
    let dl = deadline(headers, state.config.default_timeout_ms);
    let caller = req
        .extensions()
        .get::<Caller>()
        .cloned()
        .unwrap_or_else(Caller::anonymous);
    // A key holding its share of the pool is refused before its body is read.
    if let Err(e) = state.pool.check_share(&caller) {
        drain_refused(req).await;
        return Err(e);
    }
    // The body's bytes are held from here to the answer: its declared length (or the body
    // limit, when none is declared) must fit the budget of bytes in flight.
    let max_body = state.config.max_body_bytes;
    let claim = declared_length(headers)
        .unwrap_or(max_body as u64)
        .min(max_body as u64);
    let permits = u32::try_from(claim.div_ceil(1024).max(1)).unwrap_or(u32::MAX);
    let Ok(_held) = state.body_budget.clone().try_acquire_many_owned(permits) else {
        drain(req, max_body).await;
        return Err(ApiError::Busy { retry_after_s: 1 });
    };
    let b = bundle(req, max_body, state.config.conn.body_read_timeout_ms).await?;
    let dl = dl?;
    state.pool.run(&caller, b.input, b.opts, want, dl).await
}

fn record(state: &State, route: &str, status: StatusCode, t0: Instant, err: Option<&ApiError>) {
    let m = &state.metrics;
    m.requests
        .with_label_values(&["http", route, "POST", status.as_str()])
        .inc();
    m.latency
        .with_label_values(&["http", route])
        .observe(t0.elapsed().as_secs_f64());
    if let Some(e) = err {
        m.rejections.with_label_values(&[e.code()]).inc();
    }
}

fn timing_headers(r: &crate::api::DetectResult) -> Vec<(header::HeaderName, HeaderValue)> {
    let t = &r.timings_ms;
    let st = [
        ("queue", t.queue),
        ("decode", t.decode),
        ("segmentation", t.segmentation),
        ("detection", t.detection),
        ("fusion", t.fusion),
        ("total", t.total),
    ];
    let server_timing = st
        .iter()
        .map(|(k, v)| format!("{k};dur={v:.2}"))
        .collect::<Vec<_>>()
        .join(", ");
    let mut h = vec![(
        header::HeaderName::from_static("server-timing"),
        HeaderValue::from_str(&server_timing).unwrap(),
    )];
    for (k, v) in st {
        h.push((
            header::HeaderName::from_bytes(format!("x-ryolo-{k}-ms").as_bytes()).unwrap(),
            HeaderValue::from_str(&format!("{v:.3}")).unwrap(),
        ));
    }
    h
}

async fn detect(
    axum::extract::State(state): axum::extract::State<Arc<State>>,
    headers: HeaderMap,
    req: Request,
) -> Response {
    respond(&state, "/v1/detect", &headers, req, Want::Result).await
}

async fn render(
    axum::extract::State(state): axum::extract::State<Arc<State>>,
    headers: HeaderMap,
    req: Request,
) -> Response {
    respond(&state, "/v1/render", &headers, req, Want::Render).await
}

/// Both POST routes: run the frame, count it, answer with the result JSON or the PNG, and
/// the stage timings as headers.
async fn respond(
    state: &State,
    route: &str,
    headers: &HeaderMap,
    req: Request,
    want: Want,
) -> Response {
    let t0 = Instant::now();
    match run(state, headers, req, want).await {
        Ok(reply) => {
            record(state, route, StatusCode::OK, t0, None);
            let mut resp = match reply.png {
                Some(png) => ([(header::CONTENT_TYPE, "image/png")], png).into_response(),
                None => Json(&reply.result).into_response(),
            };
            resp.headers_mut().extend(timing_headers(&reply.result));
            resp
        }
        Err(e) => {
            record(state, route, e.status(), t0, Some(&e));
            e.into_response()
        }
    }
}

async fn readyz(axum::extract::State(state): axum::extract::State<Arc<State>>) -> Response {
    if state.pool.is_ready() {
        (StatusCode::OK, "ready").into_response()
    } else {
        ApiError::NotReady("model loading".into()).into_response()
    }
}

async fn metrics(axum::extract::State(state): axum::extract::State<Arc<State>>) -> Response {
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        state.metrics.render(),
    )
        .into_response()
}

async fn info(
    axum::extract::State(state): axum::extract::State<Arc<State>>,
) -> Json<serde_json::Value> {
    let c = &state.config;
    let service = [
        Class::Car,
        Class::Pedestrian,
        Class::Cyclist,
        Class::Truck,
        Class::Obstacle,
    ];
    let classes: Vec<&str> = service
        .iter()
        .map(|c| c.name())
        .chain(["<other COCO names>"])
        .collect();
    // The pipeline's limits (`limits.*` parameters) and the server's own.
    // Through text: `to_value` widens f32 to f64 (0.01 would read 0.009999999776).
    let text = serde_json::to_string(&c.pipeline.limits).expect("limits serialise");
    let mut limits: serde_json::Value = serde_json::from_str(&text).expect("limits parse");
    limits["max_body_bytes"] = c.max_body_bytes.into();
    limits["max_inflight_body_bytes"] = c.max_inflight_body_bytes.into();
    limits["queue"] = state.pool.queue.into();
    limits["workers"] = state.pool.workers.into();
    limits["default_timeout_ms"] = c.default_timeout_ms.into();
    limits["max_connections"] = c.conn.max_connections.into();
    limits["header_read_timeout_ms"] = c.conn.header_read_timeout_ms.into();
    limits["body_read_timeout_ms"] = c.conn.body_read_timeout_ms.into();
    Json(serde_json::json!({
        "version": crate::api::VERSION,
        "model": *state.pool.model.lock().unwrap(),
        "ready": state.pool.is_ready(),
        "modes": ["ryolo", "full", "full-native"],
        "classes": classes,
        "point_labels": Class::ALL.iter().map(|c| serde_json::json!({"value": c.id(), "name": c.name()})).collect::<Vec<_>>(),
        "defaults": Options::default(),
        "limits": limits,
    }))
}
