//! What happened to each frame, and the run's summary.

use super::{Job, OutDir, Shard};
use crate::api::DetectResult;
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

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
    /// `drive/frame` (the frame alone outside drives).
    pub id: String,
    /// The drive's name, empty outside drives.
    pub drive: String,
    pub status: Status,
    /// Tries it took (0 for skipped frames).
    pub attempts: u32,
    /// Objects per class, for the summary.
    pub classes: BTreeMap<String, usize>,
    /// When work on it started and ended (equal for skipped frames).
    pub started: Instant,
    pub finished: Instant,
}

#[derive(Debug, Clone, Serialize)]
pub struct Failure {
    pub frame: String,
    pub error: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub shard: String,
    /// The whole run's counts (`elapsed_s` and `frames_per_s` of the run).
    #[serde(flatten)]
    pub totals: DrivePart,
    /// From the start of the run's first labelled frame to the end of its last: the run less
    /// its start (model loads, discovery, resume checks), 0 when nothing was labelled ...
    pub labelling_s: f64,
    /// ... and the frames labelled per second over it, the throughput a long run settles at.
    pub labelling_frames_per_s: f64,
    /// `in-process` or the servers' URLs.
    pub backend: String,
    /// The same counts per drive (empty outside drives).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub drives: BTreeMap<String, DrivePart>,
}

/// A drive's part of the summary.
#[derive(Debug, Clone, Serialize, Default)]
pub struct DrivePart {
    pub frames: usize,
    pub labelled: usize,
    pub skipped: usize,
    pub failed: usize,
    pub failures: Vec<Failure>,
    pub objects: BTreeMap<String, usize>,
    /// From the start of its first labelled frame to the end of its last.
    pub elapsed_s: f64,
    pub frames_per_s: f64,
}

impl DrivePart {
    fn add(&mut self, o: &Outcome) {
        self.frames += 1;
        match &o.status {
            Status::Done { .. } => self.labelled += 1,
            Status::Skipped => self.skipped += 1,
            Status::Failed(e) => {
                self.failed += 1;
                self.failures.push(Failure {
                    frame: o.id.clone(),
                    error: e.clone(),
                });
            }
        }
        for (k, v) in &o.classes {
            *self.objects.entry(k.clone()).or_default() += v;
        }
    }
}

/// From the start of the first labelled frame to the end of the last, if any was labelled.
type Span = Option<(Instant, Instant)>;

/// `span` grown to hold `o` when `o` was labelled.
fn widen(span: &mut Span, o: &Outcome) {
    if let Status::Done { .. } = o.status {
        let (a, b) = span.get_or_insert((o.started, o.finished));
        (*a, *b) = ((*a).min(o.started), (*b).max(o.finished));
    }
}

/// A span's length in seconds, 0 when nothing was labelled.
fn seconds(span: Span) -> f64 {
    span.map_or(0.0, |(a, b)| b.duration_since(a).as_secs_f64())
}

impl Summary {
    pub fn new(shard: Shard, backend: String, outcomes: &[Outcome], elapsed: Duration) -> Self {
        let mut totals = DrivePart::default();
        let mut drives: BTreeMap<String, DrivePart> = BTreeMap::new();
        let mut spans: BTreeMap<&str, Span> = BTreeMap::new();
        let mut run_span: Span = None;
        for o in outcomes {
            totals.add(o);
            widen(&mut run_span, o);
            if o.drive.is_empty() {
                continue;
            }
            drives.entry(o.drive.clone()).or_default().add(o);
            widen(spans.entry(&o.drive).or_default(), o);
        }
        totals.elapsed_s = elapsed.as_secs_f64();
        for (name, part) in drives.iter_mut() {
            part.elapsed_s = seconds(spans.get(name.as_str()).copied().flatten());
        }
        for part in std::iter::once(&mut totals).chain(drives.values_mut()) {
            part.failures.sort_by(|a, b| a.frame.cmp(&b.frame));
            part.frames_per_s = part.labelled as f64 / part.elapsed_s.max(1e-9);
        }
        let labelling_s = seconds(run_span);
        Summary {
            shard: shard.to_string(),
            labelling_frames_per_s: totals.labelled as f64 / labelling_s.max(1e-9),
            labelling_s,
            totals,
            backend,
            drives,
        }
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

pub(super) fn classes(r: &DetectResult) -> BTreeMap<String, usize> {
    let mut m = BTreeMap::new();
    for o in &r.objects {
        *m.entry(o.class.clone()).or_default() += 1;
    }
    m
}

pub(super) fn done(job: &Job, r: &DetectResult, attempts: u32, t0: Instant) -> Outcome {
    Outcome {
        status: Status::Done {
            objects: r.objects.len(),
            ms: t0.elapsed().as_secs_f64() * 1e3,
        },
        attempts,
        classes: classes(r),
        ..outcome(job, t0)
    }
}

pub(super) fn failed(job: &Job, attempts: u32, e: impl std::fmt::Display) -> Outcome {
    Outcome {
        status: Status::Failed(e.to_string()),
        attempts,
        ..outcome(job, Instant::now())
    }
}

/// A skipped frame's outcome, with the times of a frame started at `t0` and ended now.
fn outcome(job: &Job, t0: Instant) -> Outcome {
    Outcome {
        id: job.key(),
        drive: job.drive.clone(),
        status: Status::Skipped,
        attempts: 0,
        classes: BTreeMap::new(),
        started: t0,
        finished: Instant::now(),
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
        if !force && out.is_done(&j) {
            let o = outcome(&j, Instant::now());
            on(&o);
            skipped.push(o);
        } else {
            todo.push(j);
        }
    }
    (todo, skipped)
}
