//! Connections: how many may be open, how long a client may take to start a request or to
//! send the next piece of its body. Both listeners share one cap.

use super::metrics::Metrics;
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

/// Settings of the connection layer (`ryolo serve --max-connections`, `--header-read-timeout-ms`,
/// `--body-read-timeout-ms`).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct ConnLimits {
    /// Open connections across the HTTP and gRPC listeners; one more is closed at once (HTTP
    /// gets a 503 first).
    pub max_connections: usize,
    /// A request's header (HTTP/1) or a new connection's first bytes (both) must arrive
    /// within this; also the longest an idle kept-alive HTTP/1 connection is held.
    pub header_read_timeout_ms: u64,
    /// The longest wait for the next piece of a request body (408 / DEADLINE_EXCEEDED).
    pub body_read_timeout_ms: u64,
}

impl Default for ConnLimits {
    fn default() -> Self {
        ConnLimits {
            max_connections: 512,
            header_read_timeout_ms: 10_000,
            body_read_timeout_ms: 10_000,
        }
    }
}

impl ConnLimits {
    pub fn header_read_timeout(&self) -> Duration {
        Duration::from_millis(self.header_read_timeout_ms.max(1))
    }

    pub fn body_read_timeout(&self) -> Duration {
        Duration::from_millis(self.body_read_timeout_ms.max(1))
    }
}

/// Which listener a connection came in on (the `front` label of the connection metrics).
#[derive(Debug, Clone, Copy)]
pub enum Front {
    Http,
    Grpc,
}

impl Front {
    fn name(self) -> &'static str {
        match self {
            Front::Http => "http",
            Front::Grpc => "grpc",
        }
    }
}

/// Accepts connections while the shared cap has room.
pub struct Acceptor {
    pub listener: TcpListener,
    pub front: Front,
    pub slots: Arc<Semaphore>,
    pub limits: ConnLimits,
    pub metrics: Arc<Metrics>,
}

/// What an HTTP/1 client over the cap reads before the close.
fn refused() -> Vec<u8> {
    let body = r#"{"error":{"code":"busy","message":"too many open connections (max_connections)","field":null,"status":503}}"#;
    format!(
        "HTTP/1.1 503 Service Unavailable\r\nRetry-After: 1\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .into_bytes()
}

impl Acceptor {
    /// The next connection that gets a slot; ones over the cap are answered (HTTP) and closed.
    pub async fn accept(&self) -> Counted {
        loop {
            let stream = match self.listener.accept().await {
                Ok((s, _)) => s,
                Err(e) => {
                    // Out of file descriptors and the like: wait rather than spin.
                    tracing::warn!(error = %e, "accept failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            };
            let front = self.front.name();
            match self.slots.clone().try_acquire_owned() {
                Ok(permit) => {
                    let _ = stream.set_nodelay(true);
                    self.metrics.connections.with_label_values(&[front]).inc();
                    return Counted {
                        io: stream,
                        first_read: Some(Box::pin(tokio::time::sleep(
                            self.limits.header_read_timeout(),
                        ))),
                        front,
                        metrics: self.metrics.clone(),
                        _slot: permit,
                    };
                }
                Err(_) => {
                    self.metrics
                        .connections_refused
                        .with_label_values(&[front])
                        .inc();
                    if let Front::Http = self.front {
                        // Best effort, never waiting: the socket's buffer takes this much.
                        let _ = stream.try_write(&refused());
                    }
                }
            }
        }
    }
}

/// An accepted connection holding one slot of the cap until it closes; its first bytes must
/// come within the header read timeout.
pub struct Counted {
    io: TcpStream,
    first_read: Option<Pin<Box<tokio::time::Sleep>>>,
    front: &'static str,
    metrics: Arc<Metrics>,
    _slot: OwnedSemaphorePermit,
}

impl Drop for Counted {
    fn drop(&mut self) {
        self.metrics
            .connections
            .with_label_values(&[self.front])
            .dec();
    }
}

impl AsyncRead for Counted {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let before = buf.filled().len();
        let polled = Pin::new(&mut self.io).poll_read(cx, buf);
        if self.first_read.is_some() {
            match polled {
                Poll::Ready(Ok(())) if buf.filled().len() > before => self.first_read = None,
                Poll::Pending => {
                    if let Some(t) = self.first_read.as_mut() {
                        if t.as_mut().poll(cx).is_ready() {
                            return Poll::Ready(Err(std::io::Error::new(
                                std::io::ErrorKind::TimedOut,
                                "no request within the header read timeout",
                            )));
                        }
                    }
                }
                _ => {}
            }
        }
        polled
    }
}

impl AsyncWrite for Counted {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.io).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.io).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }
}

impl tonic::transport::server::Connected for Counted {
    type ConnectInfo = tonic::transport::server::TcpConnectInfo;

    fn connect_info(&self) -> Self::ConnectInfo {
        self.io.connect_info()
    }
}

/// Whether a body error is the body read timeout (it comes wrapped by axum and multer).
pub fn is_body_timeout(e: &(dyn std::error::Error + 'static)) -> bool {
    let mut cur = Some(e);
    while let Some(e) = cur {
        if e.is::<tower_http::timeout::TimeoutError>() {
            return true;
        }
        cur = e.source();
    }
    false
}
