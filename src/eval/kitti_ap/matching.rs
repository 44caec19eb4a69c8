//! One frame's ground truth and detections made ready as the devkit does (ignored boxes,
//! DontCare regions), and its matching at a score threshold.

use super::{Difficulty, EvalFrame, Evaluated};
use crate::api::Box2;

pub(super) struct Prepared {
    gt: Vec<Box2>,
    ignored_gt: Vec<i32>,
    dc: Vec<Box2>,
    dets: Vec<(Box2, f32)>,
    ignored_det: Vec<i32>,
    pub n_valid: usize,
}

pub(super) fn prepare(f: &EvalFrame, class: Evaluated, diff: Difficulty) -> Prepared {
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

pub(super) struct Stats {
    pub tp: usize,
    pub fp: usize,
    pub fn_: usize,
    pub thresholds: Vec<f32>,
}

/// The devkit's `compute_statistics_jit`, for 2D boxes.
pub(super) fn statistics(p: &Prepared, min_overlap: f32, thresh: f32, compute_fp: bool) -> Stats {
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
