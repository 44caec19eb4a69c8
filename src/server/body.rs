//! gRPC request bodies: their bytes count against the in-flight budget from arrival until
//! the job of their message ends, and a body that stalls inside a message (or before its first
//! one) ends after the body read timeout. Between messages a stream may rest as long as it
//! likes: its client is waiting for answers, and it holds no body bytes. (HTTP bodies declare
//! their length, so `http::run` claims the budget before reading.)

use super::error::ApiError;
use axum::http;
use bytes::Bytes;
use http_body::{Body, Frame};
use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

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
            inner: Box::pin(body),
            budget: self.guard.budget.clone(),
            ledger,
            framing: Framing::default(),
            timeout: self.guard.read_timeout,
            stall: None,
        };
        self.inner.call(http::Request::from_parts(
            parts,
            tonic::body::Body::new(body),
        ))
    }
}

/// Where a body is in gRPC's length-prefixed messages (1 flag byte, 4 bytes of length).
#[derive(Default)]
struct Framing {
    header: [u8; 5],
    header_have: usize,
    payload_left: usize,
    complete: usize,
}

impl Framing {
    fn feed(&mut self, mut data: &[u8]) {
        while !data.is_empty() {
            if self.payload_left > 0 {
                let n = self.payload_left.min(data.len());
                self.payload_left -= n;
                data = &data[n..];
                if self.payload_left == 0 {
                    self.complete += 1;
                }
                continue;
            }
            let n = (5 - self.header_have).min(data.len());
            self.header[self.header_have..self.header_have + n].copy_from_slice(&data[..n]);
            self.header_have += n;
            data = &data[n..];
            if self.header_have == 5 {
                let h = self.header;
                self.payload_left = u32::from_be_bytes([h[1], h[2], h[3], h[4]]) as usize;
                self.header_have = 0;
                if self.payload_left == 0 {
                    self.complete += 1;
                }
            }
        }
    }

    /// Waiting for more of a message, or for the first one.
    fn owes_bytes(&self) -> bool {
        self.header_have > 0 || self.payload_left > 0 || self.complete == 0
    }
}

struct Budgeted {
    inner: Pin<Box<tonic::body::Body>>,
    budget: Arc<Semaphore>,
    ledger: Ledger,
    framing: Framing,
    timeout: Duration,
    /// Armed while the body owes bytes and none come.
    stall: Option<Pin<Box<tokio::time::Sleep>>>,
}

impl Budgeted {
    fn timed_out(&self) -> BoxError {
        let after_ms = self.timeout.as_millis() as u64;
        ApiError::BodyTimeout { after_ms }.to_status().into()
    }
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
            if !this.framing.owes_bytes() {
                this.stall = None;
                return Poll::Pending;
            }
            let timeout = this.timeout;
            let stall = this
                .stall
                .get_or_insert_with(|| Box::pin(tokio::time::sleep(timeout)));
            return match stall.as_mut().poll(cx) {
                Poll::Ready(()) => Poll::Ready(Some(Err(this.timed_out()))),
                Poll::Pending => Poll::Pending,
            };
        };
        this.stall = None;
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
            this.framing.feed(data);
        }
        Poll::Ready(frame.map(|f| f.map_err(Into::into)))
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}

#[cfg(test)]
mod tests {
    use super::Framing;

    #[test]
    fn framing_follows_messages_split_anywhere() {
        let mut f = Framing::default();
        assert!(f.owes_bytes(), "before the first message");
        // A 3-byte message, its prefix split over two chunks, then an empty message.
        f.feed(&[0, 0, 0]);
        assert!(f.owes_bytes());
        f.feed(&[0, 3, 7, 7]);
        assert!(f.owes_bytes(), "one payload byte still to come");
        f.feed(&[7, 0, 0, 0, 0, 0]);
        assert!(!f.owes_bytes(), "between messages");
        assert_eq!(f.complete, 2);
        f.feed(&[0, 0, 0, 1]);
        assert!(f.owes_bytes(), "inside the next prefix");
    }
}
