//! HTTP front end (axum).

use super::error::ApiError;
use super::pool::{FrameInput, Want};
use super::share::Caller;
use super::State;
use crate::api::{Class, Options};
use crate::frame::join_calib;
use axum::extract::{DefaultBodyLimit, FromRequest, Multipart, Request};
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, MethodRouter};
use axum::{Json, Router};
use base64::Engine;
use bytes::Bytes;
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

/// The parsed body: the three parts and the options.
pub(crate) struct Bundle {
    pub(crate) input: FrameInput,
    pub(crate) opts: Options,
}

/// JSON body: binary fields base64; calibration as KITTI text or as matrices.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonBody {
    points: String,
    image: String,
    calib: CalibJson,
    /// A raw drive's `calib_velo_to_cam.txt` (with `calib_cam_to_cam.txt` as `calib`).
    #[serde(default)]
    calib_velo: Option<String>,
    #[serde(default)]
    options: Option<Options>,
}

#[derive(serde::Deserialize)]
#[serde(untagged)]
enum CalibJson {
    Text(String),
    Matrices {
        #[serde(rename = "P2")]
        p2: Vec<f64>,
        #[serde(rename = "R0_rect")]
        r0_rect: Vec<f64>,
        #[serde(rename = "Tr_velo_to_cam")]
        tr_velo_to_cam: Vec<f64>,
    },
}

fn b64(field: &str, s: &str) -> Result<Bytes, ApiError> {
    base64::engine::general_purpose::STANDARD
        .decode(s.trim())
        .map(Bytes::from)
        .map_err(|e| ApiError::bad(field, format!("invalid base64: {e}")))
}

/// JSON with the path of a wrong field in the error (`options.point_labels`, not just
/// "line 1 column 22").
fn from_json<T: serde::de::DeserializeOwned>(bytes: &[u8], what: &str) -> Result<T, ApiError> {
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(de).map_err(
        |e: serde_path_to_error::Error<serde_json::Error>| {
            let path = e.path().to_string();
            // Broken or cut-off JSON is the document's fault, not the field's where it broke.
            let broken = e.inner().is_syntax() || e.inner().is_eof();
            let field = if broken || path == "." || path.is_empty() {
                what.to_string()
            } else if what == "body" {
                path
            } else {
                format!("{what}.{path}")
            };
            let e = e.into_inner();
            match what {
                "body" => ApiError::bad(field, format!("invalid JSON: {e}")),
                _ => ApiError::bad(field, format!("invalid {what} JSON: {e}")),
            }
        },
    )
}

fn parse_options(bytes: &[u8]) -> Result<Options, ApiError> {
    from_json(bytes, "options")
}

/// How far over the body limit a declared length may be and still be read (and dropped)
/// before the 413.
const DRAIN_SLACK: u64 = 16 << 20;

/// The body length the request declares (`Content-Length`), if any.
fn declared_length(headers: &HeaderMap) -> Option<u64> {
    headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok()?.parse::<u64>().ok())
}

/// Reads and drops a refused request's body when its declared length is at most `max_body`
/// plus `DRAIN_SLACK` (memory stays flat), so the client, still writing it, reads the answer
/// instead of a reset; a far larger one is not read at all.
async fn drain(req: Request, max_body: usize) {
    if declared_length(req.headers()).is_some_and(|n| n <= max_body as u64 + DRAIN_SLACK) {
        let mut data = req.into_body().into_data_stream();
        while let Some(Ok(_)) = futures::StreamExt::next(&mut data).await {}
    }
}

/// The body read timeout's error, else `other`.
fn body_error(e: &(dyn std::error::Error + 'static), timeout_ms: u64, other: ApiError) -> ApiError {
    if super::conn::is_body_timeout(e) {
        ApiError::BodyTimeout {
            after_ms: timeout_ms,
        }
    } else {
        other
    }
}

/// Parses the body; `timeout_ms` is the body read timeout, named when it ends the upload.
pub(crate) async fn bundle(
    req: Request,
    max_body: usize,
    timeout_ms: u64,
) -> Result<Bundle, ApiError> {
    // A declared length over the limit is refused before a byte of the body is kept.
    if let Some(n) = declared_length(req.headers()).filter(|&n| n > max_body as u64) {
        drain(req, max_body).await;
        return Err(ApiError::TooLarge {
            field: "body".into(),
            message: format!("{n} bytes exceeds the limit of {max_body}"),
        });
    }
    let ct = req
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_ascii_lowercase();
    if ct.starts_with("multipart/form-data") {
        multipart_bundle(req, timeout_ms).await
    } else if ct.starts_with("application/json") {
        json_bundle(req, max_body, timeout_ms).await
    } else {
        Err(ApiError::UnsupportedMediaType(format!(
            "content type {ct:?}: send multipart/form-data (parts points, image, calib, calib_velo, options) or application/json"
        )))
    }
}

/// The parts of a multipart body, each at most once.
#[derive(Default)]
struct Parts {
    points: Option<Bytes>,
    image: Option<Bytes>,
    calib: Option<Bytes>,
    calib_velo: Option<Bytes>,
    options: Option<Bytes>,
}

impl Parts {
    /// Keeps part `name`; an unknown or repeated part is an error naming it.
    fn put(&mut self, name: &str, data: Bytes) -> Result<(), ApiError> {
        let slot = match name {
            "points" => &mut self.points,
            "image" => &mut self.image,
            "calib" => &mut self.calib,
            "calib_velo" => &mut self.calib_velo,
            "options" => &mut self.options,
            other => {
                return Err(ApiError::bad(
                    other.to_string(),
                    "unknown part (expected points, image, calib, calib_velo, options)",
                ))
            }
        };
        if slot.replace(data).is_some() {
            return Err(ApiError::bad(name, "duplicated part"));
        }
        Ok(())
    }

    fn into_bundle(self) -> Result<Bundle, ApiError> {
        let need =
            |v: Option<Bytes>, name: &str| v.ok_or_else(|| ApiError::bad(name, "missing part"));
        let text = |v: Bytes, name: &str| {
            String::from_utf8(v.to_vec()).map_err(|_| ApiError::bad(name, "not UTF-8 text"))
        };
        let calib = text(need(self.calib, "calib")?, "calib")?;
        let calib_velo = self.calib_velo.map(|v| text(v, "calib_velo")).transpose()?;
        Ok(Bundle {
            input: FrameInput {
                points: need(self.points, "points")?,
                image: need(self.image, "image")?,
                calib: join_calib(calib, calib_velo),
            },
            opts: self
                .options
                .map(|o| parse_options(&o))
                .transpose()?
                .unwrap_or_default(),
        })
    }
}

async fn multipart_bundle(req: Request, timeout_ms: u64) -> Result<Bundle, ApiError> {
    let mut mp = Multipart::from_request(req, &())
        .await
        .map_err(|e| ApiError::bad("body", format!("bad multipart body: {e}")))?;
    let multipart_error = |e| multipart_error(e, timeout_ms);
    let mut parts = Parts::default();
    while let Some(field) = mp.next_field().await.map_err(multipart_error)? {
        let name = field.name().unwrap_or("").to_string();
        let data = field.bytes().await.map_err(multipart_error)?;
        parts.put(&name, data)?;
    }
    parts.into_bundle()
}

async fn json_bundle(req: Request, max_body: usize, timeout_ms: u64) -> Result<Bundle, ApiError> {
    // Bounded: a chunked body with no length stops at the limit too.
    let body = axum::body::to_bytes(req.into_body(), max_body)
        .await
        .map_err(|e| {
            let too_large = ApiError::TooLarge {
                field: "body".into(),
                message: format!("{e} (limit {max_body} bytes)"),
            };
            body_error(&e, timeout_ms, too_large)
        })?;
    let j: JsonBody = from_json(&body, "body")?;
    let calib = calib_text(j.calib)?;
    Ok(Bundle {
        input: FrameInput {
            points: b64("points", &j.points)?,
            image: b64("image", &j.image)?,
            calib: join_calib(calib, j.calib_velo),
        },
        opts: j.options.unwrap_or_default(),
    })
}

/// A JSON body's calibration as KITTI calib text.
fn calib_text(calib: CalibJson) -> Result<String, ApiError> {
    let (p2, r0_rect, tr_velo_to_cam) = match calib {
        CalibJson::Text(t) => return Ok(t),
        CalibJson::Matrices {
            p2,
            r0_rect,
            tr_velo_to_cam,
        } => (p2, r0_rect, tr_velo_to_cam),
    };
    let row = |name: &str, v: &[f64], n: usize| {
        if v.len() != n {
            return Err(ApiError::bad(
                format!("calib.{name}"),
                format!("expected {n} numbers, found {}", v.len()),
            ));
        }
        let numbers: Vec<String> = v.iter().map(|x| format!("{x:e}")).collect();
        Ok(format!("{name}: {}\n", numbers.join(" ")))
    };
    Ok(row("P2", &p2, 12)?
        + &row("R0_rect", &r0_rect, 9)?
        + &row("Tr_velo_to_cam", &tr_velo_to_cam, 12)?)
}

fn multipart_error(e: axum::extract::multipart::MultipartError, timeout_ms: u64) -> ApiError {
    let s = e.to_string();
    let other = if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::TooLarge {
            field: "body".into(),
            message: s,
        }
    } else {
        ApiError::bad("body", format!("bad multipart body: {s}"))
    };
    body_error(&e, timeout_ms, other)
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
