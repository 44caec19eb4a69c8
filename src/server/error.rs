//! The one error type of both front ends: each variant has one HTTP status and one gRPC code.

use crate::error::Error;
use axum::http::{HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};

#[derive(Debug, Clone)]
pub enum ApiError {
    /// Malformed request (400), naming the field.
    BadRequest { field: String, message: String },
    /// Well-formed but unusable content (422), naming the field.
    Unprocessable { field: String, message: String },
    /// Over a configured limit (413).
    TooLarge { field: String, message: String },
    /// Wrong content type (415).
    UnsupportedMediaType(String),
    /// Queue full (429, Retry-After).
    Overloaded { retry_after_s: u64 },
    /// The caller's key holds its share of the pool while other keys are active (429,
    /// Retry-After).
    OverShare {
        key: String,
        share: usize,
        retry_after_s: u64,
    },
    /// Request bodies in flight over `--max-inflight-body-bytes` (503, Retry-After).
    Busy { retry_after_s: u64 },
    /// Model not loaded yet, or shutting down (503).
    NotReady(String),
    /// The request body stalled longer than the body read timeout (408).
    BodyTimeout { after_ms: u64 },
    /// The request's deadline passed before it ran (504).
    DeadlineExceeded(String),
    /// A server-side fault (500).
    Internal(String),
    /// No API key, or one not in the key file (401, `WWW-Authenticate: Bearer`).
    Unauthenticated(String),
}

impl ApiError {
    pub fn bad(field: impl Into<String>, message: impl Into<String>) -> Self {
        ApiError::BadRequest {
            field: field.into(),
            message: message.into(),
        }
    }

    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::BadRequest { .. } => StatusCode::BAD_REQUEST,
            ApiError::Unprocessable { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            ApiError::TooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            ApiError::Overloaded { .. } | ApiError::OverShare { .. } => {
                StatusCode::TOO_MANY_REQUESTS
            }
            ApiError::NotReady(_) | ApiError::Busy { .. } => StatusCode::SERVICE_UNAVAILABLE,
            ApiError::BodyTimeout { .. } => StatusCode::REQUEST_TIMEOUT,
            ApiError::DeadlineExceeded(_) => StatusCode::GATEWAY_TIMEOUT,
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
            ApiError::Unauthenticated(_) => StatusCode::UNAUTHORIZED,
        }
    }

    pub fn grpc_code(&self) -> tonic::Code {
        match self {
            ApiError::BadRequest { .. }
            | ApiError::Unprocessable { .. }
            | ApiError::UnsupportedMediaType(_) => tonic::Code::InvalidArgument,
            ApiError::TooLarge { .. }
            | ApiError::Overloaded { .. }
            | ApiError::OverShare { .. } => tonic::Code::ResourceExhausted,
            ApiError::NotReady(_) | ApiError::Busy { .. } => tonic::Code::Unavailable,
            ApiError::DeadlineExceeded(_) | ApiError::BodyTimeout { .. } => {
                tonic::Code::DeadlineExceeded
            }
            ApiError::Internal(_) => tonic::Code::Internal,
            ApiError::Unauthenticated(_) => tonic::Code::Unauthenticated,
        }
    }

    /// Short machine-readable name, also the `reason` label of the rejection metric.
    pub fn code(&self) -> &'static str {
        match self {
            ApiError::BadRequest { .. } => "bad_request",
            ApiError::Unprocessable { .. } => "unprocessable",
            ApiError::TooLarge { .. } => "too_large",
            ApiError::UnsupportedMediaType(_) => "unsupported_media_type",
            ApiError::Overloaded { .. } => "overloaded",
            ApiError::OverShare { .. } => "over_share",
            ApiError::NotReady(_) => "not_ready",
            ApiError::Busy { .. } => "busy",
            ApiError::BodyTimeout { .. } => "body_timeout",
            ApiError::DeadlineExceeded(_) => "deadline_exceeded",
            ApiError::Internal(_) => "internal",
            ApiError::Unauthenticated(_) => "unauthenticated",
        }
    }

    pub fn field(&self) -> Option<&str> {
        match self {
            ApiError::BadRequest { field, .. }
            | ApiError::Unprocessable { field, .. }
            | ApiError::TooLarge { field, .. } => Some(field),
            ApiError::BodyTimeout { .. } => Some("body"),
            _ => None,
        }
    }

    pub fn message(&self) -> String {
        match self {
            ApiError::BadRequest { field, message }
            | ApiError::Unprocessable { field, message }
            | ApiError::TooLarge { field, message } => {
                format!("{field}: {message}")
            }
            ApiError::UnsupportedMediaType(m)
            | ApiError::NotReady(m)
            | ApiError::DeadlineExceeded(m)
            | ApiError::Internal(m)
            | ApiError::Unauthenticated(m) => m.clone(),
            ApiError::Overloaded { retry_after_s } => {
                format!("the queue is full: retry after {retry_after_s} s")
            }
            ApiError::OverShare {
                key,
                share,
                retry_after_s,
            } => format!(
                "the key {key:?} holds its share of the server ({share} jobs queued or running) \
                 while other keys are waiting: retry after {retry_after_s} s"
            ),
            ApiError::Busy { retry_after_s } => {
                format!("too many request bodies in flight: retry after {retry_after_s} s")
            }
            ApiError::BodyTimeout { after_ms } => format!(
                "body: no data for {after_ms} ms (the body read timeout, --body-read-timeout-ms)"
            ),
        }
    }

    /// The gRPC status, with the HTTP-style status in `ryolo-status` metadata: gRPC codes
    /// are coarser (RESOURCE_EXHAUSTED is both "too large" and "overloaded") and clients must
    /// know which of the two to retry.
    pub fn to_status(&self) -> tonic::Status {
        let mut md = tonic::metadata::MetadataMap::new();
        md.insert("ryolo-status", self.status().as_u16().into());
        tonic::Status::with_metadata(self.grpc_code(), self.message(), md)
    }

    pub fn to_proto(&self) -> crate::proto::Error {
        crate::proto::Error {
            status: self.status().as_u16() as u32,
            code: format!("{:?}", self.grpc_code()),
            message: self.message(),
        }
    }
}

impl From<Error> for ApiError {
    fn from(e: Error) -> Self {
        match e {
            // Parse errors of the parts are 400; a frame whose parts parse but do not fit
            // together (calibration for another image) is 422.
            Error::Invalid { field, message } => ApiError::BadRequest { field, message },
            Error::Mismatch { field, message } => ApiError::Unprocessable { field, message },
            e @ Error::Deadline { .. } => ApiError::DeadlineExceeded(e.to_string()),
            Error::TooLarge {
                field,
                message,
                limit,
            } => ApiError::TooLarge {
                field,
                message: format!("{message} exceeds the limit of {limit}"),
            },
            e @ (Error::Detector { .. } | Error::Setup { .. } | Error::Io { .. }) => {
                ApiError::Internal(e.chain())
            }
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::json!({
            "error": { "code": self.code(), "message": self.message(), "field": self.field(), "status": self.status().as_u16() }
        });
        let mut resp = (self.status(), axum::Json(body)).into_response();
        if let ApiError::Overloaded { retry_after_s }
        | ApiError::Busy { retry_after_s }
        | ApiError::OverShare { retry_after_s, .. } = self
        {
            resp.headers_mut().insert(
                "retry-after",
                HeaderValue::from_str(&retry_after_s.to_string()).unwrap(),
            );
        }
        if let ApiError::Unauthenticated(_) = self {
            resp.headers_mut().insert(
                "www-authenticate",
                HeaderValue::from_static("Bearer realm=\"ryolo\""),
            );
        }
        resp
    }
}
