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
//!
//! Timings are taken after one warm-up run of every mode on the first labelled frame: the
//! detector's first large run grows ONNX Runtime's arena, which would otherwise make the first
//! frame the slowest whatever it holds.

mod accumulate;
pub mod bev;
pub mod confusion;
pub mod explain;
pub mod kitti_ap;
mod markdown;
pub mod paired;
mod report;

pub use accumulate::eval_dets;
pub use markdown::markdown;
pub use report::{
    Boxes3d, DetectorCost, ModeReport, PointLabels, Quantiles, Report, SmallObjects, Table,
    Visibility,
};

use crate::api::{Mode, Options};
use crate::error::Result;
use crate::frame::{KittiPaths, Limits};
use crate::pipeline::{Output, Pipeline};
use accumulate::Gathered;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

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

/// What to evaluate: which frames of which KITTI folder, in which runs, at which thresholds.
#[derive(Debug, Clone)]
pub struct Evaluation<'a> {
    pub dir: &'a Path,
    /// Frame ids; those without a label file are skipped.
    pub frames: &'a [String],
    pub runs: &'a [Run],
    /// Options of every run; each run sets its mode, gate and threshold.
    pub base: Options,
    pub thresholds: Thresholds,
    /// Also explain, object by object, where each labelled object was lost.
    pub explain: bool,
    /// Input files are bounded by these before they are read.
    pub limits: Limits,
}

/// Evaluates the runs of `e` (every frame with a label file), calling `progress` after each
/// frame's run at the operating threshold.
pub fn evaluate(
    pipeline: &mut Pipeline,
    e: &Evaluation,
    mut progress: impl FnMut(&str, &Run, &Output),
) -> Result<Report> {
    let Evaluation {
        dir,
        frames,
        runs,
        ref base,
        thresholds,
        explain,
        ref limits,
    } = *e;
    let seg_params = pipeline.config().segment.clone();
    let mut evals: BTreeMap<Run, Gathered> = BTreeMap::new();
    let mut n = 0;
    let mut warm = false;
    for id in frames {
        let paths = KittiPaths::new(dir, id)?;
        if !paths.label.exists() {
            continue;
        }
        let gt = paths.labels()?;
        let frame = paths.load(limits)?;
        n += 1;
        let opts = |run: &Run, score_threshold| Options {
            mode: run.mode,
            gate: Some(run.gate),
            score_threshold,
            ..base.clone()
        };
        if !warm {
            for run in runs {
                pipeline.run(&frame, &opts(run, thresholds.operating))?;
            }
            warm = true;
        }
        for run in runs {
            let opts = |score_threshold| opts(run, score_threshold);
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
            g.add(id, &gt, &frame, &out, low);
            if explain {
                g.explained
                    .add(id, &gt, &frame, &out, &seg_params, thresholds.operating);
            }
        }
    }
    Ok(report::of(n, thresholds, explain, evals))
}
