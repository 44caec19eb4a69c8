//! The report of an evaluation: its types (the JSON of `ryolo eval --json`) and the summary of
//! what each run gathered.

use super::accumulate::{Acc, Gathered};
use super::kitti_ap::{average_precision, Difficulty, EvalFrame, Evaluated};
use super::{explain, Run, Thresholds, HEADING_OK_DEG};
use serde::Serialize;
use std::collections::BTreeMap;

pub type Table = BTreeMap<String, BTreeMap<String, f32>>;

#[derive(Debug, Clone, Serialize, Default)]
pub struct SmallObjects {
    pub recall: f32,
    pub precision: f32,
    /// Small ground-truth objects.
    pub count: usize,
    /// Of them, matched by a detection of their class.
    pub found: usize,
    /// Small detections that match a label of their class, and those that match nothing.
    pub tp: usize,
    pub fp: usize,
}

/// What the detector was given, per frame on average: a cost measure free of the timing
/// noise of a shared machine.
#[derive(Debug, Clone, Serialize, Default)]
pub struct DetectorCost {
    /// Tensor pixels of all regions together.
    pub pixels_per_frame: f64,
    /// Detector runs (regions).
    pub runs_per_frame: f64,
    /// The costliest frame's tensor pixels (the tail the mean hides) ...
    pub max_pixels: u64,
    /// ... and that frame (the first, on a tie).
    pub max_pixels_frame: String,
}

/// The slowest frame beside the median one: the tail a latency budget meets (timed after a
/// warm-up run, so the first frame does not pay the detector's first allocations).
#[derive(Debug, Clone, Serialize, Default)]
pub struct Tail {
    pub slowest_total_ms: f64,
    pub slowest_frame: String,
    /// `slowest_total_ms` over the median frame's total.
    pub slowest_over_median: f64,
}

#[derive(Debug, Clone, Serialize, Default)]
pub struct Quantiles {
    pub median: f32,
    pub p90: f32,
    pub count: usize,
}

/// 3D boxes of one class against `label_2`, over the objects matched in 2D (IoU >= 0.5).
#[derive(Debug, Clone, Serialize, Default)]
pub struct Boxes3d {
    /// Labelled objects matched by an object with a 3D box.
    pub matched: usize,
    /// Of them, with a bird's-eye-view IoU of at least 0.5.
    pub bev_iou_50: usize,
    /// Matched objects with at least `HEADING_MIN_POINTS` points: their heading's axis error.
    pub heading_count: usize,
    pub heading_median_deg: f32,
    /// Share (percent) within `HEADING_OK_DEG`.
    pub heading_within_30: f32,
    /// Of the same objects, the share (percent) whose facing direction (`rotation_y` over the
    /// whole turn) is within `HEADING_OK_DEG` of the label's ...
    pub direction_within_30: f32,
    /// ... how many said their facing was known (`facing_known`) ...
    pub facing_known: usize,
    /// ... and how many of those were within `HEADING_OK_DEG`.
    pub facing_known_within_30: usize,
}

/// The truncation and occlusion estimates against `label_2`'s fields, over the same matches
/// as `Boxes3d` (every class; labels with occlusion 3, unknown, left out of `occlusion`).
#[derive(Debug, Clone, Serialize, Default)]
pub struct Visibility {
    /// Labelled fully visible (0): (estimated visible, all).
    pub visible: (usize, usize),
    /// Labelled partly or largely occluded (1, 2): (estimated partly or largely, all).
    pub occluded: (usize, usize),
    /// Labelled not truncated (0): (estimated under `TRUNCATED_ABOVE`, all).
    pub whole: (usize, usize),
    /// Labelled truncated (over 0): (estimated over `TRUNCATED_ABOVE`, all).
    pub truncated: (usize, usize),
    /// Median |estimate - label| of the labelled-truncated ones.
    pub truncation_error_median: f32,
}

#[derive(Debug, Clone, Serialize, Default)]
pub struct PointLabels {
    /// Share of the points inside labelled Car/Pedestrian/Cyclist boxes that carry the class.
    pub inside_correct: f32,
    /// Share of the points in view outside every labelled box that carry an object class.
    pub outside_as_object: f32,
    pub inside_points: usize,
}

#[derive(Debug, Clone, Serialize, Default)]
pub struct ModeReport {
    pub ap: Table,
    pub ap11: Table,
    pub ap_curve: Table,
    /// `ap_curve` of the run at the operating threshold (never above `ap_curve`).
    pub ap_curve_operating: Table,
    pub n_gt: BTreeMap<String, BTreeMap<String, usize>>,
    pub small_objects: SmallObjects,
    pub center_error_m: Quantiles,
    /// By class (`car`, `pedestrian`, `cyclist`).
    pub boxes_3d: BTreeMap<String, Boxes3d>,
    pub visibility: Visibility,
    /// Labelled type x written class (`confusion.rs`), at the operating threshold.
    pub confusion: super::confusion::Confusion,
    pub point_labels: PointLabels,
    pub detector: DetectorCost,
    pub timings_ms: BTreeMap<String, f64>,
    pub tail: Tail,
}

#[derive(Debug, Clone, Serialize, Default)]
pub struct Report {
    pub frames: usize,
    pub thresholds: Thresholds,
    /// By run label (`ryolo`, `full-native`, `full-native+gate`, ...).
    pub modes: BTreeMap<String, ModeReport>,
    /// `--explain`: per run, where each labelled object was lost and what each false positive
    /// sat on (at the operating threshold).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub explain: Option<BTreeMap<String, explain::Explanation>>,
    /// `--explain` with a `ryolo` run: the objects it and each other run find that the other
    /// loses (`paired.rs`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub paired: Option<super::paired::Paired>,
}

/// The report of `frames` evaluated frames from what each run gathered.
pub(super) fn of(
    frames: usize,
    thresholds: Thresholds,
    explain: bool,
    evals: BTreeMap<Run, Gathered>,
) -> Report {
    let mut report = Report {
        frames,
        thresholds,
        modes: BTreeMap::new(),
        explain: explain.then(BTreeMap::new),
        paired: None,
    };
    for (run, mut g) in evals {
        if let Some(e) = report.explain.as_mut() {
            e.insert(run.label(), std::mem::take(&mut g.explained));
        }
        report.modes.insert(run.label(), mode_report(g));
    }
    report.paired = report.explain.as_ref().map(super::paired::paired);
    report
}

fn mode_report(g: Gathered) -> ModeReport {
    let Gathered {
        ap,
        operating,
        mut acc,
        ..
    } = g;
    let mut m = ModeReport::default();
    ap_tables(&mut m, &ap, &operating);
    m.small_objects = SmallObjects {
        recall: 100.0 * ratio(acc.small_found, acc.small_gt),
        precision: 100.0 * ratio(acc.small_tp, acc.small_tp + acc.small_fp),
        count: acc.small_gt,
        found: acc.small_found,
        tp: acc.small_tp,
        fp: acc.small_fp,
    };
    m.center_error_m = Quantiles {
        median: quantile(&mut acc.center_err, 0.5),
        p90: quantile(&mut acc.center_err, 0.9),
        count: acc.center_err.len(),
    };
    m.boxes_3d = boxes_3d_report(&mut acc);
    m.visibility = Visibility {
        truncation_error_median: quantile(&mut acc.truncation_errors, 0.5),
        ..acc.visibility.clone()
    };
    m.confusion = std::mem::take(&mut acc.confusion);
    m.point_labels = PointLabels {
        inside_correct: 100.0 * ratio(acc.inside_ok, acc.inside),
        outside_as_object: 100.0 * ratio(acc.outside_obj, acc.outside),
        inside_points: acc.inside,
    };
    let per_frame = |v: f64| v / acc.frames.max(1) as f64;
    m.detector = DetectorCost {
        pixels_per_frame: per_frame(acc.detector_pixels as f64),
        runs_per_frame: per_frame(acc.detector_runs as f64),
        max_pixels: acc.costliest.as_ref().map_or(0, |c| c.1),
        max_pixels_frame: acc
            .costliest
            .as_ref()
            .map_or_else(String::new, |c| c.0.clone()),
    };
    for (k, mut v) in acc.timings {
        m.timings_ms.insert(k, median_f64(&mut v));
    }
    if let Some((frame, ms)) = acc.slowest {
        let median = m.timings_ms.get("total").copied().unwrap_or(f64::NAN);
        m.tail = Tail {
            slowest_total_ms: ms,
            slowest_frame: frame,
            slowest_over_median: ms / median,
        };
    }
    m
}

/// `a / b`, NaN when `b` is 0 (a rate of nothing is not 0%).
pub(super) fn ratio(a: usize, b: usize) -> f32 {
    if b == 0 {
        f32::NAN
    } else {
        a as f32 / b as f32
    }
}

/// The AP tables (R40, R11, whole curve; the curve at the operating threshold) and the
/// labelled counts, per class and difficulty.
fn ap_tables(m: &mut ModeReport, ap: &[EvalFrame], operating: &[EvalFrame]) {
    for class in Evaluated::ALL {
        for diff in Difficulty::ALL {
            let put = |t: &mut Table, v: f32| {
                t.entry(class.key().into())
                    .or_default()
                    .insert(diff.key().into(), v);
            };
            let r = average_precision(ap, class, diff);
            put(&mut m.ap, r.ap40);
            put(&mut m.ap11, r.ap11);
            put(&mut m.ap_curve, r.ap_curve);
            put(
                &mut m.ap_curve_operating,
                average_precision(operating, class, diff).ap_curve,
            );
            m.n_gt
                .entry(class.key().into())
                .or_default()
                .insert(diff.key().into(), r.n_gt);
        }
    }
}

/// Per class: 3D matches, bird's-eye IoU >= 0.5, and the heading errors' median and share
/// within `HEADING_OK_DEG`.
fn boxes_3d_report(acc: &mut Acc) -> BTreeMap<String, Boxes3d> {
    let mut out = BTreeMap::new();
    for class in Evaluated::ALL {
        let mut t = acc.boxes.remove(class.key()).unwrap_or_default();
        let ok = |e: f32| e <= HEADING_OK_DEG;
        let within = t.axis.iter().filter(|&&e| ok(e)).count();
        let facing = t.direction.iter().filter(|d| ok(d.0)).count();
        let known = t.direction.iter().filter(|d| d.1);
        out.insert(
            class.key().into(),
            Boxes3d {
                matched: t.matched,
                bev_iou_50: t.bev,
                heading_count: t.axis.len(),
                heading_median_deg: quantile(&mut t.axis, 0.5),
                heading_within_30: 100.0 * ratio(within, t.axis.len()),
                direction_within_30: 100.0 * ratio(facing, t.direction.len()),
                facing_known: known.clone().count(),
                facing_known_within_30: known.filter(|d| ok(d.0)).count(),
            },
        );
    }
    out
}

fn quantile(v: &mut [f32], q: f32) -> f32 {
    if v.is_empty() {
        return f32::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let k = ((v.len() - 1) as f32 * q).round() as usize;
    v[k]
}

fn median_f64(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}
