//! Client SDK for ryolo's HTTP API (feature `client`): typed results, a timeout that is also
//! sent as the request's deadline, and retries with exponential backoff on 429 and 503.
//! It needs only `api`: no pipeline, no ONNX Runtime. (gRPC clients use `proto::ryolo_client`.)

use crate::api::{DetectResult, Options};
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
}

impl ClientError {
    /// Worth retrying: the server was overloaded or not ready, or the connection failed.
    pub fn retryable(&self) -> bool {
        match self {
            ClientError::Server { status, .. } => matches!(status, 429 | 503),
            ClientError::Transport(e) => e.is_connect() || e.is_timeout(),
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
        }
    }

    pub async fn detect(
        &self,
        frame: &FrameBytes<'_>,
        options: &Options,
    ) -> Result<DetectResult, ClientError> {
        let mut delay = Duration::from_millis(100);
        let mut attempt = 0;
        loop {
            match self.detect_once(frame, options).await {
                Err(e) if e.retryable() && attempt < self.retries => {
                    attempt += 1;
                    tokio::time::sleep(delay).await;
                    delay *= 2;
                }
                other => return other,
            }
        }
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
        let resp = self
            .http
            .post(format!("{}/v1/detect", self.base))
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
