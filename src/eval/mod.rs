//! `ryolo eval`: the pipeline on every labelled frame of a KITTI folder, per run (a mode, with
//! or without the LiDAR gate), with the official 2D AP, small-object recall and precision, 3D
//! centre error, per-point label quality and stage timings.
//!
//! AP is computed from a low score threshold (`ap_threshold`, 0.05 as in KITTI practice, so
//! the whole precision-recall curve is seen); the operating-point figures (small objects, 3D,
//! point labels, timings) from a second run at the service's threshold. The AP of that second
//! run is kept too: a lower threshold may only extend the curve, never lower the AP.
//!
//! The devkit samples 41 thresholds at recall steps of 1/40, so with fewer than 40 valid boxes
//! even a perfect detector scores (n-1)/40; `ap_curve` is the same 40-point interpolated AP
//! over the whole precision-recall curve, and `n_gt` tells how many boxes stand behind each
//! figure.

pub mod bev;
pub mod explain;
pub mod kitti_ap;

use crate::api::{Class, DetectResult, Mode, Options};
use crate::error::Result;
use crate::frame::{Frame, KittiPaths, LabelObject, Limits};
use crate::pipeline::{Output, Pipeline};
use kitti_ap::{average_precision, Difficulty, EvalDet, EvalFrame, Evaluated};
use serde::Serialize;
use std::collections::BTreeMap;

/// Objects under this box height (pixels) are "small", the paper's headline.
pub const SMALL_PX: f32 = 40.0;
/// IoU for the small-object and 3D matches (the AP uses the devkit's per-class values).
pub const MATCH_IOU: f32 = 0.5;
/// The road under an object is not the object: points in a labelled box count from this
/// height above its bottom.
pub const BOX_FLOOR_M: f32 = 0.1;
/// Headings are judged on objects with at least this many points (fewer do not show a shape).
pub const HEADING_MIN_POINTS: u32 = 50;
/// A heading within this many degrees of the label's axis is right.
pub const HEADING_OK_DEG: f32 = 30.0;
/// Bird's-eye-view IoU of a good 3D box.
pub const BEV_IOU: f32 = 0.5;
/// Points within this distance of any labelled box are not "outside".
pub const OUTSIDE_MARGIN_M: f32 = 0.3;

pub type Table = BTreeMap<String, BTreeMap<String, f32>>;

/// The shared frames as two fixed folds (alternate ids in order): rules are tuned on one and
/// reported on the other, then the other way round.
pub const FOLDS: [(&str, [&str; 11]); 2] = [
    (
        "a",
        [
            "000000", "000002", "000005", "000008", "000011", "000014", "000016", "000020",
            "000022", "000026", "000029",
        ],
    ),
    (
        "b",
        [
            "000001", "000003", "000006", "000009", "000012", "000015", "000017", "000021",
            "000024", "000027", "000142",
        ],
    ),
];

/// The frame ids of fold `name` (`a` or `b`).
pub fn fold(name: &str) -> Option<Vec<String>> {
    FOLDS
        .iter()
        .find(|(n, _)| n.eq_ignore_ascii_case(name))
        .map(|(_, ids)| ids.iter().map(|s| s.to_string()).collect())
}

/// One evaluated configuration: a mode, with the LiDAR gate on or off. Written `MODE`
/// (the mode's own default: on for ryolo, off for the baselines), `MODE+gate` or
/// `MODE+nogate`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Run {
    pub mode: Mode,
    pub gate: bool,
}

impl Run {
    pub fn label(&self) -> String {
        let default = Options {
            mode: self.mode,
            ..Options::default()
        }
        .gate_enabled();
        match (self.gate, default) {
            (g, d) if g == d => self.mode.as_str().to_string(),
            (true, _) => format!("{}+gate", self.mode.as_str()),
            (false, _) => format!("{}+nogate", self.mode.as_str()),
        }
    }
}

impl std::str::FromStr for Run {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Run, String> {
        let (mode, gate) = match s.split_once('+') {
            Some((m, "gate")) => (m, Some(true)),
            Some((m, "nogate")) => (m, Some(false)),
            Some((_, other)) => {
                return Err(format!(
                    "{s}: unknown suffix +{other} (use +gate or +nogate)"
                ))
            }
            None => (s, None),
        };
        let mode: Mode = mode.parse()?;
        let opts = Options {
            mode,
            gate,
            ..Options::default()
        };
        Ok(Run {
            mode,
            gate: opts.gate_enabled(),
        })
    }
}

/// The two score thresholds of an evaluation.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Thresholds {
    /// The pipeline's threshold for the AP runs (the whole curve).
    pub ap: f32,
    /// The operating threshold: small objects, 3D, point labels, timings.
    pub operating: f32,
}

impl Default for Thresholds {
    fn default() -> Self {
        Thresholds {
            ap: 0.05,
            operating: Options::default().score_threshold,
        }
    }
}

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
    pub point_labels: PointLabels,
    pub detector: DetectorCost,
    pub timings_ms: BTreeMap<String, f64>,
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
}

/// The KITTI type an object is scored as, if its class is an evaluated one.
fn kitti_name(class: Class) -> Option<&'static str> {
    Evaluated::of(class).map(Evaluated::kitti_name)
}

/// The service class of an evaluated KITTI ground-truth type.
fn class_label(kind: &str) -> Option<Class> {
    Evaluated::of_kitti(kind).map(Evaluated::class)
}

/// The scored objects of a result as KITTI detections.
pub fn eval_dets(r: &DetectResult) -> Vec<EvalDet> {
    r.objects
        .iter()
        .filter_map(|o| {
            Some(EvalDet {
                name: kitti_name(o.class_id)?.to_string(),
                bbox: o.box_2d,
                score: o.score?,
            })
        })
        .collect()
}

/// Per-frame accumulators for the non-AP figures.
#[derive(Default)]
struct Acc {
    small_gt: usize,
    small_found: usize,
    small_tp: usize,
    small_fp: usize,
    center_err: Vec<f32>,
    /// By class key: (matched, BEV matches, heading errors).
    boxes: BTreeMap<&'static str, (usize, usize, Vec<f32>)>,
    visibility: Visibility,
    truncation_errors: Vec<f32>,
    inside: usize,
    inside_ok: usize,
    outside: usize,
    outside_obj: usize,
    frames: usize,
    detector_pixels: u64,
    detector_runs: usize,
    timings: BTreeMap<String, Vec<f64>>,
}

fn small_objects(acc: &mut Acc, gt: &[LabelObject], dets: &[EvalDet]) {
    let relevant = |k: &str| class_label(k).is_some();
    for g in gt
        .iter()
        .filter(|g| relevant(&g.kind) && g.bbox.height() < SMALL_PX)
    {
        acc.small_gt += 1;
        if dets
            .iter()
            .any(|d| d.name == g.kind && d.bbox.iou(&g.bbox) >= MATCH_IOU)
        {
            acc.small_found += 1;
        }
    }
    for d in dets.iter().filter(|d| d.bbox.height() < SMALL_PX) {
        if gt
            .iter()
            .any(|g| g.kind == d.name && d.bbox.iou(&g.bbox) >= MATCH_IOU)
        {
            acc.small_tp += 1;
            continue;
        }
        // Neighbouring classes, DontCare regions and unscored classes are not false positives,
        // as in the devkit.
        let neighbour = gt.iter().any(|g| {
            matches!(
                g.kind.as_str(),
                "Van" | "Person_sitting" | "Truck" | "Tram" | "Misc"
            ) && d.bbox.iou(&g.bbox) >= MATCH_IOU
        });
        let dontcare = gt
            .iter()
            .any(|g| g.kind == "DontCare" && d.bbox.covered_by(&g.bbox) > 0.5);
        if !neighbour && !dontcare {
            acc.small_fp += 1;
        }
    }
}

/// Centre error, bird's-eye-view IoU and heading of the 3D box of each labelled object's
/// best 2D match.
fn boxes_3d(acc: &mut Acc, gt: &[LabelObject], r: &DetectResult) {
    for g in gt.iter() {
        let Some(class) = Evaluated::of_kitti(&g.kind) else {
            continue;
        };
        let best = r
            .objects
            .iter()
            .filter(|o| kitti_name(o.class_id) == Some(g.kind.as_str()) && o.box_3d.is_some())
            .map(|o| (o.box_2d.iou(&g.bbox), o))
            .filter(|(v, _)| *v >= MATCH_IOU)
            .max_by(|a, b| a.0.total_cmp(&b.0));
        let Some((_, o)) = best else { continue };
        visibility(acc, g, o);
        let b = o.box_3d.as_ref().unwrap();
        let c = [
            b.location_cam[0],
            b.location_cam[1] - b.size[2] / 2.0,
            b.location_cam[2],
        ];
        let t = g.center_cam();
        let e = ((c[0] - t[0]).powi(2) + (c[1] - t[1]).powi(2) + (c[2] - t[2]).powi(2)).sqrt();
        acc.center_err.push(e);
        let [_, gw, gl] = g.dimensions;
        let truth = bev::footprint(g.location[0], g.location[2], gl, gw, g.rotation_y);
        let [x, _, z] = b.location_cam;
        let seen = bev::footprint(x, z, b.size[0], b.size[1], b.rotation_y);
        let entry = acc.boxes.entry(class.key()).or_default();
        entry.0 += 1;
        entry.1 += (bev::iou(&truth, &seen) >= BEV_IOU) as usize;
        if o.num_points >= HEADING_MIN_POINTS {
            entry
                .2
                .push(bev::axis_error_deg(b.rotation_y, g.rotation_y));
        }
    }
}

/// An estimated truncation over this counts as truncated.
const TRUNCATED_ABOVE: f32 = 0.05;

/// The matched object's truncation and occlusion against the label's.
fn visibility(acc: &mut Acc, g: &LabelObject, o: &crate::api::Object) {
    // (agreeing, all)
    let tally = |count: &mut (usize, usize), agrees: bool| {
        count.0 += agrees as usize;
        count.1 += 1;
    };
    let v = &mut acc.visibility;
    if let Some(est) = o.occlusion {
        let visible = est == crate::api::Occlusion::Visible;
        match g.occluded {
            0 => tally(&mut v.visible, visible),
            1 | 2 => tally(&mut v.occluded, !visible),
            _ => {}
        }
    }
    if let Some(t) = o.truncation {
        if g.truncated > 0.0 {
            tally(&mut v.truncated, t > TRUNCATED_ABOVE);
            acc.truncation_errors.push((t - g.truncated).abs());
        } else {
            tally(&mut v.whole, t <= TRUNCATED_ABOVE);
        }
    }
}

/// A labelled box without its bottom `BOX_FLOOR_M` (the road under the object).
fn above_floor(g: &LabelObject) -> LabelObject {
    let mut raised = g.clone();
    raised.location[1] -= BOX_FLOOR_M;
    raised.dimensions[0] -= BOX_FLOOR_M;
    raised
}

fn point_labels(acc: &mut Acc, gt: &[LabelObject], frame: &Frame, labels: &[Class]) {
    // Each box with its class (if evaluated) and its part above the floor, once per frame.
    let boxes: Vec<(&LabelObject, Option<Class>, LabelObject)> = gt
        .iter()
        .filter(|g| g.kind != "DontCare")
        .map(|g| (g, class_label(&g.kind), above_floor(g)))
        .collect();
    for (i, p) in frame.points.points.iter().enumerate() {
        let l = labels[i];
        if l == Class::None {
            continue; // not in view
        }
        let c = frame.calib.velo_to_cam([p[0], p[1], p[2]]);
        let mut near_any = false;
        let mut inside_class = None;
        for (g, class, raised) in &boxes {
            if g.contains_cam(c, OUTSIDE_MARGIN_M) {
                near_any = true;
                if let Some(cl) = class {
                    if raised.contains_cam(c, 0.0) {
                        inside_class = Some(*cl);
                    }
                }
            }
        }
        if let Some(cl) = inside_class {
            acc.inside += 1;
            acc.inside_ok += (l == cl) as usize;
        } else if !near_any {
            acc.outside += 1;
            acc.outside_obj += l.is_object() as usize;
        }
    }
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

/// What one run gathers over the frames: the AP frames at both thresholds and the
/// operating-point accumulators.
#[derive(Default)]
struct Gathered {
    ap: Vec<EvalFrame>,
    operating: Vec<EvalFrame>,
    acc: Acc,
    explained: explain::Explanation,
}

impl Gathered {
    /// Adds one frame's run at the operating threshold; `low`: its detections from the AP
    /// threshold, when that is another.
    fn add(&mut self, gt: &[LabelObject], frame: &Frame, out: &Output, low: Option<Vec<EvalDet>>) {
        let dets = eval_dets(&out.result);
        let acc = &mut self.acc;
        small_objects(acc, gt, &dets);
        boxes_3d(acc, gt, &out.result);
        point_labels(acc, gt, frame, &out.labels);
        for (k, v) in out.result.timings_ms.stages() {
            acc.timings.entry(k.to_string()).or_default().push(v);
        }
        acc.frames += 1;
        acc.detector_pixels += out.result.detector_pixels();
        acc.detector_runs += out.result.regions.len();
        self.ap.push(EvalFrame {
            gt: gt.to_vec(),
            dets: low.unwrap_or_else(|| dets.clone()),
        });
        self.operating.push(EvalFrame {
            gt: gt.to_vec(),
            dets,
        });
    }
}

/// Evaluates `runs` over the given frames of a KITTI folder (every frame with a label file).
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    pipeline: &mut Pipeline,
    dir: &std::path::Path,
    frames: &[String],
    runs: &[Run],
    base: &Options,
    thresholds: Thresholds,
    explain: bool,
    limits: &Limits,
    mut progress: impl FnMut(&str, &Run, &Output),
) -> Result<Report> {
    let seg_params = pipeline.config().segment.clone();
    let mut evals: BTreeMap<Run, Gathered> = BTreeMap::new();
    let mut n = 0;
    for id in frames {
        let paths = KittiPaths::new(dir, id)?;
        if !paths.label.exists() {
            continue;
        }
        let gt = paths.labels()?;
        let frame = paths.load(limits)?;
        n += 1;
        for run in runs {
            let opts = |score_threshold| Options {
                mode: run.mode,
                gate: Some(run.gate),
                score_threshold,
                ..base.clone()
            };
            let out = pipeline.run(&frame, &opts(thresholds.operating))?;
            progress(id, run, &out);
            // AP is ranked from a lower threshold; at the same one the run is reused.
            let low = if thresholds.ap == thresholds.operating {
                None
            } else {
                Some(eval_dets(
                    &pipeline.run(&frame, &opts(thresholds.ap))?.result,
                ))
            };
            let g = evals.entry(*run).or_default();
            g.add(&gt, &frame, &out, low);
            if explain {
                g.explained
                    .add(id, &gt, &frame, &out, &seg_params, thresholds.operating);
            }
        }
    }
    let mut report = Report {
        frames: n,
        thresholds,
        modes: BTreeMap::new(),
        explain: explain.then(BTreeMap::new),
    };
    for (run, mut g) in evals {
        if let Some(e) = report.explain.as_mut() {
            e.insert(run.label(), std::mem::take(&mut g.explained));
        }
        report.modes.insert(run.label(), mode_report(g));
    }
    Ok(report)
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
    m.point_labels = PointLabels {
        inside_correct: 100.0 * ratio(acc.inside_ok, acc.inside),
        outside_as_object: 100.0 * ratio(acc.outside_obj, acc.outside),
        inside_points: acc.inside,
    };
    let per_frame = |v: f64| v / acc.frames.max(1) as f64;
    m.detector = DetectorCost {
        pixels_per_frame: per_frame(acc.detector_pixels as f64),
        runs_per_frame: per_frame(acc.detector_runs as f64),
    };
    for (k, mut v) in acc.timings {
        m.timings_ms.insert(k, median_f64(&mut v));
    }
    m
}

/// `a / b`, NaN when `b` is 0 (a rate of nothing is not 0%).
fn ratio(a: usize, b: usize) -> f32 {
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
        let (matched, bev, mut heading) = acc.boxes.remove(class.key()).unwrap_or_default();
        let within = heading.iter().filter(|&&e| e <= HEADING_OK_DEG).count();
        out.insert(
            class.key().into(),
            Boxes3d {
                matched,
                bev_iou_50: bev,
                heading_count: heading.len(),
                heading_median_deg: quantile(&mut heading, 0.5),
                heading_within_30: 100.0 * ratio(within, heading.len()),
            },
        );
    }
    out
}

/// The report as markdown tables, modes side by side.
pub fn markdown(r: &Report) -> String {
    let mut t = Rows {
        report: r,
        modes: r.modes.keys().collect(),
        text: format!(
            "KITTI 2D AP on {} frames (percent; R40 = devkit 40-point, curve = 40-point over the whole PR curve; AP from score threshold {}, the rest at {})\n\n",
            r.frames, r.thresholds.ap, r.thresholds.operating
        ),
    };
    t.header();
    ap_rows(&mut t);
    small_object_rows(&mut t);
    box_rows(&mut t);
    visibility_rows(&mut t);
    cost_rows(&mut t);
    t.text
}

/// A markdown table with a column per mode and a last `n_gt` column.
struct Rows<'a> {
    report: &'a Report,
    modes: Vec<&'a String>,
    text: String,
}

impl Rows<'_> {
    fn header(&mut self) {
        self.text.push_str("| metric |");
        for m in &self.modes {
            self.text.push_str(&format!(" {m} |"));
        }
        self.text.push_str(" n_gt |\n|---|");
        for _ in &self.modes {
            self.text.push_str("---|");
        }
        self.text.push_str("---|\n");
    }

    /// One row: `name`, `cell` of each mode, then `n_gt` (empty where it does not apply).
    fn row_n(&mut self, name: &str, cell: impl Fn(&ModeReport) -> String, n_gt: Option<usize>) {
        self.text.push_str(&format!("| {name} |"));
        for m in &self.modes {
            self.text
                .push_str(&format!(" {} |", cell(&self.report.modes[*m])));
        }
        match n_gt {
            Some(n) => self.text.push_str(&format!(" {n} |\n")),
            None => self.text.push_str(" |\n"),
        }
    }

    fn row(&mut self, name: &str, cell: impl Fn(&ModeReport) -> String) {
        self.row_n(name, cell, None);
    }
}

/// Which of a mode's AP tables a row shows.
type TableOf = fn(&ModeReport) -> &Table;

fn ap_rows(t: &mut Rows) {
    let at_op = format!("curve at {}", t.report.thresholds.operating);
    for class in Evaluated::ALL {
        for diff in Difficulty::ALL {
            let (k, d) = (class.key(), diff.key());
            let tables: [(&str, TableOf); 3] = [
                ("R40", |m| &m.ap),
                ("curve", |m| &m.ap_curve),
                (&at_op, |m| &m.ap_curve_operating),
            ];
            for (name, table) in tables {
                let n_gt = t.modes.last().map_or(0, |m| t.report.modes[*m].n_gt[k][d]);
                let name = format!("{} {d} AP {name}", class.kitti_name());
                t.row_n(&name, |m| format!("{:.1}", table(m)[k][d]), Some(n_gt));
            }
        }
    }
}

fn small_object_rows(t: &mut Rows) {
    t.row("small objects recall % (found / n)", |m| {
        let o = &m.small_objects;
        format!("{:.1} ({}/{})", o.recall, o.found, o.count)
    });
    t.row("small objects precision % (TP / TP+FP)", |m| {
        let o = &m.small_objects;
        format!("{:.1} ({}/{})", o.precision, o.tp, o.tp + o.fp)
    });
    t.row("small objects (count)", |m| {
        m.small_objects.count.to_string()
    });
}

fn box_rows(t: &mut Rows) {
    t.row("3D centre error median m", |m| {
        format!("{:.2}", m.center_error_m.median)
    });
    t.row("3D centre error p90 m", |m| {
        format!("{:.2}", m.center_error_m.p90)
    });
    t.row("3D matches (count)", |m| m.center_error_m.count.to_string());
    for class in Evaluated::ALL {
        let (k, name) = (class.key(), class.kitti_name());
        t.row(&format!("{name} BEV IoU >= 0.5 (of 3D matches)"), |m| {
            let b = &m.boxes_3d[k];
            format!("{}/{}", b.bev_iou_50, b.matched)
        });
        t.row(
            &format!("{name} heading within 30 deg % (n, >= 50 points)"),
            |m| {
                let b = &m.boxes_3d[k];
                format!("{:.0} ({})", b.heading_within_30, b.heading_count)
            },
        );
        t.row(&format!("{name} heading error median deg"), |m| {
            format!("{:.1}", m.boxes_3d[k].heading_median_deg)
        });
    }
}

fn visibility_rows(t: &mut Rows) {
    let pair = |(a, b): (usize, usize)| format!("{a}/{b}");
    t.row("occlusion: labelled 0 estimated visible", |m| {
        pair(m.visibility.visible)
    });
    t.row("occlusion: labelled 1-2 estimated occluded", |m| {
        pair(m.visibility.occluded)
    });
    t.row("truncation: labelled 0 / over 0 estimated so", |m| {
        format!(
            "{} / {}",
            pair(m.visibility.whole),
            pair(m.visibility.truncated)
        )
    });
    t.row("truncation error median (labelled over 0)", |m| {
        format!("{:.2}", m.visibility.truncation_error_median)
    });
    t.row("points in boxes with right class %", |m| {
        format!("{:.1}", m.point_labels.inside_correct)
    });
    t.row("points outside boxes labelled object %", |m| {
        format!("{:.2}", m.point_labels.outside_as_object)
    });
}

fn cost_rows(t: &mut Rows) {
    t.row("detector tensor pixels per frame (mean)", |m| {
        format!("{:.0}", m.detector.pixels_per_frame)
    });
    t.row("detector runs per frame (mean)", |m| {
        format!("{:.2}", m.detector.runs_per_frame)
    });
    for stage in [
        "segmentation",
        "regions",
        "preprocess",
        "inference",
        "detection",
        "fusion",
        "total",
    ] {
        t.row(&format!("median {stage} ms"), |m| {
            format!(
                "{:.2}",
                m.timings_ms.get(stage).copied().unwrap_or(f64::NAN)
            )
        });
    }
}
