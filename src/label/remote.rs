//! The remote runner: frames streamed to ryolo servers over gRPC `DetectStream`, with retries
//! and backoff across servers.

use super::report::{done, failed};
use super::{Job, OutDir, Outcome, RunOptions};
use crate::api::{Class, Options};
use crate::client::{from_response, to_proto_options, ClientError, GrpcClient};
use crate::error::{Error, Result};
use crate::proto;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How the remote runner talks to servers.
#[derive(Debug, Clone)]
pub struct RemoteConfig {
    /// gRPC URLs (`http://host:50051`).
    pub servers: Vec<String>,
    /// Frames in flight on each server's stream.
    pub depth: usize,
    /// Tries after the first for a frame refused with 429/503 or lost with a broken stream,
    /// and reconnects in a row before a server is given up.
    pub retries: u32,
    /// First backoff; doubles each retry.
    pub backoff: Duration,
    /// Longest wait for the next answer on a stream before it counts as broken (a server
    /// that hangs must not hang the run).
    pub timeout: Duration,
    /// Sent with every stream (`authorization: Bearer KEY`).
    pub api_key: Option<String>,
}

struct Pending {
    job: Job,
    attempts: u32,
    not_before: Instant,
    last_error: String,
}

/// A frame sent on a stream and not yet answered.
struct Sent {
    p: Pending,
    at: Instant,
    /// Points in the scan sent: the answer must label each.
    points: usize,
}

/// The frames sent on a stream and not yet answered, oldest first.
type InFlight = VecDeque<Sent>;

/// The work the lanes share: frames waiting (some until a backoff ends) and frames not yet
/// finished, so an idle lane knows whether a retry may still come.
struct Queue {
    waiting: Mutex<VecDeque<Pending>>,
    unfinished: AtomicUsize,
}

impl Queue {
    fn pop_due(&self) -> Option<Pending> {
        let mut q = self.waiting.lock().unwrap();
        let now = Instant::now();
        let i = q.iter().position(|p| p.not_before <= now)?;
        q.remove(i)
    }
    fn push(&self, p: Pending) {
        self.waiting.lock().unwrap().push_back(p);
    }
}

/// Labels `jobs` on ryolo servers: one `DetectStream` per server with `depth` frames in
/// flight; frames refused as overloaded (429) or unavailable (503), and frames in flight on a
/// stream that broke, are retried with backoff on any server; a frame's own error (bad scan)
/// fails it at once. When every server is given up, the frames left fail with that error.
pub async fn run_remote(
    jobs: Vec<Job>,
    out: Arc<OutDir>,
    cfg: RemoteConfig,
    run: RunOptions,
    on: Arc<dyn Fn(&Outcome) + Send + Sync>,
) -> Vec<Outcome> {
    let n = jobs.len();
    let now = Instant::now();
    let queue = Arc::new(Queue {
        waiting: Mutex::new(
            jobs.into_iter()
                .map(|job| Pending {
                    job,
                    attempts: 0,
                    not_before: now,
                    last_error: String::new(),
                })
                .collect(),
        ),
        unfinished: AtomicUsize::new(n),
    });
    let results = Arc::new(Mutex::new(Vec::with_capacity(n)));
    let run = RunOptions {
        options: Options {
            point_labels: true,
            ..run.options
        },
        ..run
    };
    let mut lanes = Vec::new();
    for url in cfg.servers.clone() {
        let lane = Lane {
            url,
            cfg: cfg.clone(),
            run: run.clone(),
            queue: queue.clone(),
            out: out.clone(),
            results: results.clone(),
            on: on.clone(),
        };
        lanes.push(tokio::spawn(lane.run()));
    }
    let mut given_up = Vec::new();
    for l in lanes {
        if let Ok(Some(why)) = l.await {
            given_up.push(why);
        }
    }
    let mut v = std::mem::take(&mut *results.lock().unwrap());
    // Whatever no lane could finish (every server given up) fails with its last error, or,
    // never sent, with why the servers were given up; after a full disk the frames left are
    // not attempted, not failed.
    let left = if out.full().is_some() {
        Vec::new()
    } else {
        queue.waiting.lock().unwrap().drain(..).collect()
    };
    for p in left {
        let why = if p.last_error.is_empty() {
            given_up.join("; ")
        } else {
            p.last_error
        };
        let o = failed(
            &p.job,
            p.attempts,
            format!("no server could take the frame: {why}"),
        );
        on(&o);
        v.push(o);
    }
    v
}

/// Why a stream ended before the work was done; `refused`: the server refused the key.
struct Broken {
    why: String,
    refused: bool,
}

impl From<String> for Broken {
    fn from(why: String) -> Broken {
        Broken {
            why,
            refused: false,
        }
    }
}

struct Lane {
    url: String,
    cfg: RemoteConfig,
    run: RunOptions,
    queue: Arc<Queue>,
    out: Arc<OutDir>,
    results: Arc<Mutex<Vec<Outcome>>>,
    on: Arc<dyn Fn(&Outcome) + Send + Sync>,
}

enum Reply {
    /// Finished for good (done or failed).
    Final(Outcome),
    /// Worth another try.
    Retry(String),
}

impl Lane {
    fn finish(&self, o: Outcome) {
        (self.on)(&o);
        self.results.lock().unwrap().push(o);
        self.queue.unfinished.fetch_sub(1, Ordering::SeqCst);
    }

    fn requeue(&self, mut p: Pending, why: String) {
        p.attempts += 1;
        if p.attempts > self.cfg.retries {
            let o = failed(&p.job, p.attempts, format!("gave up: {why}"));
            self.finish(o);
            return;
        }
        p.not_before = Instant::now() + self.cfg.backoff * 2u32.saturating_pow(p.attempts - 1);
        p.last_error = why;
        self.queue.push(p);
    }

    /// Every frame is finished, or a full disk stopped the run.
    fn nothing_left(&self) -> bool {
        self.queue.unfinished.load(Ordering::SeqCst) == 0 || self.out.full().is_some()
    }

    /// Streams until the work is done (`None`) or the server is given up (why).
    async fn run(self) -> Option<String> {
        let mut broken = 0u32;
        let mut backoff = self.cfg.backoff;
        loop {
            if self.nothing_left() {
                return None;
            }
            let mut answered = 0;
            match self.stream_until_broken(&mut answered).await {
                Ok(()) => return None,
                Err(Broken { why, refused: true }) => {
                    // A refused key is not retried: the same key is refused again.
                    tracing::error!(server = %self.url, error = %why, "giving this server up");
                    return Some(format!("{}: {why}", self.url));
                }
                Err(Broken { why: e, .. }) => {
                    // "In a row": a stream that labelled frames before it broke starts the
                    // count again.
                    if answered > 0 {
                        broken = 0;
                        backoff = self.cfg.backoff;
                    }
                    broken += 1;
                    tracing::warn!(server = %self.url, error = %e, "stream failed");
                    if broken > self.cfg.retries {
                        tracing::error!(server = %self.url, "giving this server up");
                        return Some(format!("{}: {e}", self.url));
                    }
                    tokio::time::sleep(backoff).await;
                    backoff *= 2;
                }
            }
        }
    }

    /// Streams frames until the work is done (Ok) or the connection fails (Err, with every
    /// frame in flight put back in the queue), counting the frames answered.
    async fn stream_until_broken(&self, answered: &mut usize) -> std::result::Result<(), Broken> {
        let mut client = GrpcClient::connect(self.url.clone())
            .await
            .map_err(|e| e.to_string())?;
        client.api_key = self.cfg.api_key.clone();
        let depth = self.cfg.depth.max(1);
        let (tx, mut rx) = client.stream(depth).await.map_err(|e| Broken {
            refused: matches!(e, ClientError::Server { status: 401, .. }),
            why: e.to_string(),
        })?;
        let mut inflight: InFlight = VecDeque::new();
        let result = loop {
            if let Err(e) = self.top_up(&tx, &mut inflight, depth).await {
                break Err(e);
            }
            if inflight.is_empty() {
                if self.nothing_left() {
                    break Ok(());
                }
                // Other lanes hold the rest, or a retry is backing off: look again soon.
                tokio::time::sleep(Duration::from_millis(20)).await;
                continue;
            }
            if let Err(e) = self.take_answer(&mut rx, &mut inflight).await {
                break Err(e);
            }
            *answered += 1;
        };
        // Frames sent on a broken stream may or may not have been labelled there: run them
        // again (outputs are written atomically, so a second write is harmless).
        for sent in inflight {
            self.requeue(sent.p, "stream broken".into());
        }
        drop(tx);
        result.map_err(Broken::from)
    }

    /// Sends frames due from the queue until `depth` are in flight or none is due.
    async fn top_up(
        &self,
        tx: &tokio::sync::mpsc::Sender<proto::DetectRequest>,
        inflight: &mut InFlight,
        depth: usize,
    ) -> std::result::Result<(), String> {
        while inflight.len() < depth && self.out.full().is_none() {
            let Some(p) = self.queue.pop_due() else { break };
            match read_request(&p.job, &self.run).await {
                Ok(req) => {
                    let points = req.points.len() / 16;
                    if tx.send(req).await.is_err() {
                        // The server ended the stream: reconnect, do not spin on it.
                        self.queue.push(p);
                        return Err("the server closed the stream".into());
                    }
                    inflight.push_back(Sent {
                        p,
                        at: Instant::now(),
                        points,
                    });
                }
                // A missing or unreadable input file: the frame's own fault.
                Err(e) => self.finish(failed(&p.job, p.attempts + 1, e)),
            }
        }
        Ok(())
    }

    /// Waits for the answer to the oldest frame in flight and finishes or requeues it; an
    /// error when the stream broke, fell silent or answered out of order.
    async fn take_answer(
        &self,
        rx: &mut tonic::Streaming<proto::DetectResponse>,
        inflight: &mut InFlight,
    ) -> std::result::Result<(), String> {
        let next = tokio::time::timeout(self.cfg.timeout, rx.message())
            .await
            .map_err(|_| format!("no answer within {} ms", self.cfg.timeout.as_millis()))?;
        let resp = match next {
            Ok(Some(resp)) => resp,
            Ok(None) => return Err("the server closed the stream".into()),
            Err(s) => return Err(ClientError::from(s).to_string()),
        };
        let next = inflight.front().expect("a frame in flight");
        if resp.frame_id != next.p.job.key() {
            // It stays in flight, to be run again with the others.
            return Err(format!(
                "answer for frame {:?} while {:?} was next",
                resp.frame_id,
                next.p.job.key()
            ));
        }
        let sent = inflight.pop_front().expect("a frame in flight");
        match self.reply(&sent, resp).await {
            Reply::Final(o) => self.finish(o),
            Reply::Retry(why) => self.requeue(sent.p, why),
        }
        Ok(())
    }

    async fn reply(&self, sent: &Sent, resp: proto::DetectResponse) -> Reply {
        let (p, t0, points) = (&sent.p, sent.at, sent.points);
        let attempts = p.attempts + 1;
        match from_response(resp) {
            Ok(mut r) => {
                let labels = r.point_labels.take().unwrap_or_default();
                let (out, job, run) = (self.out.clone(), p.job.clone(), self.run.clone());
                let written = tokio::task::spawn_blocking(move || {
                    check_label_count(labels.len(), points)?;
                    if run.renders(&job) {
                        render_here(&out, &job, &run, &r, &labels)?;
                    }
                    out.write(&job, &r, &labels).map(|_| r)
                })
                .await;
                match written {
                    Ok(Ok(r)) => Reply::Final(done(&p.job, &r, attempts, t0)),
                    Ok(Err(e)) => Reply::Final(failed(&p.job, attempts, e)),
                    Err(e) => Reply::Final(failed(&p.job, attempts, e)),
                }
            }
            Err(e) if e.retryable() || matches!(e, ClientError::Server { status: 504, .. }) => {
                Reply::Retry(e.to_string())
            }
            Err(e) => Reply::Final(failed(&p.job, attempts, e)),
        }
    }
}

/// A label per point of the scan sent, or the label file would not line up with the scan.
fn check_label_count(labels: usize, points: usize) -> Result<()> {
    if labels != points {
        return Err(Error::invalid(
            "point_labels",
            format!("the server sent {labels} point labels for a scan of {points} points"),
        ));
    }
    Ok(())
}

/// The rendered view of a frame labelled on a server: the frame is decoded here, the labels
/// are the server's.
fn render_here(
    out: &OutDir,
    job: &Job,
    run: &RunOptions,
    r: &crate::api::DetectResult,
    labels: &[u8],
) -> Result<()> {
    let frame = job.frame.load(&run.limits)?;
    let labels: Vec<Class> = labels
        .iter()
        .map(|&v| Class::from_id(v).unwrap_or_default())
        .collect();
    out.write_render(job, &crate::render::render(&frame, r, &labels))
}

async fn read_request(job: &Job, run: &RunOptions) -> Result<proto::DetectRequest> {
    let job = job.clone();
    let (opts, limits) = (to_proto_options(&run.options), run.limits);
    tokio::task::spawn_blocking(move || {
        let (points, image, calib) = job.frame.read(&limits)?;
        Ok(proto::DetectRequest {
            frame_id: job.key(),
            points,
            image,
            calib,
            calib_velo: String::new(),
            options: Some(opts),
        })
    })
    .await
    .map_err(|e| Error::setup_from("reading the frame's files", e))?
}
