//! One error type for the whole pipeline. The server maps each variant to one HTTP status and one
//! gRPC code (see `server::error`), so every caller sees the same message naming the field.

use thiserror::Error;

/// A lower-level error kept as the source (ONNX Runtime's, a serialiser's).
pub type Source = Box<dyn std::error::Error + Send + Sync + 'static>;

#[derive(Debug, Error)]
pub enum Error {
    /// The request is malformed: the `field` names the part that is wrong.
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
    /// Every part parses, but they do not fit together (a calibration for another camera
    /// than the image's): `field` names the part to fix.
    #[error("{field}: {message}")]
    Mismatch { field: String, message: String },
    /// A configured limit was exceeded.
    #[error("{field}: {message} (limit {limit})")]
    TooLarge {
        field: String,
        message: String,
        limit: u64,
    },
    /// The caller's deadline passed while the pipeline ran: it stopped at `stage`.
    #[error("the deadline passed during {stage}")]
    Deadline { stage: &'static str },
    /// The detector or its runtime failed (a server-side fault, not the client's).
    #[error("detector: {message}")]
    Detector {
        message: String,
        #[source]
        source: Option<Source>,
    },
    /// Configuration or start-up problem (model file, ONNX Runtime library).
    #[error("setup: {message}")]
    Setup {
        message: String,
        #[source]
        source: Option<Source>,
    },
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
    pub fn mismatch(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Mismatch {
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
    /// A detector fault with no lower-level cause.
    pub fn detector(message: impl Into<String>) -> Self {
        Error::Detector {
            message: message.into(),
            source: None,
        }
    }
    /// A detector fault caused by `source` (ONNX Runtime's error), kept for `Error::source`.
    pub fn detector_from(
        message: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Error::Detector {
            message: message.into(),
            source: Some(Box::new(source)),
        }
    }
    pub fn setup(message: impl Into<String>) -> Self {
        Error::Setup {
            message: message.into(),
            source: None,
        }
    }
    pub fn setup_from(
        message: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Error::Setup {
            message: message.into(),
            source: Some(Box::new(source)),
        }
    }
    /// True when the client sent something wrong (4xx), false for server faults (5xx).
    pub fn is_client_error(&self) -> bool {
        matches!(
            self,
            Error::Invalid { .. } | Error::Mismatch { .. } | Error::TooLarge { .. }
        )
    }
    /// The message with its chain of sources, for logs and 500 bodies.
    pub fn chain(&self) -> String {
        let mut s = self.to_string();
        let mut cur = std::error::Error::source(self);
        while let Some(e) = cur {
            let t = e.to_string();
            if !s.contains(&t) {
                s.push_str(": ");
                s.push_str(&t);
            }
            cur = e.source();
        }
        s
    }
}

/// What a panic said (its `&str` or `String` payload).
pub fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "unknown panic".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_are_kept() {
        let io = std::io::Error::other("disk on fire");
        let e = Error::detector_from("run failed", io);
        assert!(std::error::Error::source(&e).is_some());
        assert_eq!(e.chain(), "detector: run failed: disk on fire");
        assert!(!e.is_client_error());
        assert!(Error::mismatch("calib.P2", "x").is_client_error());
    }
}
