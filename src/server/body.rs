//! gRPC request bodies: their bytes count against the in-flight budget from arrival until
//! the job of their message ends, and a body that stalls ends after the body read timeout.
//! (HTTP bodies declare their length, so `http::run` claims the budget before reading.)

use super::error::ApiError;
use axum::http;
use bytes::Bytes;
use http_body::{Body, Frame};
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tower_http::timeout::TimeoutBody;

type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// The budget's bytes (KiB permits) one request holds; shared by its body and its handler.
#[derive(Clone, Default)]
pub struct Ledger(Arc<Mutex<Option<OwnedSemaphorePermit>>>);

impl Ledger {
    fn add(&self, p: OwnedSemaphorePermit) {
        let mut held = self.0.lock().unwrap();
        match held.as_mut() {
            Some(h) => h.merge(p),
            None => *held = Some(p),
        }
    }

    /// Gives back the budget of one finished message of `bytes` (a stream's earlier frames).
    pub fn release(&self, bytes: usize) {
        let mut held = self.0.lock().unwrap();
        if let Some(h) = held.as_mut() {
            let n = bytes.div_ceil(1024).min(h.num_permits());
            drop(h.split(n));
        }
    }

    /// KiB held now.
    pub fn held_kib(&self) -> usize {
        self.0
            .lock()
            .unwrap()
            .as_ref()
            .map_or(0, |h| h.num_permits())
    }
}

/// The tower layer over the gRPC server.
#[derive(Clone)]
pub struct Guard {
    pub budget: Arc<Semaphore>,
    pub read_timeout: Duration,
}

impl<S> tower::Layer<S> for Guard {
    type Service = Guarded<S>;

    fn layer(&self, inner: S) -> Guarded<S> {
        Guarded {
            inner,
            guard: self.clone(),
        }
    }
}

#[derive(Clone)]
pub struct Guarded<S> {
    inner: S,
    guard: Guard,
}

impl<S> tower::Service<http::Request<tonic::body::Body>> for Guarded<S>
where
    S: tower::Service<http::Request<tonic::body::Body>>,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = S::Future;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<tonic::body::Body>) -> Self::Future {
        let ledger = Ledger::default();
        let (mut parts, body) = req.into_parts();
        parts.extensions.insert(ledger.clone());
        let body = Budgeted {
            inner: Box::pin(TimeoutBody::new(self.guard.read_timeout, body)),
            budget: self.guard.budget.clone(),
            ledger,
            timeout_ms: self.guard.read_timeout.as_millis() as u64,
        };
        self.inner.call(http::Request::from_parts(
            parts,
            tonic::body::Body::new(body),
        ))
    }
}

struct Budgeted {
    /// The same body read timeout as HTTP's (tower-http), its error turned into a status.
    inner: Pin<Box<TimeoutBody<tonic::body::Body>>>,
    budget: Arc<Semaphore>,
    ledger: Ledger,
    timeout_ms: u64,
}

impl Body for Budgeted {
    type Data = Bytes;
    type Error = BoxError;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, BoxError>>> {
        let this = &mut *self;
        let Poll::Ready(frame) = this.inner.as_mut().poll_frame(cx) else {
            return Poll::Pending;
        };
        if let Some(Err(e)) = &frame {
            if super::conn::is_body_timeout(e.as_ref()) {
                let after_ms = this.timeout_ms;
                return Poll::Ready(Some(Err(ApiError::BodyTimeout { after_ms }
                    .to_status()
                    .into())));
            }
        }
        if let Some(data) = frame.as_ref().and_then(|f| f.as_ref().ok()?.data_ref()) {
            let kib = u32::try_from(data.len().div_ceil(1024)).unwrap_or(u32::MAX);
            match this.budget.clone().try_acquire_many_owned(kib) {
                Ok(p) => this.ledger.add(p),
                Err(_) => {
                    return Poll::Ready(Some(Err(ApiError::Busy { retry_after_s: 1 }
                        .to_status()
                        .into())))
                }
            }
        }
        Poll::Ready(frame)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}
