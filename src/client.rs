//! Client SDK for ryolo's HTTP API (feature `client`): typed results, a timeout that is also
//! sent as the request's deadline, and retries with exponential backoff on 429 and 503.
//! It needs only `api` and the generated proto types: no pipeline, no ONNX Runtime.
//! `HttpClient` speaks the JSON/multipart API, `GrpcClient` the `ryolo.v1.Ryolo` service
//! (one frame, or many over one `DetectStream`).

use crate::api::{DetectResult, Options};
use crate::proto;
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The server answered with an error body (`status`, `code`, `message`).
    #[error("HTTP {status} {code}: {message}")]
    Server {
        status: u16,
        code: String,
        message: String,
    },
    #[error("transport: {0}")]
    Transport(#[from] reqwest::Error),
    #[error("gRPC transport: {0}")]
    GrpcTransport(#[from] tonic::transport::Error),
    /// The server's answer could not be read as a result.
    #[error("bad response: {0}")]
    Decode(String),
}

impl ClientError {
    /// Worth retrying: the server was overloaded or not ready, or the connection failed.
    pub fn retryable(&self) -> bool {
        match self {
            ClientError::Server { status, .. } => matches!(status, 429 | 503),
            ClientError::Transport(e) => e.is_connect() || e.is_timeout(),
            ClientError::GrpcTransport(_) => true,
            ClientError::Decode(_) => false,
        }
    }
}

/// Runs `attempt` until it succeeds, fails for good, or `retries` retries of retryable
/// failures (429, 503, connection) are spent; backoff 100 ms, doubling.
async fn with_retries<F, Fut>(retries: u32, mut attempt: F) -> Result<DetectResult, ClientError>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<DetectResult, ClientError>>,
{
    let mut delay = Duration::from_millis(100);
    let mut tries = 0;
    loop {
        match attempt().await {
            Err(e) if e.retryable() && tries < retries => {
                tries += 1;
                tokio::time::sleep(delay).await;
                delay *= 2;
            }
            other => return other,
        }
    }
}

#[derive(Clone, Debug)]
pub struct HttpClient {
    base: String,
    http: reqwest::Client,
    pub timeout: Duration,
    /// Retries after the first try (429/503/connection errors), backoff 100 ms doubling.
    pub retries: u32,
    /// Sent as `Authorization: Bearer KEY`; from `RYOLO_API_KEY` by default.
    pub api_key: Option<String>,
}

/// `RYOLO_API_KEY`, when set and not empty.
pub fn api_key_from_env() -> Option<String> {
    std::env::var("RYOLO_API_KEY")
        .ok()
        .filter(|k| !k.is_empty())
}

/// The gRPC `authorization` metadata for `key` (`Bearer KEY`); `None` when the key is not
/// valid metadata (printable ASCII only).
pub fn bearer_metadata(
    key: &str,
) -> Option<tonic::metadata::MetadataValue<tonic::metadata::Ascii>> {
    format!("Bearer {key}").parse().ok()
}

/// One frame bundle, as the client sends it.
pub struct FrameBytes<'a> {
    pub points: &'a [u8],
    pub image: &'a [u8],
    pub calib: &'a str,
}

impl HttpClient {
    pub fn new(base: impl Into<String>) -> HttpClient {
        HttpClient {
            base: base.into().trim_end_matches('/').to_string(),
            http: reqwest::Client::new(),
            timeout: Duration::from_secs(30),
            retries: 3,
            api_key: api_key_from_env(),
        }
    }

    pub async fn detect(
        &self,
        frame: &FrameBytes<'_>,
        options: &Options,
    ) -> Result<DetectResult, ClientError> {
        with_retries(self.retries, || self.detect_once(frame, options)).await
    }

    async fn detect_once(
        &self,
        frame: &FrameBytes<'_>,
        options: &Options,
    ) -> Result<DetectResult, ClientError> {
        let form = reqwest::multipart::Form::new()
            .part(
                "points",
                reqwest::multipart::Part::bytes(frame.points.to_vec()),
            )
            .part(
                "image",
                reqwest::multipart::Part::bytes(frame.image.to_vec()),
            )
            .part(
                "calib",
                reqwest::multipart::Part::text(frame.calib.to_string()),
            )
            .part(
                "options",
                reqwest::multipart::Part::text(
                    serde_json::to_string(options).expect("options serialise"),
                ),
            );
        let mut req = self.http.post(format!("{}/v1/detect", self.base));
        if let Some(k) = &self.api_key {
            req = req.bearer_auth(k);
        }
        let resp = req
            .header("x-request-timeout-ms", self.timeout.as_millis().to_string())
            .timeout(self.timeout)
            .multipart(form)
            .send()
            .await?;
        let status = resp.status().as_u16();
        if status == 200 {
            return Ok(resp.json().await?);
        }
        let body: serde_json::Value = resp.json().await.unwrap_or_default();
        let e = &body["error"];
        Err(ClientError::Server {
            status,
            code: e["code"].as_str().unwrap_or("unknown").to_string(),
            message: e["message"].as_str().unwrap_or("").to_string(),
        })
    }
}

/// HTTP-style status of a gRPC code, so both clients report errors alike (and `retryable`
/// means the same: 429 overloaded, 503 unavailable).
fn grpc_status(code: tonic::Code) -> u16 {
    use tonic::Code::*;
    match code {
        InvalidArgument => 400,
        FailedPrecondition => 422,
        OutOfRange | ResourceExhausted => 429,
        NotFound => 404,
        DeadlineExceeded => 504,
        Unavailable => 503,
        Cancelled => 499,
        _ => 500,
    }
}

impl From<tonic::Status> for ClientError {
    fn from(s: tonic::Status) -> ClientError {
        let status = s
            .metadata()
            .get("ryolo-status")
            .and_then(|v| v.to_str().ok()?.parse().ok())
            .unwrap_or_else(|| grpc_status(s.code()));
        ClientError::Server {
            status,
            code: format!("{:?}", s.code()),
            message: s.message().to_string(),
        }
    }
}

/// The typed result of a `DetectResponse`: the full JSON result, with the point labels from
/// their bytes field; a per-frame `error` (DetectStream) becomes `ClientError::Server`.
pub fn from_response(r: proto::DetectResponse) -> Result<DetectResult, ClientError> {
    if let Some(e) = r.error {
        return Err(ClientError::Server {
            status: e.status as u16,
            code: e.code,
            message: e.message,
        });
    }
    let mut out: DetectResult = serde_json::from_str(&r.result_json)
        .map_err(|e| ClientError::Decode(format!("result_json: {e}")))?;
    if !r.point_labels.is_empty() {
        out.point_labels = Some(r.point_labels);
    }
    Ok(out)
}

/// The proto form of `Options`.
pub fn to_proto_options(o: &Options) -> proto::Options {
    proto::Options {
        mode: o.mode.as_str().to_string(),
        score_threshold: Some(o.score_threshold),
        nms_threshold: Some(o.nms_threshold),
        gate: o.gate,
        point_labels: o.point_labels,
        max_regions: Some(o.max_regions as u32),
    }
}

/// gRPC client: same timeout and retry rules as `HttpClient`.
#[derive(Clone, Debug)]
pub struct GrpcClient {
    inner: proto::ryolo_client::RyoloClient<tonic::transport::Channel>,
    pub timeout: Duration,
    pub retries: u32,
    /// Sent as `authorization: Bearer KEY` metadata; from `RYOLO_API_KEY` by default.
    pub api_key: Option<String>,
}

impl GrpcClient {
    /// Adds the key's `authorization` metadata to `req`.
    fn authorize<T>(&self, req: &mut tonic::Request<T>) -> Result<(), ClientError> {
        if let Some(k) = &self.api_key {
            let v = bearer_metadata(k).ok_or_else(|| ClientError::Server {
                status: 400,
                code: "bad_request".into(),
                message: "the API key is not valid metadata (printable ASCII only)".into(),
            })?;
            req.metadata_mut().insert("authorization", v);
        }
        Ok(())
    }

    /// Connects to `url` (`http://host:port`), failing if the server cannot be reached.
    pub async fn connect(url: impl Into<String>) -> Result<GrpcClient, ClientError> {
        let inner = proto::ryolo_client::RyoloClient::connect(url.into()).await?;
        Ok(GrpcClient {
            // A result with point labels is ~1 byte a point plus its JSON; tonic's 4 MB default
            // would refuse the answer for a scan near the server's point limit.
            inner: inner.max_decoding_message_size(64 << 20),
            timeout: Duration::from_secs(30),
            retries: 3,
            api_key: api_key_from_env(),
        })
    }

    pub async fn detect(
        &self,
        frame: &FrameBytes<'_>,
        options: &Options,
    ) -> Result<DetectResult, ClientError> {
        with_retries(self.retries, || async {
            let mut req = tonic::Request::new(proto::DetectRequest {
                frame_id: String::new(),
                points: frame.points.to_vec(),
                image: frame.image.to_vec(),
                calib: frame.calib.to_string(),
                calib_velo: String::new(),
                options: Some(to_proto_options(options)),
            });
            req.set_timeout(self.timeout);
            self.authorize(&mut req)?;
            self.inner
                .clone()
                .detect(req)
                .await
                .map_err(ClientError::from)
                .and_then(|r| from_response(r.into_inner()))
        })
        .await
    }

    /// Opens a `DetectStream`: frames sent on the returned sender are answered, in order and
    /// tagged with their `frame_id`, on the returned stream. No retries here: a caller that
    /// streams decides what to resend (see `ryolo label`).
    pub async fn stream(
        &self,
        depth: usize,
    ) -> Result<
        (
            tokio::sync::mpsc::Sender<proto::DetectRequest>,
            tonic::Streaming<proto::DetectResponse>,
        ),
        ClientError,
    > {
        let (tx, rx) = tokio::sync::mpsc::channel(depth.max(1));
        let stream =
            futures::stream::unfold(rx, |mut rx| async move { rx.recv().await.map(|r| (r, rx)) });
        let mut req = tonic::Request::new(stream);
        self.authorize(&mut req)?;
        let resp = self.inner.clone().detect_stream(req).await?;
        Ok((tx, resp.into_inner()))
    }
}
