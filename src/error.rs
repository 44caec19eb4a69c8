//! One error type for the whole pipeline. The server maps each variant to one HTTP status and one
//! gRPC code (see `server::error`), so every caller sees the same message naming the field.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum Error {
    /// The request is malformed: the `field` names the part that is wrong.
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
    /// A configured limit was exceeded.
    #[error("{field}: {message} (limit {limit})")]
    TooLarge {
        field: String,
        message: String,
        limit: u64,
    },
    /// The detector or its runtime failed (a server-side fault, not the client's).
    #[error("detector: {0}")]
    Detector(String),
    /// Configuration or start-up problem (model file, ONNX Runtime library).
    #[error("setup: {0}")]
    Setup(String),
    #[error("io: {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }
    pub fn too_large(field: impl Into<String>, message: impl Into<String>, limit: u64) -> Self {
        Error::TooLarge {
            field: field.into(),
            message: message.into(),
            limit,
        }
    }
    pub fn io(path: impl Into<String>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    /// True when the client sent something wrong (4xx), false for server faults (5xx).
    pub fn is_client_error(&self) -> bool {
        matches!(self, Error::Invalid { .. } | Error::TooLarge { .. })
    }
}
