//! The bounded worker pool: N OS threads, each owning its pipeline (and ONNX Runtime session);
//! one bounded queue in front of them. CPU work never runs on the async runtime's threads.

use super::error::ApiError;
use super::metrics::Metrics;
use crate::api::{DetectResult, Options};
use crate::detect::yolox::YoloxConfig;
use crate::pipeline::{Config, Pipeline};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::Instant;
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
    tx: Mutex<Option<SyncSender<Job>>>,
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
        } = cfg;
        let (fatal_tx, fatal_rx) = tokio::sync::mpsc::unbounded_channel();
        let (tx, rx) = sync_channel::<Job>(queue);
        let rx = Arc::new(Mutex::new(rx));
        let pool = Arc::new(Pool {
            tx: Mutex::new(Some(tx)),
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
            let (rx, model, detector, config, pool, loaded, fatal) = (
                rx.clone(),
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
                    worker(&mut pipeline, &rx, &pool.metrics);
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

    /// Queues a job, or refuses at once when the queue is full.
    pub async fn run(
        &self,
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
        let (reply, rx) = oneshot::channel();
        let job = Job {
            input,
            opts,
            want,
            deadline,
            enqueued: Instant::now(),
            reply,
        };
        {
            let guard = self.tx.lock().unwrap();
            let Some(tx) = guard.as_ref() else {
                return Err(ApiError::NotReady("shutting down".into()));
            };
            match tx.try_send(job) {
                Ok(()) => self.metrics.queue_depth.inc(),
                Err(TrySendError::Full(_)) => {
                    return Err(ApiError::Overloaded { retry_after_s: 1 })
                }
                Err(TrySendError::Disconnected(_)) => {
                    return Err(ApiError::NotReady("no workers".into()))
                }
            }
        }
        rx.await
            .unwrap_or_else(|_| Err(ApiError::Internal("the worker dropped the job".into())))
    }

    /// Stops taking jobs; workers finish what is queued and exit.
    pub fn close(&self) {
        self.tx.lock().unwrap().take();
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

fn worker(pipeline: &mut Pipeline, rx: &Mutex<Receiver<Job>>, metrics: &Metrics) {
    loop {
        let job = {
            let guard = rx.lock().unwrap();
            match guard.recv() {
                Ok(j) => j,
                Err(_) => return,
            }
        };
        metrics.queue_depth.dec();
        if job.reply.is_closed() {
            // The client went away while the job was queued: no compute for it.
            metrics.rejections.with_label_values(&["cancelled"]).inc();
            continue;
        }
        if job.deadline.is_some_and(|d| d <= Instant::now()) {
            let waited = job.enqueued.elapsed().as_secs_f64() * 1e3;
            let _ = job.reply.send(Err(ApiError::DeadlineExceeded(format!(
                "the deadline passed after {waited:.0} ms in the queue"
            ))));
            continue;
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
        let _ = job.reply.send(outcome);
    }
}
