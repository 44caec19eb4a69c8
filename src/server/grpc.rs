//! gRPC front end (tonic): `ryolo.v1.Ryolo` with Detect and DetectStream.

use super::body::Ledger;
use super::error::ApiError;
use super::pool::{FrameInput, Want};
use super::share::Caller;
use super::State;
use crate::api::{self, Mode, Options};
use crate::proto::{self, ryolo_server::Ryolo};
use futures::{Stream, StreamExt};
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tonic::{Request, Response, Status, Streaming};

pub struct Service {
    pub state: Arc<State>,
}

pub(crate) fn options(o: Option<proto::Options>) -> Result<Options, ApiError> {
    let d = Options::default();
    let Some(o) = o else { return Ok(d) };
    Ok(Options {
        mode: if o.mode.is_empty() {
            d.mode
        } else {
            o.mode
                .parse::<Mode>()
                .map_err(|e| ApiError::bad("options.mode", e))?
        },
        score_threshold: o.score_threshold.unwrap_or(d.score_threshold),
        nms_threshold: o.nms_threshold.unwrap_or(d.nms_threshold),
        gate: o.gate,
        point_labels: o.point_labels,
        max_regions: o.max_regions.map(|v| v as usize).unwrap_or(d.max_regions),
    })
}

fn to_proto(frame_id: String, r: &api::DetectResult) -> proto::DetectResponse {
    proto::DetectResponse {
        frame_id,
        objects: r
            .objects
            .iter()
            .map(|o| proto::Object {
                id: o.id,
                class: o.class.clone(),
                class_id: o.class_id.id() as u32,
                score: o.score,
                source: serde_json::to_value(o.source)
                    .unwrap()
                    .as_str()
                    .unwrap_or("")
                    .to_string(),
                box_2d: o.box_2d.to_array().to_vec(),
                clusters: o.clusters.clone(),
                num_points: o.num_points,
                box_3d: o.box_3d.as_ref().map(|b| proto::Box3d {
                    center: b.center.to_vec(),
                    size: b.size.to_vec(),
                    yaw: b.yaw,
                    location_cam: b.location_cam.to_vec(),
                    rotation_y: b.rotation_y,
                    heading_ambiguous: b.heading_ambiguous,
                    facing_known: b.facing_known,
                    facing_evidence: b.facing_evidence.name().into(),
                }),
                distance_m: o.distance_m,
                camera_score: o.camera_score,
                truncation: o.truncation,
                occlusion: o
                    .occlusion
                    .map_or_else(String::new, |v| v.name().to_string()),
                class_evidence: o.class_evidence.name().into(),
            })
            .collect(),
        timings_ms: r
            .timings_ms
            .stages()
            .iter()
            .map(|(k, v)| (k.to_string(), *v))
            .collect(),
        point_labels: r.point_labels.clone().unwrap_or_default(),
        // The labels travel once, as bytes: the JSON copy would be ~4 bytes a point.
        result_json: serde_json::to_string(&api::DetectResult {
            point_labels: None,
            ..r.clone()
        })
        .unwrap_or_default(),
        error: None,
    }
}

/// `grpc-timeout`: an integer and a unit (H M S m u n); clamped to `MAX_TIMEOUT` (gRPC clients
/// send huge values to mean "none").
fn grpc_deadline(md: &tonic::metadata::MetadataMap, default_ms: u64) -> Option<Instant> {
    let parsed = md
        .get("grpc-timeout")
        .and_then(|v| v.to_str().ok())
        .and_then(|s| {
            let (num, unit) = s.split_at(s.len().checked_sub(1)?);
            let n: u64 = num.parse().ok()?;
            Some(match unit {
                "H" => Duration::from_secs(n.saturating_mul(3600)),
                "M" => Duration::from_secs(n.saturating_mul(60)),
                "S" => Duration::from_secs(n),
                "m" => Duration::from_millis(n),
                "u" => Duration::from_micros(n),
                "n" => Duration::from_nanos(n),
                _ => return None,
            })
        });
    match parsed {
        Some(d) => Some(super::deadline_after(d)),
        None if default_ms > 0 => Some(super::deadline_after(Duration::from_millis(default_ms))),
        None => None,
    }
}

async fn one(
    state: &State,
    caller: &Caller,
    req: proto::DetectRequest,
    deadline: Option<Instant>,
) -> Result<proto::DetectResponse, ApiError> {
    let opts = options(req.options)?;
    let input = FrameInput {
        points: req.points.into(),
        image: req.image.into(),
        calib: crate::frame::join_calib(req.calib, Some(req.calib_velo)),
    };
    let reply = state
        .pool
        .run(caller, input, opts, Want::Result, deadline)
        .await?;
    Ok(to_proto(req.frame_id, &reply.result))
}

fn record(state: &State, route: &str, t0: Instant, err: Option<&ApiError>) {
    let code = err
        .map(|e| format!("{:?}", e.grpc_code()))
        .unwrap_or_else(|| "Ok".into());
    state
        .metrics
        .requests
        .with_label_values(&["grpc", route, "POST", &code])
        .inc();
    state
        .metrics
        .latency
        .with_label_values(&["grpc", route])
        .observe(t0.elapsed().as_secs_f64());
    if let Some(e) = err {
        state
            .metrics
            .rejections
            .with_label_values(&[e.code()])
            .inc();
    }
}

/// The caller the interceptor admitted (anonymous on a server without keys).
fn caller_of<T>(request: &Request<T>) -> Caller {
    request
        .extensions()
        .get::<Caller>()
        .cloned()
        .unwrap_or_else(Caller::anonymous)
}

struct ReleaseOnDrop(Ledger, usize);

impl Drop for ReleaseOnDrop {
    fn drop(&mut self) {
        self.0.release(self.1);
    }
}

type ResponseStream = Pin<Box<dyn Stream<Item = Result<proto::DetectResponse, Status>> + Send>>;

#[tonic::async_trait]
impl Ryolo for Service {
    async fn detect(
        &self,
        request: Request<proto::DetectRequest>,
    ) -> Result<Response<proto::DetectResponse>, Status> {
        let t0 = Instant::now();
        let deadline = grpc_deadline(request.metadata(), self.state.config.default_timeout_ms);
        // The body's bytes stay counted until the answer.
        let _held = request.extensions().get::<Ledger>().cloned();
        let caller = caller_of(&request);
        let r = one(&self.state, &caller, request.into_inner(), deadline).await;
        record(&self.state, "Detect", t0, r.as_ref().err());
        r.map(Response::new).map_err(|e| e.to_status())
    }

    type DetectStreamStream = ResponseStream;

    async fn detect_stream(
        &self,
        request: Request<Streaming<proto::DetectRequest>>,
    ) -> Result<Response<ResponseStream>, Status> {
        let state = self.state.clone();
        let default_ms = state.config.default_timeout_ms;
        // As many frames in flight as there are workers; responses keep the request order.
        let depth = state.pool.workers.max(1);
        let ledger = request
            .extensions()
            .get::<Ledger>()
            .cloned()
            .unwrap_or_default();
        let key = request
            .metadata()
            .get("authorization")
            .map(|v| v.as_bytes().to_vec());
        let out = request
            .into_inner()
            .map(move |item| {
                let state = state.clone();
                let ledger = ledger.clone();
                let key = key.clone();
                async move {
                    let req = item?;
                    // A key revoked while the stream is open ends it at its next message.
                    let caller = state.authorize(key.as_deref()).map_err(|e| e.to_status())?;
                    // A message's bytes (and its 5-byte gRPC prefix) go back when it is answered.
                    let _release = ReleaseOnDrop(ledger, prost::Message::encoded_len(&req) + 5);
                    let t0 = Instant::now();
                    let id = req.frame_id.clone();
                    let dl = (default_ms > 0)
                        .then(|| super::deadline_after(Duration::from_millis(default_ms)));
                    let r = one(&state, &caller, req, dl).await;
                    record(&state, "DetectStream", t0, r.as_ref().err());
                    Ok(r.unwrap_or_else(|e| proto::DetectResponse {
                        frame_id: id,
                        error: Some(e.to_proto()),
                        ..Default::default()
                    }))
                }
            })
            .buffered(depth);
        Ok(Response::new(Box::pin(out)))
    }
}
