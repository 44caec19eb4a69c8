//! The bounded worker pool: N OS threads, each owning its pipeline (and ONNX Runtime session);
//! one bounded queue in front of them. CPU work never runs on the async runtime's threads.

use super::error::ApiError;
use super::metrics::Metrics;
use super::queue::{FairQueue, Next};
use super::share::{Caller, Shares, Ticket};
use crate::api::{DetectResult, Options};
use crate::detect::yolox::YoloxConfig;
use crate::pipeline::{Config, Pipeline};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

/// A frame bundle as received: decoding is CPU work, so it happens on the worker.
pub struct FrameInput {
    pub points: bytes::Bytes,
    pub image: bytes::Bytes,
    pub calib: String,
}

pub enum Want {
    Result,
    /// The annotated picture (PNG bytes) besides the result.
    Render,
}

pub struct Reply {
    pub result: DetectResult,
    pub png: Option<Vec<u8>>,
}

struct Job {
    input: FrameInput,
    opts: Options,
    want: Want,
    deadline: Option<Instant>,
    enqueued: Instant,
    reply: oneshot::Sender<Result<Reply, ApiError>>,
    /// The job's place in its caller's share, given back when the job is dropped.
    ticket: Ticket,
}

/// The checks a request passes before it may wait in the queue: its options, and the parts'
/// sizes, image header and calibration (microseconds; the pixels and points are decoded on
/// the worker).
pub fn admit(
    input: &FrameInput,
    opts: &Options,
    limits: &crate::frame::Limits,
) -> Result<(), ApiError> {
    opts.validate()?;
    limits.check_options(opts)?;
    crate::frame::Frame::precheck(&input.points, &input.image, &input.calib, limits)?;
    Ok(())
}

pub struct Pool {
    queue_jobs: FairQueue<Job>,
    shares: Arc<Shares>,
    ready: Arc<AtomicBool>,
    alive: Arc<AtomicUsize>,
    pub workers: usize,
    pub queue: usize,
    metrics: Arc<Metrics>,
    pub model: Arc<Mutex<Option<crate::api::ModelInfo>>>,
    limits: crate::frame::Limits,
}

/// What the pool is made of.
#[derive(Debug, Clone)]
pub struct PoolConfig {
    pub workers: usize,
    pub queue: usize,
    pub model: YoloxConfig,
    /// `None`: each worker loads YOLOX from `model`.
    pub detector: Option<super::DetectorFactory>,
    pub pipeline: Config,
    /// How long a caller that asked counts as active (and keeps its share of the jobs).
    pub share_window: Duration,
    /// An idle worker gives the heap's free memory back to the system (`IDLE_BEFORE_TRIM`).
    pub trim_when_idle: bool,
}

/// Errors of workers that could not load their pipeline (one per such worker).
pub type Fatal = tokio::sync::mpsc::UnboundedReceiver<crate::Error>;

impl Pool {
    /// Starts the worker threads; each loads its own pipeline. A worker that cannot sends its
    /// error on the returned channel and stops.
    pub fn start(cfg: PoolConfig, metrics: Arc<Metrics>) -> (Arc<Pool>, Fatal) {
        let PoolConfig {
            workers,
            queue,
            model,
            detector,
            pipeline: config,
            share_window,
            trim_when_idle,
        } = cfg;
        let (fatal_tx, fatal_rx) = tokio::sync::mpsc::unbounded_channel();
        let pool = Arc::new(Pool {
            queue_jobs: FairQueue::default(),
            shares: Shares::new(workers + queue, share_window, metrics.clone()),
            ready: Arc::new(AtomicBool::new(false)),
            alive: Arc::new(AtomicUsize::new(0)),
            workers,
            queue,
            metrics: metrics.clone(),
            model: Arc::new(Mutex::new(None)),
            limits: config.limits,
        });
        let loaded = Arc::new(AtomicUsize::new(0));
        let t0 = Instant::now();
        for k in 0..workers {
            let (model, detector, config, pool, loaded, fatal) = (
                model.clone(),
                detector.clone(),
                config.clone(),
                pool.clone(),
                loaded.clone(),
                fatal_tx.clone(),
            );
            std::thread::Builder::new()
                .name(format!("ryolo-worker-{k}"))
                .spawn(move || {
                    let made = match &detector {
                        Some(make) => (make.0)().map(|d| Pipeline::new(d, config)),
                        None => Pipeline::load(&model, config),
                    };
                    let mut pipeline = match made {
                        Ok(p) => p,
                        Err(e) => {
                            let _ = fatal.send(e);
                            return;
                        }
                    };
                    pool.worker_loaded(&pipeline, &loaded, t0);
                    worker(
                        &mut pipeline,
                        &pool.queue_jobs,
                        &pool.metrics,
                        trim_when_idle,
                    );
                    pool.alive.fetch_sub(1, Ordering::SeqCst);
                    pool.metrics.workers.dec();
                })
                .expect("spawn worker thread");
        }
        (pool, fatal_rx)
    }

    /// A worker's pipeline is up: it counts as alive, and the last of them makes the pool
    /// ready.
    fn worker_loaded(&self, pipeline: &Pipeline, loaded: &AtomicUsize, t0: Instant) {
        *self.model.lock().unwrap() = Some(pipeline.model_info());
        self.alive.fetch_add(1, Ordering::SeqCst);
        self.metrics.workers.inc();
        if loaded.fetch_add(1, Ordering::SeqCst) + 1 == self.workers {
            self.metrics.model_load.set(t0.elapsed().as_secs_f64());
            self.ready.store(true, Ordering::SeqCst);
            tracing::info!(
                workers = self.workers,
                seconds = t0.elapsed().as_secs_f64(),
                "model loaded, ready"
            );
        }
    }

    pub fn is_ready(&self) -> bool {
        self.ready.load(Ordering::SeqCst)
    }

    pub fn alive(&self) -> usize {
        self.alive.load(Ordering::SeqCst)
    }

    /// 429 when `caller` holds its share of the pool or the pool is full: asked from the
    /// headers, before a body is read.
    pub fn check_share(&self, caller: &Caller) -> Result<(), ApiError> {
        self.shares.check(caller)
    }

    /// Queues a job in `caller`'s lane, or refuses at once when the caller holds its share or
    /// the pool is full.
    pub async fn run(
        &self,
        caller: &Caller,
        input: FrameInput,
        opts: Options,
        want: Want,
        deadline: Option<Instant>,
    ) -> Result<Reply, ApiError> {
        if !self.is_ready() {
            return Err(ApiError::NotReady("the model is still loading".into()));
        }
        admit(&input, &opts, &self.limits)?;
        if deadline.is_some_and(|d| d <= Instant::now()) {
            return Err(ApiError::DeadlineExceeded(
                "the request's deadline had passed on arrival".into(),
            ));
        }
        let place = self.shares.take(caller)?;
        if let Some((over, share)) = &place.displace {
            let Some(job) = self.queue_jobs.evict_newest(over) else {
                // Its jobs over its share are all running: nothing can give way.
                self.shares.refused(caller);
                return Err(ApiError::Overloaded { retry_after_s: 1 });
            };
            self.metrics.queue_depth.dec();
            self.shares.refused(over);
            let refused = ApiError::OverShare {
                key: over.name().to_string(),
                share: *share,
                retry_after_s: 1,
            };
            answer(job, Err(refused));
        }
        let ticket = place.ticket;
        let (reply, rx) = oneshot::channel();
        let job = Job {
            input,
            opts,
            want,
            deadline,
            enqueued: Instant::now(),
            reply,
            ticket,
        };
        if self.queue_jobs.push(caller, job).is_err() {
            return Err(ApiError::NotReady("shutting down".into()));
        }
        self.metrics.queue_depth.inc();
        self.metrics
            .key_taken
            .with_label_values(&[caller.name()])
            .inc();
        rx.await
            .unwrap_or_else(|_| Err(ApiError::Internal("the worker dropped the job".into())))
    }

    /// Stops taking jobs; workers finish what is queued and exit.
    pub fn close(&self) {
        self.queue_jobs.close();
    }
}

/// One job on the worker's pipeline: decoded once (the render, when asked, draws the same
/// frame), run until its deadline, its queue wait booked in its timings.
fn run_job(pipeline: &mut Pipeline, job: &Job, queue_ms: f64) -> Result<Reply, ApiError> {
    let input = &job.input;
    let (frame, decode_ms) = pipeline.decode(&input.points, &input.image, &input.calib)?;
    let deadline = crate::pipeline::Deadline(job.deadline);
    let mut out = pipeline.run_decoded(&frame, decode_ms, &job.opts, deadline)?;
    out.result.timings_ms.queue = queue_ms;
    out.result.timings_ms.total += queue_ms;
    let png = match job.want {
        Want::Result => None,
        Want::Render => {
            let img = crate::render::render(&frame, &out.result, &out.labels);
            let mut buf = Vec::new();
            img.write_to(&mut std::io::Cursor::new(&mut buf), image::ImageFormat::Png)
                .map_err(|e| ApiError::Internal(format!("png encoding: {e}")))?;
            Some(buf)
        }
    };
    Ok(Reply {
        result: out.result,
        png,
    })
}

/// How long a worker waits with nothing to do before it gives the heap's free memory back;
/// it does again after twice as long, and so on up to `LAST_TRIM_AFTER` (memory freed late,
/// such as a closed connection's buffers, comes back too).
const IDLE_BEFORE_TRIM: Duration = Duration::from_millis(500);
const LAST_TRIM_AFTER: Duration = Duration::from_secs(64);

fn worker(pipeline: &mut Pipeline, queue: &FairQueue<Job>, metrics: &Metrics, trim: bool) {
    // No trimming while jobs keep coming, nor long after the last.
    let mut next_trim: Option<Duration> = None;
    // The detector's own memory is given back once per idle spell, before the heap's.
    let mut detector_used = false;
    loop {
        match queue.next(next_trim) {
            Next::Job(caller, job) => {
                metrics.queue_depth.dec();
                serve(pipeline, job, metrics);
                queue.done(&caller);
                next_trim = trim.then_some(IDLE_BEFORE_TRIM);
                detector_used = true;
            }
            Next::Idle => {
                if std::mem::take(&mut detector_used) {
                    pipeline.release_memory();
                }
                release_free_memory();
                next_trim = next_trim.map(|d| d * 2).filter(|d| *d <= LAST_TRIM_AFTER);
            }
            Next::Closed => return,
        }
    }
}

/// Returns the heap's free pages to the system (glibc keeps what a burst freed otherwise);
/// called by an idle worker, so no request waits for it.
fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only walks glibc's own arenas; it takes no pointer of ours.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// One job taken off the queue: skipped when its client left or its deadline passed, else run
/// (a panic answers 500 and the worker goes on) and answered.
fn serve(pipeline: &mut Pipeline, job: Job, metrics: &Metrics) {
    if job.reply.is_closed() {
        // The client went away while the job was queued: no compute for it.
        metrics.rejections.with_label_values(&["cancelled"]).inc();
        return;
    }
    if job.deadline.is_some_and(|d| d <= Instant::now()) {
        let waited = job.enqueued.elapsed().as_secs_f64() * 1e3;
        let msg = format!("the deadline passed after {waited:.0} ms in the queue");
        return answer(job, Err(ApiError::DeadlineExceeded(msg)));
    }
    metrics.in_flight.inc();
    let queue_ms = job.enqueued.elapsed().as_secs_f64() * 1e3;
    let outcome = catch_unwind(AssertUnwindSafe(|| run_job(pipeline, &job, queue_ms)));
    metrics.in_flight.dec();
    let outcome = outcome.unwrap_or_else(|panic| {
        let msg = crate::error::panic_message(&*panic);
        tracing::error!(%msg, "a job panicked; the worker goes on");
        Err(ApiError::Internal(format!(
            "the pipeline failed on this frame: {msg}"
        )))
    });
    if let Ok(r) = &outcome {
        metrics.observe_result(&r.result);
    }
    answer(job, outcome);
}

/// The job's place is given back before its answer goes out, so the caller's next request
/// finds it free.
fn answer(job: Job, outcome: Result<Reply, ApiError>) {
    drop(job.ticket);
    let _ = job.reply.send(outcome);
}
