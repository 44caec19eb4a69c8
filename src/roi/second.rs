//! A second look around a detection a region's edge cut. Regions are built from cluster ROIs,
//! and a cluster may be part of an object (the right 28 px of a car whose left end is ground
//! or another cluster): the region's edge then runs through the object, and the detector
//! sees a part of it, scored down as a likely false positive (`detect.cut_score_factor`). A
//! second crop at the same scale, grown past the cut side by the box's own size, shows the
//! object whole: its detection of that object (the box holding most of the cut one) joins the
//! others when it reaches past the region's crop, and NMS then prefers it to the cut part.
//! Only what a fine region (`Look::Rois`) cut is looked at again, only at that region's scale,
//! and only where no other region's detection already holds the object whole.

use super::PlannedRegion;
use crate::api::{Box2, Look};

/// A first-pass detection a region's edge cut.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cut {
    /// In image pixels.
    pub bbox: Box2,
    /// The detector's score, before the cut rule.
    pub score: f32,
    /// The region it came from.
    pub region: usize,
}

impl Cut {
    /// Whether `b`, from this cut's second look, is the whole of the object cut: it holds at
    /// least half of the cut box and reaches past the region's crop (inside it the region saw
    /// it already).
    pub fn completed_by(&self, b: &Box2, regions: &[PlannedRegion]) -> bool {
        self.completed_at(b, regions, 0.5)
    }

    /// `completed_by` with `b` holding at least `cover` of the cut box.
    pub fn completed_at(&self, b: &Box2, regions: &[PlannedRegion], cover: f32) -> bool {
        self.bbox.covered_by(b) >= cover && regions.get(self.region).is_some_and(|r| !r.holds(b))
    }
}

/// Context on every side of a second look, as a share of the box's size along that side's
/// axis (a car's neighbours and the road under it help the detector as they did the first
/// time).
const CONTEXT_SHARE: f32 = 0.25;

/// A second look and the cut it is for.
pub type SecondLook = (PlannedRegion, Cut);

/// How the second looks are bounded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SecondLookLimits {
    /// Looks a frame at most.
    pub runs: usize,
    /// A look's tensor pixels at most, at its region's scale (a larger look is not taken).
    pub max_px: usize,
    /// The tensor pixels the frame has left for them.
    pub budget_px: u64,
    /// Within this many pixels of an edge a box touches it (`detect.cut_edge_px`).
    pub edge_px: f32,
}

/// The second looks for `cuts` (the best-scored first), each at its region's scale, with the
/// cut it is for, within `limits`. None for a cut box a look already holds, for one another
/// region's detection in `whole` (image box, region) completes (its box stands; a look would
/// add a copy), for a cut of a coarse look (it sees near objects loosely by design: a look at
/// its scale only adds another loose box), nor for a look over `limits.max_px` (shrunk, it
/// would see the object coarser than its region did).
pub fn second_looks(
    cuts: &[Cut],
    whole: &[(Box2, usize)],
    regions: &[PlannedRegion],
    (width, height): (u32, u32),
    stride: u32,
    limits: &SecondLookLimits,
) -> Vec<SecondLook> {
    let mut order: Vec<&Cut> = cuts
        .iter()
        .filter(|c| {
            !whole
                .iter()
                .any(|(b, region)| *region != c.region && c.completed_by(b, regions))
        })
        .collect();
    order.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut looks: Vec<SecondLook> = Vec::new();
    let mut left = limits.budget_px;
    for c in order {
        if looks.len() >= limits.runs {
            break;
        }
        if looks.iter().any(|(l, _)| l.holds(&c.bbox)) {
            continue;
        }
        let Some(r) = regions.get(c.region).filter(|r| r.look == Look::Rois) else {
            continue;
        };
        let look = grown(&c.bbox, r, (width, height), limits.edge_px, stride);
        if look.pixels() > limits.max_px || look.pixels() as u64 > left || !look.holds(&c.bbox) {
            continue;
        }
        left -= look.pixels() as u64;
        looks.push((look, *c));
    }
    looks
}

/// The crop of `b` grown by its own width past each side `r` cut it on (its height past a cut
/// top or bottom) and by `CONTEXT_SHARE` all round, inside the image, at `r`'s scale.
fn grown(
    b: &Box2,
    r: &PlannedRegion,
    (width, height): (u32, u32),
    tol: f32,
    stride: u32,
) -> PlannedRegion {
    let c = r.crop_box();
    let (bw, bh) = (b.width(), b.height());
    let cut_left = r.x0 > 0 && b.x1 <= c.x1 + tol;
    let cut_top = r.y0 > 0 && b.y1 <= c.y1 + tol;
    let cut_right = r.x1 < width && b.x2 >= c.x2 - tol;
    let cut_bottom = r.y1 < height && b.y2 >= c.y2 - tol;
    let grow = |cut: bool, size: f32| size * (CONTEXT_SHARE + if cut { 1.0 } else { 0.0 });
    let x0 = (b.x1 - grow(cut_left, bw)).floor().max(0.0) as u32;
    let y0 = (b.y1 - grow(cut_top, bh)).floor().max(0.0) as u32;
    let x1 = ((b.x2 + grow(cut_right, bw)).ceil() as u32).clamp(x0 + 1, width);
    let y1 = ((b.y2 + grow(cut_bottom, bh)).ceil() as u32).clamp(y0 + 1, height);
    PlannedRegion {
        look: Look::Second,
        ..PlannedRegion::new(x0, y0, x1, y1, r.scale, stride)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(runs: usize, budget_px: u64) -> SecondLookLimits {
        SecondLookLimits {
            runs,
            max_px: 65_536,
            budget_px,
            edge_px: 2.0,
        }
    }

    #[test]
    fn a_box_cut_on_the_left_is_seen_again_grown_leftwards_at_its_scale() {
        // A region from x 736, the box from 737: cut on the left. 51 x 23 px: grown 51 + 12.75
        // to the left, 12.75 right, 5.75 up and down (by hand).
        let r = PlannedRegion::new(736, 128, 1184, 256, 1.0, 32);
        let cut = Cut {
            bbox: Box2::new(737.0, 176.0, 788.0, 199.0),
            score: 0.84,
            region: 0,
        };
        let looks = second_looks(&[cut], &[], &[r], (1242, 375), 32, &limits(4, 1 << 20));
        assert_eq!(looks.len(), 1);
        let l = looks[0].0;
        assert_eq!((l.x0, l.y0, l.x1, l.y1), (673, 170, 801, 205));
        assert_eq!((l.scale, l.look), (1.0, Look::Second));
        // 128 x 35 at 1x, padded to the 32 px stride: 128 x 64.
        assert_eq!((l.tensor.width, l.tensor.height), (128, 64));
    }

    #[test]
    fn looks_stay_within_their_runs_budget_and_the_image() {
        let r = PlannedRegion::new(0, 128, 832, 256, 2.0, 32);
        // Cut at the bottom (256), near the image's left edge.
        let low = Cut {
            bbox: Box2::new(4.0, 201.0, 60.0, 256.0),
            score: 0.7,
            region: 0,
        };
        let looks = second_looks(&[low], &[], &[r], (1242, 375), 32, &limits(4, 1 << 20));
        let l = looks[0].0;
        // Down by its height and a quarter (55 + 13.75), left only to the image's edge.
        assert_eq!((l.x0, l.y0, l.x1, l.y1), (0, 187, 74, 325));
        // Too few pixels left, or no runs: none.
        assert!(second_looks(&[low], &[], &[r], (1242, 375), 32, &limits(4, 1000)).is_empty());
        assert!(second_looks(&[low], &[], &[r], (1242, 375), 32, &limits(0, 1 << 20)).is_empty());
        // A look over the pixel cap (74 x 138 px at 2x: 160 x 288 = 46,080) is not taken,
        // not shrunk.
        let capped = SecondLookLimits {
            max_px: 46_079,
            ..limits(4, 1 << 20)
        };
        assert!(second_looks(&[low], &[], &[r], (1242, 375), 32, &capped).is_empty());
        let fits = SecondLookLimits {
            max_px: 46_080,
            ..capped
        };
        let l = second_looks(&[low], &[], &[r], (1242, 375), 32, &fits)[0].0;
        assert_eq!((l.scale, l.pixels()), (2.0, 46_080));
    }

    #[test]
    fn a_cut_another_region_saw_whole_or_a_coarse_look_cut_gets_no_look() {
        // A 1x region from x 736 cuts a car's left end (737-788); a second region to the left
        // saw the whole car (700-788).
        let fine = PlannedRegion::new(736, 128, 1184, 256, 1.0, 32);
        let left = PlannedRegion::new(320, 128, 768, 256, 1.0, 32);
        let cut = Cut {
            bbox: Box2::new(737.0, 176.0, 788.0, 199.0),
            score: 0.84,
            region: 0,
        };
        let run = |whole: &[(Box2, usize)], regions: &[PlannedRegion]| {
            second_looks(&[cut], whole, regions, (1242, 375), 32, &limits(4, 1 << 20)).len()
        };
        let seen = Box2::new(700.0, 175.0, 788.0, 200.0);
        assert_eq!(run(&[(seen, 1)], &[fine, left]), 0);
        // The same region's box, or another's that holds under half the cut box, completes
        // nothing: the look is taken.
        assert_eq!(run(&[(seen, 0)], &[fine, left]), 1);
        let beside = Box2::new(700.0, 175.0, 760.0, 200.0);
        assert_eq!(run(&[(beside, 1)], &[fine, left]), 1);
        // The coarse look's cuts are its own: no look.
        let coarse = PlannedRegion {
            look: Look::Coarse,
            ..PlannedRegion::new(736, 0, 1242, 375, 0.5, 32)
        };
        assert_eq!(run(&[], &[coarse]), 0);
    }

    #[test]
    fn the_best_cut_goes_first_and_a_box_its_look_holds_gets_no_other() {
        let r = PlannedRegion::new(736, 128, 1184, 256, 1.0, 32);
        let cut = |x1: f32, score: f32| Cut {
            bbox: Box2::new(x1, 176.0, x1 + 40.0, 199.0),
            score,
            region: 0,
        };
        // Two boxes on the same cut edge, the second inside the first's look.
        let looks = second_looks(
            &[cut(737.0, 0.4), cut(736.5, 0.9)],
            &[],
            &[r],
            (1242, 375),
            32,
            &limits(4, 1 << 20),
        );
        assert_eq!(looks.len(), 1);
        assert_eq!(looks[0].0.x0, (736.5f32 - 50.0).floor() as u32);
        // At one run, only the best one.
        let far = Cut {
            bbox: Box2::new(1150.0, 150.0, 1184.0, 180.0),
            score: 0.95,
            region: 0,
        };
        let one = second_looks(
            &[cut(737.0, 0.4), far],
            &[],
            &[r],
            (1242, 375),
            32,
            &limits(1, 1 << 20),
        );
        assert_eq!(one.len(), 1);
        assert!(one[0].0.holds(&far.bbox));
    }
}
