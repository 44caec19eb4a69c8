//! One frame of the CLEAR MOT count, with the KITTI devkit's rules: ground truth and tracker
//! boxes paired by an optimal assignment over overlaps at or above the threshold; a labelled
//! object past the truncation or occlusion limit, or of the neighbouring class (Van for Car,
//! Person_sitting for Pedestrian), is neither a hit nor a miss (its tracker box neither true
//! nor false); an unpaired tracker box of the neighbouring class, no taller than `min_height`
//! pixels, or lying in a DontCare area counts for nothing.

use super::super::assign::maximise;
use super::Rules;

/// A labelled object of a frame, reduced to what the count needs.
pub struct Truth {
    pub id: i64,
    /// Not counted either way (truncation, occlusion, neighbouring class).
    pub ignored: bool,
}

/// A tracker box of a frame.
pub struct Hypothesis {
    pub id: i64,
    pub score: f64,
    /// Unpaired, it counts for nothing (neighbouring class, too small, in a DontCare area).
    pub ignorable: bool,
}

/// What one frame adds to the totals.
#[derive(Default, Debug, Clone, PartialEq)]
pub struct FrameCount {
    /// Pairs, the ignored ground truth's included (as the devkit counts TP and MOTP).
    pub tp: u64,
    pub fp: u64,
    pub fn_: u64,
    /// Ground truth that counts (not ignored).
    pub n_gt: u64,
    pub overlap_sum: f64,
    /// The scores of the paired tracker boxes (for the recall sweep).
    pub scores: Vec<f64>,
    /// For each ground truth, in order: the tracker id it was paired with (-1: none), and
    /// whether it was ignored.
    pub assigned: Vec<(i64, bool)>,
}

const MATCH: i64 = 1 << 40;
const SCALE: f64 = 1e6;

/// Counts a frame; `overlap[g][t]` is the overlap of ground truth `g` and hypothesis `t`.
pub fn count(
    truth: &[Truth],
    hyp: &[Hypothesis],
    overlap: &[Vec<f64>],
    rules: &Rules,
) -> FrameCount {
    let (rows, cols) = (truth.len(), hyp.len());
    let mut w = vec![0i64; rows * cols];
    for g in 0..rows {
        for t in 0..cols {
            let o = overlap[g][t];
            // The devkit gates on the cost 1 - overlap; the same float test keeps its ties.
            if 1.0 - o <= 1.0 - rules.min_overlap {
                // More pairs first, then the larger sum of overlaps.
                w[g * cols + t] = MATCH + (o * SCALE).round() as i64;
            }
        }
    }
    let pairs = maximise(rows, cols, &w);
    let mut c = FrameCount {
        assigned: truth.iter().map(|g| (-1, g.ignored)).collect(),
        ..FrameCount::default()
    };
    let mut paired = vec![false; cols];
    for &(g, t) in &pairs {
        c.tp += 1;
        c.overlap_sum += overlap[g][t];
        c.scores.push(hyp[t].score);
        c.assigned[g].0 = hyp[t].id;
        paired[t] = true;
    }
    let ignored_unpaired = (0..cols)
        .filter(|&t| !paired[t] && hyp[t].ignorable)
        .count() as u64;
    c.fp = cols as u64 - pairs.len() as u64 - ignored_unpaired;
    c.n_gt = truth.iter().filter(|g| !g.ignored).count() as u64;
    c.fn_ = c
        .assigned
        .iter()
        .filter(|(id, ignored)| *id < 0 && !ignored)
        .count() as u64;
    c
}

/// Identity switches, fragmentations and the mostly tracked / lost split of one ground-truth
/// trajectory (its frames in order: the paired tracker id or -1, and whether ignored), by the
/// devkit's rules: a switch is a change of tracker id between two consecutive tracked frames;
/// a fragmentation, a tracked frame after an untracked one or a change of id, with the
/// trajectory tracked again in the next frame (or ending there).
#[derive(Default, Debug, Clone, PartialEq)]
pub struct TrajectoryCount {
    pub ids: u64,
    pub frag: u64,
    pub mostly_tracked: u64,
    pub partly_tracked: u64,
    pub mostly_lost: u64,
    /// Every frame of it ignored: not counted.
    pub ignored: u64,
}

pub fn trajectory(frames: &[(i64, bool)]) -> TrajectoryCount {
    let mut c = TrajectoryCount::default();
    let n = frames.len();
    if frames.iter().all(|(_, ign)| *ign) {
        c.ignored = 1;
        return c;
    }
    if frames.iter().all(|(id, _)| *id == -1) {
        c.mostly_lost = 1;
        return c;
    }
    let g = |f: usize| frames[f].0;
    let mut last = g(0);
    let mut tracked = u64::from(g(0) >= 0);
    for (f, &(_, ignored)) in frames.iter().enumerate().skip(1) {
        if ignored {
            last = -1;
            continue;
        }
        if last != g(f) && last != -1 && g(f) != -1 && g(f - 1) != -1 {
            c.ids += 1;
        }
        if f < n - 1 && g(f - 1) != g(f) && last != -1 && g(f) != -1 && g(f + 1) != -1 {
            c.frag += 1;
        }
        if g(f) != -1 {
            tracked += 1;
            last = g(f);
        }
    }
    let f = n - 1;
    if n > 1 && g(f - 1) != g(f) && last != -1 && g(f) != -1 && !frames[f].1 {
        c.frag += 1;
    }
    let counted = n as u64 - frames.iter().filter(|(_, i)| *i).count() as u64;
    let ratio = tracked as f64 / counted as f64;
    if ratio > 0.8 {
        c.mostly_tracked = 1;
    } else if ratio < 0.2 {
        c.mostly_lost = 1;
    } else {
        c.partly_tracked = 1;
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rules() -> Rules {
        Rules::default()
    }

    #[test]
    fn a_frame_pairs_by_overlap_and_ignores_by_rule() {
        let truth = [
            Truth {
                id: 1,
                ignored: false,
            },
            Truth {
                id: 2,
                ignored: true,
            },
            Truth {
                id: 3,
                ignored: false,
            },
        ];
        let hyp = [
            Hypothesis {
                id: 10,
                score: 1.0,
                ignorable: false,
            },
            Hypothesis {
                id: 11,
                score: 2.0,
                ignorable: false,
            },
            Hypothesis {
                id: 12,
                score: 3.0,
                ignorable: true,
            },
            Hypothesis {
                id: 13,
                score: 4.0,
                ignorable: false,
            },
        ];
        // 10 on 1; 11 on the ignored 2; 12 (ignorable) and 13 on nothing; 3 missed (0.2 is
        // under the threshold of 0.25).
        let o = vec![
            vec![0.6, 0.0, 0.0, 0.0],
            vec![0.0, 0.9, 0.0, 0.0],
            vec![0.0, 0.0, 0.0, 0.2],
        ];
        let c = count(&truth, &hyp, &o, &rules());
        assert_eq!((c.tp, c.fp, c.fn_, c.n_gt), (2, 1, 1, 2));
        assert_eq!(c.assigned, [(10, false), (11, true), (-1, false)]);
        assert!((c.overlap_sum - 1.5).abs() < 1e-12);
    }

    #[test]
    fn switches_and_fragmentations_follow_the_devkit() {
        // Tracked by 5, switched to 6: one switch, one fragmentation.
        let t = trajectory(&[(5, false), (5, false), (6, false), (6, false)]);
        assert_eq!((t.ids, t.frag, t.mostly_tracked), (1, 1, 1));
        // Lost for a frame, then the same id again: a fragmentation, no switch.
        let t = trajectory(&[(5, false), (-1, false), (5, false), (5, false)]);
        assert_eq!((t.ids, t.frag), (0, 1));
        // Lost for a frame, then another id: a gap is not a switch (the devkit wants the
        // frame before tracked), but it fragments.
        let t = trajectory(&[(5, false), (-1, false), (6, false), (6, false)]);
        assert_eq!((t.ids, t.frag), (0, 1));
        // An ignored frame between two ids forgets the first.
        let t = trajectory(&[(5, false), (5, true), (6, false), (6, false)]);
        assert_eq!((t.ids, t.frag), (0, 0));
        // Tracked 1 of 5 counted frames: mostly lost is under 0.2, so this is partly tracked.
        let t = trajectory(&[
            (5, false),
            (-1, false),
            (-1, false),
            (-1, false),
            (-1, false),
        ]);
        assert_eq!((t.partly_tracked, t.mostly_lost), (1, 0));
        assert_eq!(trajectory(&[(-1, false), (-1, false)]).mostly_lost, 1);
        assert_eq!(trajectory(&[(3, true)]).ignored, 1);
    }
}
