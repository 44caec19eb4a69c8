//! KITTI 2D detection AP, computed as the official devkit (and its Python port used by
//! OpenPCDet and others) does: per class and difficulty, ignored ground truth and DontCare
//! regions, thresholds sampled at recall steps of 1/40, precision interpolated, AP over 40
//! recall points (R40) and the 11-point variant. `ap_curve` is the same 40-point interpolation
//! over the whole precision-recall curve, which small ground-truth sets need (see module docs
//! of `eval`).

mod matching;
#[cfg(test)]
mod tests;

use crate::api::Box2;
use crate::frame::LabelObject;
use matching::{prepare, statistics, Prepared};

/// The classes KITTI's 2D benchmark scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Evaluated {
    Car,
    Pedestrian,
    Cyclist,
}

impl Evaluated {
    pub const ALL: [Evaluated; 3] = [Evaluated::Car, Evaluated::Pedestrian, Evaluated::Cyclist];

    /// The service class it scores.
    pub fn class(self) -> crate::api::Class {
        match self {
            Evaluated::Car => crate::api::Class::Car,
            Evaluated::Pedestrian => crate::api::Class::Pedestrian,
            Evaluated::Cyclist => crate::api::Class::Cyclist,
        }
    }

    /// The evaluated class of a service class, if it is one.
    pub fn of(class: crate::api::Class) -> Option<Evaluated> {
        Evaluated::ALL.into_iter().find(|e| e.class() == class)
    }

    /// The evaluated class of a KITTI `label_2` type, if it is one.
    pub fn of_kitti(kind: &str) -> Option<Evaluated> {
        Evaluated::ALL.into_iter().find(|e| e.kitti_name() == kind)
    }

    pub fn kitti_name(self) -> &'static str {
        self.class().kitti_type().unwrap_or("")
    }

    pub fn key(self) -> &'static str {
        self.class().name()
    }
    /// The devkit's IoU threshold for 2D boxes.
    pub fn min_overlap(self) -> f32 {
        match self {
            Evaluated::Car => 0.7,
            _ => 0.5,
        }
    }
    /// 1: this class; 0: a neighbouring class whose boxes are ignored; -1: other.
    fn valid(self, name: &str) -> i32 {
        let n = name.to_ascii_lowercase();
        let me = self.key();
        let neighbour = match self {
            Evaluated::Car => "van",
            Evaluated::Pedestrian => "person_sitting",
            Evaluated::Cyclist => "",
        };
        if n == me {
            1
        } else if !neighbour.is_empty() && n == neighbour {
            0
        } else {
            -1
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Difficulty {
    Easy,
    Moderate,
    Hard,
}

impl Difficulty {
    pub const ALL: [Difficulty; 3] = [Difficulty::Easy, Difficulty::Moderate, Difficulty::Hard];
    fn limits(self) -> (f32, i32, f32) {
        // (min box height px, max occlusion, max truncation)
        match self {
            Difficulty::Easy => (40.0, 0, 0.15),
            Difficulty::Moderate => (25.0, 1, 0.3),
            Difficulty::Hard => (25.0, 2, 0.5),
        }
    }
    pub fn key(self) -> &'static str {
        match self {
            Difficulty::Easy => "easy",
            Difficulty::Moderate => "moderate",
            Difficulty::Hard => "hard",
        }
    }
}

/// A detection in KITTI terms.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalDet {
    /// KITTI class name (`Car`, `Pedestrian`, `Cyclist`, or anything else).
    pub name: String,
    pub bbox: Box2,
    pub score: f32,
}

/// One frame: ground truth and detections.
#[derive(Debug, Clone, Default)]
pub struct EvalFrame {
    pub gt: Vec<LabelObject>,
    pub dets: Vec<EvalDet>,
}

/// The devkit's `get_thresholds`: scores at which recall passes each 1/40 step.
fn sampled_thresholds(mut scores: Vec<f32>, n_gt: usize) -> Vec<f32> {
    const N_SAMPLE: f32 = 41.0;
    scores.sort_by(|a, b| b.total_cmp(a));
    let mut current = 0.0f32;
    let mut out = vec![];
    let n = scores.len();
    for (i, &score) in scores.iter().enumerate() {
        let l = (i + 1) as f32 / n_gt as f32;
        let r = if i + 1 < n {
            (i + 2) as f32 / n_gt as f32
        } else {
            l
        };
        if (r - current) < (current - l) && i + 1 < n {
            continue;
        }
        out.push(score);
        current += 1.0 / (N_SAMPLE - 1.0);
    }
    out
}

/// AP figures for one class and difficulty.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ApResult {
    /// Devkit AP, 40 recall points (percent).
    pub ap40: f32,
    /// Devkit AP, 11 recall points (percent).
    pub ap11: f32,
    /// 40-point interpolated AP over the whole precision-recall curve (percent).
    pub ap_curve: f32,
    /// Valid (not ignored) ground-truth boxes.
    pub n_gt: usize,
}

/// Precision/recall at each threshold.
fn pr(prep: &[Prepared], min_overlap: f32, thresholds: &[f32]) -> Vec<(f32, f32)> {
    thresholds
        .iter()
        .map(|&t| {
            let (mut tp, mut fp, mut fn_) = (0, 0, 0);
            for p in prep {
                let s = statistics(p, min_overlap, t, true);
                tp += s.tp;
                fp += s.fp;
                fn_ += s.fn_;
            }
            let prec = if tp + fp > 0 {
                tp as f32 / (tp + fp) as f32
            } else {
                0.0
            };
            let rec = if tp + fn_ > 0 {
                tp as f32 / (tp + fn_) as f32
            } else {
                0.0
            };
            (prec, rec)
        })
        .collect()
}

pub fn average_precision(frames: &[EvalFrame], class: Evaluated, diff: Difficulty) -> ApResult {
    let prep: Vec<Prepared> = frames.iter().map(|f| prepare(f, class, diff)).collect();
    let n_gt: usize = prep.iter().map(|p| p.n_valid).sum();
    if n_gt == 0 {
        return ApResult::default();
    }
    let mo = class.min_overlap();
    let scores: Vec<f32> = prep
        .iter()
        .flat_map(|p| statistics(p, mo, 0.0, false).thresholds)
        .collect();

    // Devkit: 41 sampled thresholds, precision made monotone from the right.
    let sampled = sampled_thresholds(scores.clone(), n_gt);
    let mut prec = [0.0f32; 41];
    for (i, (p, _)) in pr(&prep, mo, &sampled).into_iter().enumerate().take(41) {
        prec[i] = p;
    }
    for i in (0..40).rev() {
        prec[i] = prec[i].max(prec[i + 1]);
    }
    let ap40 = prec[1..].iter().sum::<f32>() / 40.0 * 100.0;
    let ap11 = (0..41).step_by(4).map(|i| prec[i]).sum::<f32>() / 11.0 * 100.0;

    // Whole curve: every true-positive score is a threshold.
    let mut all = scores;
    all.sort_by(|a, b| b.total_cmp(a));
    all.dedup();
    let curve = pr(&prep, mo, &all);
    let ap_curve = (1..=40)
        .map(|k| {
            let r = k as f32 / 40.0;
            curve
                .iter()
                .filter(|(_, rec)| *rec >= r - 1e-6)
                .map(|(p, _)| *p)
                .fold(0.0f32, f32::max)
        })
        .sum::<f32>()
        / 40.0
        * 100.0;
    ApResult {
        ap40,
        ap11,
        ap_curve,
        n_gt,
    }
}
