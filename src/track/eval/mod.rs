//! `ryolo eval-track`: the KITTI tracking benchmark's CLEAR MOT evaluation on 3D (or 2D) IoU,
//! with the score swept over 40 recall points for sAMOTA, AMOTA and AMOTP (AB3DMOT's
//! protocol): a track's score is the mean of its boxes' scores, a threshold keeps whole
//! tracks; MOTA, MOTP, IDS, FRAG, FP and FN are reported at the threshold of best MOTA.

pub mod frame;
pub mod report;

use super::geometry::{iou_2d, iou_3d};
use super::kitti::{Labelled, TrackClass};
use frame::{count, trajectory, FrameCount, Hypothesis, TrajectoryCount, Truth};
use std::collections::{BTreeMap, HashMap};

/// How boxes are compared.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub enum Space {
    /// 3D IoU of the boxes in the camera frame.
    Box3d,
    /// IoU of the image boxes.
    Box2d,
}

/// The evaluation's rules (the devkit's defaults).
#[derive(Clone, Debug, PartialEq)]
pub struct Rules {
    pub space: Space,
    /// Lowest overlap of a pair.
    pub min_overlap: f64,
    /// Unpaired tracker boxes no taller than this (px) count for nothing.
    pub min_height: f64,
    /// An unpaired tracker box with more than this share of its image box inside a DontCare
    /// area counts for nothing, in 2D and in 3D alike (DontCare areas have no 3D box; the
    /// devkit and AB3DMOT's 3D evaluation both test the image boxes at 0.5).
    pub dontcare_share: f64,
    pub max_truncation: i32,
    pub max_occlusion: i32,
    /// Recall points of the sweep.
    pub recall_points: usize,
}

impl Default for Rules {
    fn default() -> Self {
        Rules {
            space: Space::Box3d,
            min_overlap: 0.25,
            min_height: 25.0,
            dontcare_share: 0.5,
            max_truncation: 0,
            max_occlusion: 2,
            recall_points: 40,
        }
    }
}

/// A labelled box's neighbouring class: paired with it, a tracker box is neither true nor false.
fn neighbour(class: TrackClass) -> Option<&'static str> {
    match class {
        TrackClass::Car => Some("van"),
        TrackClass::Pedestrian => Some("person_sitting"),
        TrackClass::Cyclist => None,
    }
}

/// One sequence's boxes of one class, by frame, with the overlaps computed once.
pub struct SequenceData {
    pub name: String,
    frames: Vec<FrameData>,
}

struct FrameData {
    truth: Vec<Truth>,
    /// Tracker boxes: (track id, the track's mean score, ignorable when unpaired).
    hyp: Vec<(i64, f64, bool)>,
    overlap: Vec<Vec<f64>>,
}

fn is(kind: &str, name: &str) -> bool {
    kind.eq_ignore_ascii_case(name)
}

impl SequenceData {
    /// The frames `0..frames` of a sequence's labels and results, for `class`.
    pub fn new(
        name: &str,
        frames: u32,
        labels: &[Labelled],
        results: &[Labelled],
        class: TrackClass,
        rules: &Rules,
    ) -> SequenceData {
        let n = labels
            .iter()
            .chain(results)
            .map(|l| l.frame + 1)
            .max()
            .unwrap_or(0)
            .max(frames) as usize;
        let near = neighbour(class);
        let of_class =
            |l: &&Labelled| is(&l.kind, class.name()) || near.is_some_and(|n| is(&l.kind, n));
        let mut by_frame: Vec<(Vec<&Labelled>, Vec<&Labelled>, Vec<&Labelled>)> =
            (0..n).map(|_| Default::default()).collect();
        for l in labels {
            if is(&l.kind, "DontCare") {
                by_frame[l.frame as usize].1.push(l);
            } else if of_class(&l) && l.id >= 0 {
                by_frame[l.frame as usize].0.push(l);
            }
        }
        for r in results.iter().filter(|r| of_class(r) && r.id >= 0) {
            by_frame[r.frame as usize].2.push(r);
        }
        let mut frames: Vec<FrameData> = by_frame
            .into_iter()
            .map(|(gt, dc, tr)| FrameData::new(&gt, &dc, &tr, class, rules))
            .collect();
        let means = track_means(&frames);
        for (id, score, _) in frames.iter_mut().flat_map(|f| f.hyp.iter_mut()) {
            *score = means[id];
        }
        SequenceData {
            name: name.to_string(),
            frames,
        }
    }
}

fn overlap(a: &Labelled, b: &Labelled, space: Space) -> f64 {
    match space {
        Space::Box3d => iou_3d(&a.box3, &b.box3),
        Space::Box2d => iou_2d(&a.box2, &b.box2, false),
    }
}

impl FrameData {
    fn new(
        gt: &[&Labelled],
        dc: &[&Labelled],
        tr: &[&Labelled],
        class: TrackClass,
        rules: &Rules,
    ) -> FrameData {
        let near = neighbour(class);
        let is_near = |l: &Labelled| near.is_some_and(|n| is(&l.kind, n));
        let truth = gt
            .iter()
            .map(|g| Truth {
                id: g.id,
                ignored: g.truncated > rules.max_truncation
                    || g.occluded > rules.max_occlusion
                    || is_near(g),
            })
            .collect();
        let in_dontcare = |t: &Labelled| {
            dc.iter()
                .any(|d| iou_2d(&t.box2, &d.box2, true) > rules.dontcare_share)
        };
        let hyp = tr
            .iter()
            .map(|t| {
                let height = (t.box2[1] - t.box2[3]).abs();
                let ignorable = is_near(t) || height <= rules.min_height || in_dontcare(t);
                (t.id, t.score.unwrap_or(-1.0), ignorable)
            })
            .collect();
        let overlap = gt
            .iter()
            .map(|g| tr.iter().map(|t| overlap(g, t, rules.space)).collect())
            .collect();
        FrameData {
            truth,
            hyp,
            overlap,
        }
    }
}

/// The totals of one pass at one score threshold.
#[derive(Default, Debug, Clone, PartialEq, serde::Serialize)]
pub struct Totals {
    pub tp: u64,
    pub fp: u64,
    #[serde(rename = "fn")]
    pub fn_: u64,
    pub n_gt: u64,
    pub ids: u64,
    pub frag: u64,
    pub mostly_tracked: u64,
    pub partly_tracked: u64,
    pub mostly_lost: u64,
    pub trajectories: u64,
    pub overlap_sum: f64,
}

impl Totals {
    pub fn mota(&self) -> f64 {
        if self.n_gt == 0 {
            return f64::NEG_INFINITY;
        }
        1.0 - (self.fn_ + self.fp + self.ids) as f64 / self.n_gt as f64
    }

    /// MOTA scaled to the recall `r` the threshold was chosen for, in [0, 1].
    pub fn smota(&self, r: f64) -> f64 {
        if self.n_gt == 0 {
            return 0.0;
        }
        let n = self.n_gt as f64;
        let errors = (self.fn_ + self.fp + self.ids) as f64;
        (1.0 - (errors - (1.0 - r) * n) / (r * n)).clamp(0.0, 1.0)
    }

    /// Mean overlap of the pairs.
    pub fn motp(&self) -> f64 {
        if self.tp == 0 {
            0.0
        } else {
            self.overlap_sum / self.tp as f64
        }
    }

    fn add_frame(&mut self, c: &FrameCount) {
        self.tp += c.tp;
        self.fp += c.fp;
        self.fn_ += c.fn_;
        self.n_gt += c.n_gt;
        self.overlap_sum += c.overlap_sum;
    }

    fn add_trajectory(&mut self, t: &TrajectoryCount) {
        self.ids += t.ids;
        self.frag += t.frag;
        self.mostly_tracked += t.mostly_tracked;
        self.partly_tracked += t.partly_tracked;
        self.mostly_lost += t.mostly_lost;
        self.trajectories += 1 - t.ignored;
    }
}

/// Each track's mean score over a sequence's frames.
fn track_means(frames: &[FrameData]) -> HashMap<i64, f64> {
    let mut sums: HashMap<i64, (f64, u32)> = HashMap::new();
    for f in frames {
        for (id, s, _) in &f.hyp {
            let e = sums.entry(*id).or_default();
            e.0 += s;
            e.1 += 1;
        }
    }
    sums.into_iter()
        .map(|(id, (s, n))| (id, s / n as f64))
        .collect()
}

/// One pass over `seqs` keeping the tracks whose mean score is at least `threshold`; also the
/// paired boxes' (mean) scores.
pub fn pass(seqs: &[SequenceData], threshold: f64, rules: &Rules) -> (Totals, Vec<f64>) {
    let mut totals = Totals::default();
    let mut scores = Vec::new();
    for seq in seqs {
        let mut trajectories: BTreeMap<i64, Vec<(i64, bool)>> = BTreeMap::new();
        for f in &seq.frames {
            let keep: Vec<usize> = (0..f.hyp.len())
                .filter(|&t| f.hyp[t].1 >= threshold)
                .collect();
            let hyp: Vec<Hypothesis> = keep
                .iter()
                .map(|&t| Hypothesis {
                    id: f.hyp[t].0,
                    score: f.hyp[t].1,
                    ignorable: f.hyp[t].2,
                })
                .collect();
            let overlap: Vec<Vec<f64>> = f
                .overlap
                .iter()
                .map(|row| keep.iter().map(|&t| row[t]).collect())
                .collect();
            let c = count(&f.truth, &hyp, &overlap, rules);
            totals.add_frame(&c);
            scores.extend_from_slice(&c.scores);
            for (g, a) in f.truth.iter().zip(&c.assigned) {
                trajectories.entry(g.id).or_default().push(*a);
            }
        }
        for t in trajectories.values() {
            totals.add_trajectory(&trajectory(t));
        }
    }
    (totals, scores)
}

/// The score thresholds at which recall reaches 1/L, 2/L, ... (as far as it goes), from the
/// paired boxes' scores of an unthresholded pass and the count of ground truth.
pub fn thresholds(scores: &[f64], num_gt: u64, points: usize) -> Vec<(f64, f64)> {
    let mut s = scores.to_vec();
    s.sort_by(|a, b| b.total_cmp(a));
    let n = num_gt.max(1) as f64;
    let step = 1.0 / points as f64;
    let mut current = 0.0;
    let mut out = Vec::new();
    for (i, &score) in s.iter().enumerate() {
        let left = (i + 1) as f64 / n;
        let last = i + 1 == s.len();
        let right = if last { left } else { (i + 2) as f64 / n };
        if right - current < current - left && !last {
            continue;
        }
        out.push((score, current));
        current += step;
    }
    out.into_iter().skip(1).collect()
}

/// One class's result in one space at one overlap threshold.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ClassResult {
    pub class: TrackClass,
    pub space: Space,
    pub min_overlap: f64,
    pub samota: f64,
    pub amota: f64,
    pub amotp: f64,
    /// The threshold of best MOTA and the totals there.
    pub best_threshold: f64,
    pub best: Totals,
    pub mota: f64,
    pub motp: f64,
    /// The sweep: (recall target, threshold, MOTA, sMOTA, MOTP).
    pub sweep: Vec<(f64, f64, f64, f64, f64)>,
}

/// Evaluates one class: an unthresholded pass for the scores, then a pass per recall point.
pub fn evaluate(seqs: &[SequenceData], class: TrackClass, rules: &Rules) -> ClassResult {
    let (all, scores) = pass(seqs, f64::NEG_INFINITY, rules);
    let points = rules.recall_points as f64;
    let mut sweep = Vec::new();
    let mut best: Option<(f64, Totals)> = None;
    for (thr, recall) in thresholds(&scores, all.tp + all.fn_, rules.recall_points) {
        let (t, _) = pass(seqs, thr, rules);
        sweep.push((recall, thr, t.mota(), t.smota(recall), t.motp()));
        if best.as_ref().is_none_or(|(_, b)| t.mota() > b.mota()) {
            best = Some((thr, t));
        }
    }
    let (best_threshold, best) = best.unwrap_or((f64::NEG_INFINITY, all));
    ClassResult {
        class,
        space: rules.space,
        min_overlap: rules.min_overlap,
        samota: sweep.iter().map(|s| s.3).sum::<f64>() / points,
        amota: sweep.iter().map(|s| s.2).sum::<f64>() / points,
        amotp: sweep.iter().map(|s| s.4).sum::<f64>() / points,
        best_threshold,
        mota: best.mota(),
        motp: best.motp(),
        best,
        sweep,
    }
}

#[cfg(test)]
mod tests;
