//! KITTI 2D detection AP, computed as the official devkit (and its Python port used by
//! OpenPCDet and others) does: per class and difficulty, ignored ground truth and DontCare
//! regions, thresholds sampled at recall steps of 1/40, precision interpolated, AP over 40
//! recall points (R40) and the 11-point variant. `ap_curve` is the same 40-point interpolation
//! over the whole precision-recall curve, which small ground-truth sets need (see module docs
//! of `eval`).

use crate::api::Box2;
use crate::frame::LabelObject;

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

struct Prepared {
    gt: Vec<Box2>,
    ignored_gt: Vec<i32>,
    dc: Vec<Box2>,
    dets: Vec<(Box2, f32)>,
    ignored_det: Vec<i32>,
    n_valid: usize,
}

fn prepare(f: &EvalFrame, class: Evaluated, diff: Difficulty) -> Prepared {
    let (min_h, max_occ, max_trunc) = diff.limits();
    let mut p = Prepared {
        gt: vec![],
        ignored_gt: vec![],
        dc: vec![],
        dets: vec![],
        ignored_det: vec![],
        n_valid: 0,
    };
    for g in &f.gt {
        if g.kind == "DontCare" {
            p.dc.push(g.bbox);
            continue;
        }
        let valid = class.valid(&g.kind);
        let height = g.bbox.height();
        let ignore = g.occluded > max_occ || g.truncated > max_trunc || height <= min_h;
        let ig = if valid == 1 && !ignore {
            p.n_valid += 1;
            0
        } else if valid == 0 || (ignore && valid == 1) {
            1
        } else {
            -1
        };
        p.gt.push(g.bbox);
        p.ignored_gt.push(ig);
    }
    for d in &f.dets {
        let valid = class.valid(&d.name);
        let height = d.bbox.height();
        let ig = if height < min_h {
            1
        } else if valid == 1 {
            0
        } else {
            -1
        };
        p.dets.push((d.bbox, d.score));
        p.ignored_det.push(ig);
    }
    p
}

/// Intersection over the detection's own area (the devkit's criterion for DontCare).
fn over_det(det: &Box2, dc: &Box2) -> f32 {
    let a = det.area();
    if a <= 0.0 {
        0.0
    } else {
        det.intersection(dc) / a
    }
}

struct Stats {
    tp: usize,
    fp: usize,
    fn_: usize,
    thresholds: Vec<f32>,
}

/// The devkit's `compute_statistics_jit`, for 2D boxes.
fn statistics(p: &Prepared, min_overlap: f32, thresh: f32, compute_fp: bool) -> Stats {
    let nd = p.dets.len();
    let mut assigned = vec![false; nd];
    let below: Vec<bool> = p.dets.iter().map(|d| compute_fp && d.1 < thresh).collect();
    let mut s = Stats {
        tp: 0,
        fp: 0,
        fn_: 0,
        thresholds: vec![],
    };
    let m = Matching {
        p,
        below: &below,
        min_overlap,
        compute_fp,
    };
    for (i, g) in p.gt.iter().enumerate() {
        if p.ignored_gt[i] == -1 {
            continue;
        }
        match m.best(g, &assigned) {
            None if p.ignored_gt[i] == 0 => s.fn_ += 1,
            None => {}
            Some(j) if p.ignored_gt[i] == 1 || p.ignored_det[j] == 1 => assigned[j] = true,
            Some(j) => {
                s.tp += 1;
                s.thresholds.push(p.dets[j].1);
                assigned[j] = true;
            }
        }
    }
    if compute_fp {
        s.fp = m.false_positives(&mut assigned);
    }
    s
}

/// One `statistics` pass's matching rules.
struct Matching<'a> {
    p: &'a Prepared,
    /// Detections under the pass's threshold (only when computing false positives).
    below: &'a [bool],
    min_overlap: f32,
    compute_fp: bool,
}

impl Matching<'_> {
    /// The devkit's match for one labelled box `g` among the unassigned detections: the best
    /// scored one over the overlap, or (computing false positives) the most overlapping
    /// counted one, else an ignored one.
    fn best(&self, g: &Box2, assigned: &[bool]) -> Option<usize> {
        const NO_DETECTION: f32 = -10_000_000.0;
        let (p, compute_fp, min_overlap) = (self.p, self.compute_fp, self.min_overlap);
        let mut det_idx = usize::MAX;
        let mut valid = NO_DETECTION;
        let mut max_overlap = 0.0f32;
        let mut assigned_ignored = false;
        for (j, &taken) in assigned.iter().enumerate() {
            if p.ignored_det[j] == -1 || taken || self.below[j] {
                continue;
            }
            let overlap = p.dets[j].0.iou(g);
            let score = p.dets[j].1;
            if !compute_fp && overlap > min_overlap && score > valid {
                det_idx = j;
                valid = score;
            } else if compute_fp
                && overlap > min_overlap
                && (overlap > max_overlap || assigned_ignored)
                && p.ignored_det[j] == 0
            {
                max_overlap = overlap;
                det_idx = j;
                valid = 1.0;
                assigned_ignored = false;
            } else if compute_fp
                && overlap > min_overlap
                && valid == NO_DETECTION
                && p.ignored_det[j] == 1
            {
                det_idx = j;
                valid = 1.0;
                assigned_ignored = true;
            }
        }
        (valid != NO_DETECTION).then_some(det_idx)
    }

    /// The unassigned counted detections, less those inside a DontCare area (which are
    /// assigned to it).
    fn false_positives(&self, assigned: &mut [bool]) -> usize {
        let p = self.p;
        let nd = p.dets.len();
        let mut fp = (0..nd)
            .filter(|&j| {
                !(assigned[j] || p.ignored_det[j] == -1 || p.ignored_det[j] == 1 || self.below[j])
            })
            .count();
        for dc in &p.dc {
            for (j, taken) in assigned.iter_mut().enumerate() {
                if *taken || p.ignored_det[j] != 0 || self.below[j] {
                    continue;
                }
                if over_det(&p.dets[j].0, dc) > self.min_overlap {
                    *taken = true;
                    fp -= 1;
                }
            }
        }
        fp
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn gt(kind: &str, b: Box2) -> LabelObject {
        LabelObject {
            kind: kind.into(),
            truncated: 0.0,
            occluded: 0,
            alpha: 0.0,
            bbox: b,
            dimensions: [1.5, 1.6, 3.9],
            location: [0.0, 1.7, 10.0],
            rotation_y: 0.0,
            score: None,
        }
    }
    fn det(name: &str, b: Box2, s: f32) -> EvalDet {
        EvalDet {
            name: name.into(),
            bbox: b,
            score: s,
        }
    }
    fn bx(x: f32) -> Box2 {
        Box2::new(x, 100.0, x + 60.0, 160.0)
    }

    #[test]
    fn perfect_detector_scores_100() {
        let perfect = |n: usize| -> Vec<EvalFrame> {
            (0..n)
                .map(|k| EvalFrame {
                    gt: vec![gt("Car", bx(10.0))],
                    dets: vec![det("Car", bx(10.0), 0.1 + k as f32 / 100.0)],
                })
                .collect()
        };
        // With more valid boxes than recall steps, the devkit reaches 100.
        let r = average_precision(&perfect(80), Evaluated::Car, Difficulty::Moderate);
        assert_eq!(r.n_gt, 80);
        assert!((r.ap40 - 100.0).abs() < 1e-3, "{r:?}");
        assert!((r.ap11 - 100.0).abs() < 1e-3, "{r:?}");
        assert!((r.ap_curve - 100.0).abs() < 1e-3, "{r:?}");
        // With exactly 40 the devkit's sampling tops out at 39/40; the whole curve does not.
        let r = average_precision(&perfect(40), Evaluated::Car, Difficulty::Moderate);
        assert!((r.ap40 - 97.5).abs() < 1e-3, "{r:?}");
        assert!((r.ap_curve - 100.0).abs() < 1e-3, "{r:?}");
    }

    #[test]
    fn few_boxes_cap_the_devkit_but_not_the_curve() {
        // 4 cars found perfectly: the devkit's sampling gives (4 thresholds, recall 1/4 steps).
        let frames = vec![EvalFrame {
            gt: (0..4).map(|k| gt("Car", bx(100.0 * k as f32))).collect(),
            dets: (0..4)
                .map(|k| det("Car", bx(100.0 * k as f32), 0.9 - k as f32 * 0.1))
                .collect(),
        }];
        let r = average_precision(&frames, Evaluated::Car, Difficulty::Moderate);
        assert_eq!(r.n_gt, 4);
        assert!((r.ap_curve - 100.0).abs() < 1e-3);
        // Four sampled thresholds fill prec[0..4] with 1.0: R40 counts indices 1..=3 -> 3/40.
        assert!((r.ap40 - 7.5).abs() < 1e-3, "{r:?}");
        // 11-point: indices 0 and 4 -> only index 0 is filled -> 1/11.
        assert!((r.ap11 - 100.0 / 11.0).abs() < 1e-3, "{r:?}");
    }

    #[test]
    fn false_positive_worked_by_hand() {
        // 2 pedestrians; detections: TP 0.9, FP 0.8 (nothing there), TP 0.7.
        // Curve: (P=1, R=.5) at 0.9; (P=2/3, R=1) at 0.7. Interpolated precision: 1 for
        // recall <= .5 (20 points), 2/3 above (20 points): AP = (20 + 20*2/3)/40 = 83.33.
        let frames = vec![EvalFrame {
            gt: vec![gt("Pedestrian", bx(0.0)), gt("Pedestrian", bx(200.0))],
            dets: vec![
                det("Pedestrian", bx(0.0), 0.9),
                det("Pedestrian", bx(500.0), 0.8),
                det("Pedestrian", bx(200.0), 0.7),
            ],
        }];
        let r = average_precision(&frames, Evaluated::Pedestrian, Difficulty::Moderate);
        assert!((r.ap_curve - 83.333).abs() < 0.01, "{r:?}");
    }

    #[test]
    fn dontcare_and_neighbours_are_ignored() {
        // A detection inside a DontCare region and one on a Van: neither is a false positive.
        let frames = vec![EvalFrame {
            gt: vec![
                gt("Car", bx(0.0)),
                gt("DontCare", bx(300.0)),
                gt("Van", bx(600.0)),
            ],
            dets: vec![
                det("Car", bx(0.0), 0.9),
                det("Car", bx(300.0), 0.95),
                det("Car", bx(600.0), 0.97),
            ],
        }];
        let r = average_precision(&frames, Evaluated::Car, Difficulty::Moderate);
        assert_eq!(r.n_gt, 1);
        assert!((r.ap_curve - 100.0).abs() < 1e-3, "{r:?}");
        // Without the DontCare line the 0.95 detection is a false positive ahead of the TP.
        let frames = vec![EvalFrame {
            gt: vec![gt("Car", bx(0.0))],
            dets: vec![det("Car", bx(0.0), 0.9), det("Car", bx(300.0), 0.95)],
        }];
        let r = average_precision(&frames, Evaluated::Car, Difficulty::Moderate);
        assert!((r.ap_curve - 50.0).abs() < 1e-3, "{r:?}");
        // Small boxes are not counted at Easy (min height 40 px): no ground truth there.
        let small = vec![EvalFrame {
            gt: vec![gt("Car", Box2::new(0.0, 0.0, 30.0, 30.0))],
            dets: vec![],
        }];
        assert_eq!(
            average_precision(&small, Evaluated::Car, Difficulty::Easy).n_gt,
            0
        );
        assert_eq!(
            average_precision(&small, Evaluated::Car, Difficulty::Moderate).n_gt,
            1
        );
    }
}
