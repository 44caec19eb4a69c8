//! Batch labelling of whole drives (`ryolo label`): a list of frames in, per frame a KITTI
//! `label_2` text file, a per-point label file and the JSON result out, in-process or against
//! ryolo servers over gRPC streaming.
//!
//! What it promises a fleet labelling service:
//! - **no half-written file**: every output goes to a temporary file in `OUT/.tmp`, is synced,
//!   then renamed into place; the JSON result is written last and marks the frame finished;
//! - **resumable**: a rerun skips frames whose three outputs exist;
//! - **no overlap, no gap** between shards: `Shard` splits the sorted frame list into N
//!   contiguous ranges that cover it exactly;
//! - a failed frame is reported with its error and does not stop the run.
//!
//! Output layout under `OUT`:
//! - `label_2/ID.txt`: KITTI label lines with the score as 16th field (see `kitti_lines`);
//! - `labels/ID.label`: one byte per input point, in the order of the `.bin`, with the values
//!   of `api::label` (0 none, 1 ground, 2 background, 3 obstacle, 4 car, 5 pedestrian,
//!   6 cyclist, 7 truck, 8 other) — SemanticKITTI's idea (a flat file beside the scan, one
//!   entry per point) with one byte, since our label set is small;
//! - `json/ID.json`: the `DetectResult` (without the point labels, which are in `labels/`);
//! - `summary.json` (or `summary-I-of-N.json` for a shard): counts, failures, speed.

use crate::api::{label, DetectResult, Options};
use crate::client::{from_response, to_proto_options, ClientError, GrpcClient};
use crate::error::{Error, Result};
use crate::frame::{kitti_frame_ids, kitti_root, read_bytes, read_text, Frame, Limits};
use crate::pipeline::Pipeline;
use crate::proto;
use serde::Serialize;
use std::collections::{BTreeMap, HashSet, VecDeque};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// One frame to label: its id (the output file stem) and its three input files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Job {
    pub id: String,
    pub points: PathBuf,
    pub image: PathBuf,
    pub calib: PathBuf,
}

fn kitti_job(root: &Path, id: &str) -> Job {
    Job {
        id: id.to_string(),
        points: root.join("velodyne").join(format!("{id}.bin")),
        image: root.join("image_2").join(format!("{id}.png")),
        calib: root.join("calib").join(format!("{id}.txt")),
    }
}

/// The frames of a KITTI-layout folder: `ids`, or every scan in `velodyne/` when empty.
pub fn kitti_jobs(dir: &Path, ids: &[String]) -> Result<Vec<Job>> {
    let root = kitti_root(dir)?;
    let ids = if ids.is_empty() {
        kitti_frame_ids(dir)?
    } else {
        ids.to_vec()
    };
    let jobs: Vec<Job> = ids.iter().map(|id| kitti_job(&root, id)).collect();
    check_unique(&jobs)?;
    Ok(jobs)
}

/// A frame list: one frame a line, either `ID` (a frame of the KITTI folder `kitti`) or
/// `POINTS IMAGE CALIB` (paths, relative to `base`; the id is the points file's stem).
/// Blank lines and `#` comments are skipped.
pub fn list_jobs(text: &str, base: &Path, kitti: Option<&Path>) -> Result<Vec<Job>> {
    let root = kitti.map(kitti_root).transpose()?;
    let mut jobs = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        let at = |m: &str| Error::invalid("frames", format!("line {}: {m}", n + 1));
        jobs.push(match f.as_slice() {
            [id] => match &root {
                Some(r) => kitti_job(r, id),
                None => return Err(at("a bare frame id needs --kitti DIR")),
            },
            [p, i, c] => {
                let points = base.join(p);
                let id = points
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .ok_or_else(|| at("the points path has no file name"))?
                    .to_string();
                Job {
                    id,
                    points,
                    image: base.join(i),
                    calib: base.join(c),
                }
            }
            _ => {
                return Err(at(&format!(
                    "expected `ID` or `POINTS IMAGE CALIB`, got {} fields",
                    f.len()
                )))
            }
        });
    }
    check_unique(&jobs)?;
    Ok(jobs)
}

/// Two frames with one id would write one set of files: refuse the list instead.
fn check_unique(jobs: &[Job]) -> Result<()> {
    let mut seen = HashSet::new();
    for j in jobs {
        if j.id.is_empty() || j.id.contains(['/', '\\']) || j.id.starts_with('.') {
            return Err(Error::invalid(
                "frames",
                format!("frame id {:?} cannot name an output file", j.id),
            ));
        }
        if !seen.insert(j.id.as_str()) {
            return Err(Error::invalid(
                "frames",
                format!("frame {:?} is listed twice", j.id),
            ));
        }
    }
    Ok(())
}

/// Shard `index` of `count` (0-based, as Kubernetes' `JOB_COMPLETION_INDEX`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Default for Shard {
    fn default() -> Self {
        Shard { index: 0, count: 1 }
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    /// `I/N` with `0 <= I < N`.
    fn from_str(s: &str) -> std::result::Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("shard {s:?}: expected I/N, e.g. 0/4"))?;
        let index: usize = i
            .trim()
            .parse()
            .map_err(|_| format!("shard {s:?}: {i:?} is not a number"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("shard {s:?}: {n:?} is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("shard {s:?}: need 0 <= I < N"));
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// This shard's part of `n` items: contiguous, sizes differing by at most one, and the
    /// ranges of all shards tile `0..n` exactly.
    pub fn range(&self, n: usize) -> std::ops::Range<usize> {
        self.index * n / self.count..(self.index + 1) * n / self.count
    }

    /// This shard's jobs of the list sorted by id (every worker sorts alike, whatever order
    /// its list came in).
    pub fn select(&self, mut jobs: Vec<Job>) -> Vec<Job> {
        jobs.sort_by(|a, b| a.id.cmp(&b.id));
        let r = self.range(jobs.len());
        jobs.drain(r).collect()
    }
}

/// Temporary files older than this in `OUT/.tmp` belong to a killed run (a write takes
/// milliseconds) and are removed at start; younger ones may be another shard's, in flight.
const STALE_TMP: Duration = Duration::from_secs(600);

/// The output folder.
#[derive(Debug, Clone)]
pub struct OutDir {
    pub root: PathBuf,
}

impl OutDir {
    pub fn create(root: &Path) -> Result<OutDir> {
        let io = |p: &Path, e| Error::io(p.display().to_string(), e);
        for d in ["label_2", "labels", "json", ".tmp"] {
            let p = root.join(d);
            std::fs::create_dir_all(&p).map_err(|e| io(&p, e))?;
        }
        let tmp = root.join(".tmp");
        if let Ok(entries) = std::fs::read_dir(&tmp) {
            for e in entries.flatten() {
                let old = e
                    .metadata()
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .is_some_and(|age| age > STALE_TMP);
                if old {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        Ok(OutDir {
            root: root.to_path_buf(),
        })
    }

    pub fn label_path(&self, id: &str) -> PathBuf {
        self.root.join("label_2").join(format!("{id}.txt"))
    }
    pub fn points_path(&self, id: &str) -> PathBuf {
        self.root.join("labels").join(format!("{id}.label"))
    }
    pub fn json_path(&self, id: &str) -> PathBuf {
        self.root.join("json").join(format!("{id}.json"))
    }

    /// All three outputs exist (the JSON, written last, is the commit mark; the others are
    /// checked too in case someone deleted them).
    pub fn is_done(&self, id: &str) -> bool {
        self.json_path(id).is_file()
            && self.label_path(id).is_file()
            && self.points_path(id).is_file()
    }

    /// Writes a frame's three outputs, each atomically, the JSON last.
    pub fn write(&self, id: &str, result: &DetectResult, labels: &[u8]) -> Result<()> {
        let json = serde_json::to_vec(&DetectResult {
            point_labels: None,
            ..result.clone()
        })
        .map_err(|e| Error::Setup(format!("serialising {id}: {e}")))?;
        self.atomic_write(&self.label_path(id), kitti_lines(result).as_bytes())?;
        self.atomic_write(&self.points_path(id), labels)?;
        self.atomic_write(&self.json_path(id), &json)
    }

    /// Temp file, fsync, rename: a reader (or a rerun after kill -9) sees the old file or the
    /// whole new one, never a part.
    pub fn atomic_write(&self, dest: &Path, bytes: &[u8]) -> Result<()> {
        static SEQ: AtomicUsize = AtomicUsize::new(0);
        let name = dest.file_name().and_then(|s| s.to_str()).unwrap_or("out");
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0);
        // Unique across processes and hosts sharing the folder (shards on one volume).
        let tmp = self.root.join(".tmp").join(format!(
            "{name}.{}.{nanos}.{}",
            std::process::id(),
            SEQ.fetch_add(1, Ordering::Relaxed)
        ));
        let io = |p: &Path, e| Error::io(p.display().to_string(), e);
        let mut f = std::fs::File::create(&tmp).map_err(|e| io(&tmp, e))?;
        f.write_all(bytes)
            .and_then(|_| f.sync_all())
            .map_err(|e| io(&tmp, e))?;
        drop(f);
        std::fs::rename(&tmp, dest).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            io(dest, e)
        })
    }
}

/// KITTI `label_2` name of a service class; `None` for classes KITTI has no line for
/// (LiDAR-only obstacles stay in the JSON and the point labels).
fn kitti_type(class_id: u8) -> Option<&'static str> {
    match class_id {
        label::CAR => Some("Car"),
        label::PEDESTRIAN => Some("Pedestrian"),
        label::CYCLIST => Some("Cyclist"),
        label::TRUCK => Some("Truck"),
        label::OTHER => Some("Misc"),
        _ => None,
    }
}

/// The result's detected objects as KITTI `label_2` lines, score as the 16th field:
/// `type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y score`.
/// Truncation is not estimated (0), occlusion is "unknown" (3). Objects without 3D geometry
/// (camera-only, when gating is off) get KITTI's "unknown" 3D values (-1 sizes, -1000
/// location, -10 angles), as its DontCare lines do.
pub fn kitti_lines(r: &DetectResult) -> String {
    let mut s = String::new();
    for o in &r.objects {
        let (Some(kind), Some(score)) = (kitti_type(o.class_id), o.score) else {
            continue;
        };
        let b = o.box_2d;
        let (alpha, hwl, loc, ry) = match &o.box_3d {
            Some(b3) => {
                let [x, _, z] = b3.location_cam;
                let mut alpha = b3.rotation_y - x.atan2(z);
                if alpha > std::f32::consts::PI {
                    alpha -= std::f32::consts::TAU;
                } else if alpha < -std::f32::consts::PI {
                    alpha += std::f32::consts::TAU;
                }
                let [l, w, h] = b3.size;
                (alpha, [h, w, l], b3.location_cam, b3.rotation_y)
            }
            None => (-10.0, [-1.0; 3], [-1000.0; 3], -10.0),
        };
        s.push_str(&format!(
            "{kind} 0.00 3 {alpha:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {ry:.2} {score:.4}\n",
            b[0], b[1], b[2], b[3], hwl[0], hwl[1], hwl[2], loc[0], loc[1], loc[2]
        ));
    }
    s
}

/// What happened to one frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// Labelled now: objects found, milliseconds from start of work to outputs written.
    Done { objects: usize, ms: f64 },
    /// Its outputs existed already.
    Skipped,
    /// Failed for good (after retries, where retrying made sense).
    Failed(String),
}

#[derive(Debug, Clone)]
pub struct Outcome {
    pub id: String,
    pub status: Status,
    /// Tries it took (0 for skipped frames).
    pub attempts: u32,
    /// Objects per class, for the summary.
    pub classes: BTreeMap<String, usize>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Failure {
    pub frame: String,
    pub error: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub shard: String,
    pub frames: usize,
    pub labelled: usize,
    pub skipped: usize,
    pub failed: usize,
    pub failures: Vec<Failure>,
    pub objects: BTreeMap<String, usize>,
    pub elapsed_s: f64,
    /// Labelled frames per second of this run (skipped frames not counted).
    pub frames_per_s: f64,
    /// `in-process` or the servers' URLs.
    pub backend: String,
}

impl Summary {
    pub fn new(shard: Shard, backend: String, outcomes: &[Outcome], elapsed: Duration) -> Self {
        let mut s = Summary {
            shard: shard.to_string(),
            frames: outcomes.len(),
            labelled: 0,
            skipped: 0,
            failed: 0,
            failures: Vec::new(),
            objects: BTreeMap::new(),
            elapsed_s: elapsed.as_secs_f64(),
            frames_per_s: 0.0,
            backend,
        };
        for o in outcomes {
            match &o.status {
                Status::Done { .. } => s.labelled += 1,
                Status::Skipped => s.skipped += 1,
                Status::Failed(e) => {
                    s.failed += 1;
                    s.failures.push(Failure {
                        frame: o.id.clone(),
                        error: e.clone(),
                    });
                }
            }
            for (k, v) in &o.classes {
                *s.objects.entry(k.clone()).or_default() += v;
            }
        }
        s.failures.sort_by(|a, b| a.frame.cmp(&b.frame));
        s.frames_per_s = s.labelled as f64 / s.elapsed_s.max(1e-9);
        s
    }

    /// `summary.json`, or `summary-I-of-N.json` so the shards of one drive do not overwrite
    /// each other's.
    pub fn file_name(shard: Shard) -> String {
        if shard.count == 1 {
            "summary.json".into()
        } else {
            format!("summary-{}-of-{}.json", shard.index, shard.count)
        }
    }
}

fn classes(r: &DetectResult) -> BTreeMap<String, usize> {
    let mut m = BTreeMap::new();
    for o in &r.objects {
        *m.entry(o.class.clone()).or_default() += 1;
    }
    m
}

fn done(id: &str, r: &DetectResult, attempts: u32, t0: Instant) -> Outcome {
    Outcome {
        id: id.to_string(),
        status: Status::Done {
            objects: r.objects.len(),
            ms: t0.elapsed().as_secs_f64() * 1e3,
        },
        attempts,
        classes: classes(r),
    }
}

fn failed(id: &str, attempts: u32, e: impl std::fmt::Display) -> Outcome {
    Outcome {
        id: id.to_string(),
        status: Status::Failed(e.to_string()),
        attempts,
        classes: BTreeMap::new(),
    }
}

/// Splits off the frames that are finished already (unless `force`), reporting them skipped.
pub fn pending(
    jobs: Vec<Job>,
    out: &OutDir,
    force: bool,
    on: &(dyn Fn(&Outcome) + Sync),
) -> (Vec<Job>, Vec<Outcome>) {
    let mut todo = Vec::new();
    let mut skipped = Vec::new();
    for j in jobs {
        if !force && out.is_done(&j.id) {
            let o = Outcome {
                id: j.id,
                status: Status::Skipped,
                attempts: 0,
                classes: BTreeMap::new(),
            };
            on(&o);
            skipped.push(o);
        } else {
            todo.push(j);
        }
    }
    (todo, skipped)
}

/// Labels `jobs` in this process, one thread per pipeline (each has its own ONNX session).
pub fn run_local(
    jobs: &[Job],
    out: &OutDir,
    pipelines: Vec<Pipeline>,
    opts: &Options,
    limits: &Limits,
    on: &(dyn Fn(&Outcome) + Sync),
) -> Vec<Outcome> {
    let next = AtomicUsize::new(0);
    let results = Mutex::new(Vec::with_capacity(jobs.len()));
    std::thread::scope(|s| {
        let (next, results) = (&next, &results);
        for mut p in pipelines {
            s.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(job) = jobs.get(i) else { break };
                let t0 = Instant::now();
                let r = (|| -> Result<Outcome> {
                    let frame = Frame::from_bytes(
                        &read_bytes(&job.points)?,
                        &read_bytes(&job.image)?,
                        &read_text(&job.calib)?,
                        limits,
                    )?;
                    let o = p.run(&frame, opts)?;
                    out.write(&job.id, &o.result, &o.labels)?;
                    Ok(done(&job.id, &o.result, 1, t0))
                })();
                let o = r.unwrap_or_else(|e| failed(&job.id, 1, e));
                on(&o);
                results.lock().unwrap().push(o);
            });
        }
    });
    results.into_inner().unwrap()
}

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
}

struct Pending {
    job: Job,
    attempts: u32,
    not_before: Instant,
    last_error: String,
}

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
    opts: Options,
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
    let opts = Options {
        point_labels: true,
        ..opts
    };
    let mut lanes = Vec::new();
    for url in cfg.servers.clone() {
        let lane = Lane {
            url,
            cfg: cfg.clone(),
            opts: opts.clone(),
            queue: queue.clone(),
            out: out.clone(),
            results: results.clone(),
            on: on.clone(),
        };
        lanes.push(tokio::spawn(lane.run()));
    }
    for l in lanes {
        let _ = l.await;
    }
    let mut v = std::mem::take(&mut *results.lock().unwrap());
    // Whatever no lane could finish (every server given up) fails with its last error.
    for p in queue.waiting.lock().unwrap().drain(..) {
        let o = failed(
            &p.job.id,
            p.attempts,
            format!("no server could take the frame: {}", p.last_error),
        );
        on(&o);
        v.push(o);
    }
    v
}

struct Lane {
    url: String,
    cfg: RemoteConfig,
    opts: Options,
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
            let o = failed(&p.job.id, p.attempts, format!("gave up: {why}"));
            self.finish(o);
            return;
        }
        p.not_before = Instant::now() + self.cfg.backoff * 2u32.saturating_pow(p.attempts - 1);
        p.last_error = why;
        self.queue.push(p);
    }

    async fn run(self) {
        let mut broken = 0u32;
        let mut backoff = self.cfg.backoff;
        loop {
            if self.queue.unfinished.load(Ordering::SeqCst) == 0 {
                break;
            }
            match self.stream_until_broken().await {
                Ok(()) => break,
                Err(e) => {
                    broken += 1;
                    tracing::warn!(server = %self.url, error = %e, "stream failed");
                    if broken > self.cfg.retries {
                        tracing::error!(server = %self.url, "giving this server up");
                        break;
                    }
                    tokio::time::sleep(backoff).await;
                    backoff *= 2;
                }
            }
        }
    }

    /// Streams frames until the work is done (Ok) or the connection fails (Err, with every
    /// frame in flight put back in the queue).
    async fn stream_until_broken(&self) -> std::result::Result<(), String> {
        let client = GrpcClient::connect(self.url.clone())
            .await
            .map_err(|e| e.to_string())?;
        let depth = self.cfg.depth.max(1);
        let (tx, mut rx) = client.stream(depth).await.map_err(|e| e.to_string())?;
        let mut inflight: VecDeque<(Pending, Instant)> = VecDeque::new();
        let result = loop {
            while inflight.len() < depth {
                let Some(p) = self.queue.pop_due() else { break };
                match read_request(&p.job, &self.opts).await {
                    Ok(req) => {
                        if tx.send(req).await.is_err() {
                            self.queue.push(p);
                            break;
                        }
                        inflight.push_back((p, Instant::now()));
                    }
                    // A missing or unreadable input file: the frame's own fault.
                    Err(e) => self.finish(failed(&p.job.id, p.attempts + 1, e)),
                }
            }
            if inflight.is_empty() {
                if self.queue.unfinished.load(Ordering::SeqCst) == 0 {
                    break Ok(());
                }
                // Other lanes hold the rest, or a retry is backing off: look again soon.
                tokio::time::sleep(Duration::from_millis(20)).await;
                continue;
            }
            let next = match tokio::time::timeout(self.cfg.timeout, rx.message()).await {
                Ok(m) => m,
                Err(_) => {
                    break Err(format!(
                        "no answer within {} ms",
                        self.cfg.timeout.as_millis()
                    ))
                }
            };
            match next {
                Ok(Some(resp)) => {
                    let (p, t0) = inflight.pop_front().expect("a frame in flight");
                    if resp.frame_id != p.job.id {
                        break Err(format!(
                            "answer for frame {:?} while {:?} was next",
                            resp.frame_id, p.job.id
                        ));
                    }
                    match self.reply(&p, resp, t0).await {
                        Reply::Final(o) => self.finish(o),
                        Reply::Retry(why) => self.requeue(p, why),
                    }
                }
                Ok(None) => break Err("the server closed the stream".into()),
                Err(s) => break Err(ClientError::from(s).to_string()),
            }
        };
        // Frames sent on a broken stream may or may not have been labelled there: run them
        // again (outputs are written atomically, so a second write is harmless).
        for (p, _) in inflight {
            self.requeue(p, "stream broken".into());
        }
        drop(tx);
        result
    }

    async fn reply(&self, p: &Pending, resp: proto::DetectResponse, t0: Instant) -> Reply {
        let attempts = p.attempts + 1;
        match from_response(resp) {
            Ok(mut r) => {
                let labels = r.point_labels.take().unwrap_or_default();
                let out = self.out.clone();
                let id = p.job.id.clone();
                let written =
                    tokio::task::spawn_blocking(move || out.write(&id, &r, &labels).map(|_| r))
                        .await;
                match written {
                    Ok(Ok(r)) => Reply::Final(done(&p.job.id, &r, attempts, t0)),
                    Ok(Err(e)) => Reply::Final(failed(&p.job.id, attempts, e)),
                    Err(e) => Reply::Final(failed(&p.job.id, attempts, e)),
                }
            }
            Err(e) if e.retryable() || matches!(e, ClientError::Server { status: 504, .. }) => {
                Reply::Retry(e.to_string())
            }
            Err(e) => Reply::Final(failed(&p.job.id, attempts, e)),
        }
    }
}

async fn read_request(job: &Job, opts: &Options) -> Result<proto::DetectRequest> {
    let job = job.clone();
    let opts = to_proto_options(opts);
    tokio::task::spawn_blocking(move || {
        Ok(proto::DetectRequest {
            frame_id: job.id.clone(),
            points: read_bytes(&job.points)?,
            image: read_bytes(&job.image)?,
            calib: read_text(&job.calib)?,
            options: Some(opts),
        })
    })
    .await
    .map_err(|e| Error::Setup(format!("reading the frame's files: {e}")))?
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(id: &str) -> Job {
        Job {
            id: id.into(),
            points: PathBuf::new(),
            image: PathBuf::new(),
            calib: PathBuf::new(),
        }
    }

    #[test]
    fn shards_tile_the_list_without_overlap_or_gap() {
        for n in [0usize, 1, 2, 7, 22, 100] {
            for count in [1usize, 2, 3, 5, 8, 30] {
                let mut covered = Vec::new();
                for index in 0..count {
                    let r = Shard { index, count }.range(n);
                    assert!(r.len() <= n / count + 1, "n={n} count={count}");
                    covered.extend(r);
                }
                assert_eq!(covered, (0..n).collect::<Vec<_>>(), "n={n} count={count}");
            }
        }
        // Input order does not matter: every worker sorts.
        let a = Shard { index: 1, count: 2 }.select(vec![job("c"), job("a"), job("d"), job("b")]);
        assert_eq!(a, vec![job("c"), job("d")]);
    }

    #[test]
    fn shard_syntax() {
        assert_eq!("2/4".parse::<Shard>(), Ok(Shard { index: 2, count: 4 }));
        for bad in ["4/4", "1/0", "x/2", "3", "-1/2"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn frame_lists() {
        let dir = std::env::temp_dir();
        let j = list_jobs("# drive 7\na/000001.bin a/1.png a/1.txt\n\n", &dir, None).unwrap();
        assert_eq!(j[0].id, "000001");
        assert_eq!(j[0].image, dir.join("a/1.png"));
        let e = list_jobs("000001\n", &dir, None).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("--kitti"), "{e}");
        let e = list_jobs("a/x.bin i c\nb/x.bin i c\n", &dir, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("listed twice"), "{e}");
        let e = list_jobs("a b\n", &dir, None).unwrap_err().to_string();
        assert!(e.contains("2 fields"), "{e}");
    }

    #[test]
    fn atomic_write_leaves_no_temp_file() {
        let root = std::env::temp_dir().join(format!("ryolo-label-test-{}", std::process::id()));
        let out = OutDir::create(&root).unwrap();
        let p = out.label_path("x");
        out.atomic_write(&p, b"one").unwrap();
        out.atomic_write(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(root.join(".tmp")).unwrap().count(), 0);
        assert!(!out.is_done("x"), "label alone is not a finished frame");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
