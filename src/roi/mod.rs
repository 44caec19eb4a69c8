//! R-YOLO regions: the cluster ROIs merged into at most N crops for the detector.
//!
//! From `shared/notes/r-yolo-study.md`: merging into at most two regions keeps recall with a
//! fifth of the pixels; a 2x scale finds far more small objects; crop origins must lie on the
//! detector's stride grid. So: each ROI asks for 2x when its box is short (a far object), 1x
//! otherwise; ROIs are merged bottom-up, always taking the merge that adds the fewest detector
//! pixels, until at most `max_regions` remain (and while a merge saves pixels); then regions are
//! snapped to the stride grid, and 2x is dropped where the total would exceed the pixel budget;
//! where that is not enough, near objects that share a region with far ones are looked at apart,
//! at half scale.

pub mod band;
mod budget;
mod merge;
pub mod pack;
mod region;
pub mod second;
#[cfg(test)]
mod tests;

use crate::api::Box2;
use crate::segment::Priority;
pub use band::FarBand;
use budget::{coarse, cut_once, refill};
use merge::{merge, Wanted};
pub use region::PlannedRegion;

crate::params! {
    /// Region planning parameters.
    pub struct RegionParams {
        /// ROIs whose cluster box is shorter than this (pixels) are far objects, upscaled.
        pub small_height_px: f32 = 40.0,
        /// The upscale for small ROIs.
        pub upscale: f32 = 2.0,
        /// ROIs at least this tall (pixels) are near objects the detector sees as well at
        /// `downscale`.
        pub large_height_px: f32 = 160.0,
        /// The scale for large ROIs.
        pub downscale: f32 = 0.5,
        /// Detector pixels of all regions together, as a share of the image's pixels.
        pub pixel_budget: f32 = 0.4,
        /// ROIs the budget left out that are at least `large_height_px` / 2 tall (near vans,
        /// trucks, cars cut by the image edge) are still seen, at `downscale`, in regions of
        /// their own within this further share of the image's pixels (0: they stay unseen).
        pub coarse_pixel_budget: f32 = 0.1,
        /// A left-out ROI with at least this share of its box inside a region was seen there
        /// (an object that region cut is scored down, not missed) and gets no coarse look.
        pub seen_share: f32 = 0.5,
        /// Smallest crop side in image pixels, for context.
        pub min_side_px: f32 = 96.0,
        /// Fixed cost of one more detector run, in pixels (so near ROIs share a region).
        pub run_overhead_px: f32 = 8192.0,
        /// Where no other step brings the regions within `pixel_budget`, a region holding both
        /// near ROIs (at least `large_height_px` / 2 tall) and far ones gives its near ones to
        /// the coarse look, which then sees them at `downscale`, whatever its budget.
        pub split_mixed: bool = true,
        /// At most this many regions of their own, at 1x at most, for the far ROIs taller than
        /// a road user that the budget steps left out (far vans and trucks), within what those
        /// steps left unspent of `pixel_budget` (0: none) ...
        pub refill_runs: usize = 1,
        /// ... whose cluster's footprint spans at least this (metres, its diagonal: a van or
        /// truck shows at least its width, 1.6 m or more; poles and trunks are under 1 m).
        pub refill_min_footprint_m: f32 = 1.4,
        /// Above 0: most detector pixels a frame's regions hold together, fine and coarse
        /// looks, as a share of the whole image's tensor at 1x (the `full-native` baseline's);
        /// over it, every region is scaled down alike, a bound on the slowest frame's cost
        /// (0: no cap; what the cap costs: README).
        pub max_share: f32 = 0.6,
        /// Above 0: the far band, where road users `far_band_near_m` to `segment.max_range_m`
        /// out stand (their returns too few for a cluster, or taken for ground), is looked at
        /// at `upscale` in the columns where the LiDAR has far returns of components too small
        /// or too low to be kept (not ground, walls or trees) and no fine region at 1x or more
        /// looks, the fullest first, within this further share of the image's pixels (and
        /// `max_share`; a span wider than what is left, where it is fullest) ...
        pub far_band_pixel_budget: f32 = 0.1,
        /// ... from this range out (nearer road users are 30 px or more tall: their ROIs ask
        /// for regions) ...
        pub far_band_near_m: f32 = 50.0,
        /// ... up to this height over the ground (a truck's roof is cut, a car's or a
        /// rider's is not) ...
        pub far_band_top_m: f32 = 3.0,
        /// ... where a span of columns holds at least this many such returns.
        pub far_band_min_returns: usize = 3,
        /// The far band is looked at also on a frame whose fine and coarse looks `max_share`
        /// shrank (off: there the road users' looks were already cut below the scales they
        /// asked for, and a band look would spend what the cap's rounding left on returns no
        /// cluster holds).
        pub far_band_when_capped: bool = false,
    }
}

/// The image regions are cut from, and the detector's stride grid they are snapped to (the
/// detector's own: `Detector::stride`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Canvas {
    pub width: u32,
    pub height: u32,
    pub stride: u32,
}

/// One ROI as the planner sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoiInput {
    /// The context box (cluster box with margin).
    pub ctx: Box2,
    /// Height of the tight cluster box, pixels: short boxes are far objects, upscaled.
    pub height: f32,
    /// How much the cluster looks like a car, pedestrian or cyclist: when the pixel budget is
    /// short, the lowest priority present is left out of the regions first, then the next
    /// (those clusters stay obstacles, only unseen by the detector).
    pub priority: Priority,
    /// The diagonal of the cluster's footprint, metres (a thin face's length at any angle).
    pub footprint_m: f32,
}

impl RegionParams {
    /// Is an ROI of this tight height a near object, one the coarse look can see at
    /// `downscale` (at least `large_height_px` / 2 tall)?
    pub(crate) fn is_near(&self, height: f32) -> bool {
        height >= self.large_height_px / 2.0
    }

    /// The most tensor pixels a frame's looks hold together (`max_share` of the whole image's
    /// tensor at 1x); `None` when uncapped.
    pub(crate) fn pixel_cap(&self, canvas: &Canvas) -> Option<f32> {
        let whole = PlannedRegion::whole(canvas.width, canvas.height, canvas.stride);
        (self.max_share > 0.0).then(|| self.max_share * whole.pixels() as f32)
    }

    /// The scale an ROI of this tight height asks for.
    pub(crate) fn desired_scale(&self, height: f32) -> f32 {
        if height < self.small_height_px {
            self.upscale
        } else if height >= self.large_height_px {
            self.downscale
        } else {
            1.0
        }
    }
}

/// `regions` scaled down alike until their tensors hold at most `max_pixels` together (a
/// huge image, or regions over a huge image, cost no more than that); unchanged when they fit.
pub fn fit(regions: Vec<PlannedRegion>, max_pixels: u64, stride: u32) -> Vec<PlannedRegion> {
    let t = tensor_pixels(&regions);
    if t <= max_pixels {
        return regions;
    }
    let mut f = (max_pixels as f64 / t as f64).sqrt() as f32;
    loop {
        let scaled: Vec<PlannedRegion> = regions.iter().map(|r| r.rescaled(f, stride)).collect();
        // Tensors round up to the stride: shrink a little more until they fit (or cannot).
        if tensor_pixels(&scaled) <= max_pixels || f < 1e-3 {
            return scaled;
        }
        f *= 0.95;
    }
}

/// The detector pixels `regions` hold together (what `fit` bounds).
fn tensor_pixels(regions: &[PlannedRegion]) -> u64 {
    regions.iter().map(|g| g.pixels() as u64).sum()
}

/// `regions` (`plan_capped`'s, `capped` when `max_share` shrank them) with the far band's
/// looks (`regions.far_band_pixel_budget`, `far_band_when_capped`).
pub fn with_far_band(
    mut regions: Vec<PlannedRegion>,
    capped: bool,
    band: Option<&FarBand>,
    canvas: &Canvas,
    p: &RegionParams,
) -> Vec<PlannedRegion> {
    let wanted = p.far_band_pixel_budget > 0.0 && (p.far_band_when_capped || !capped);
    if let Some(band) = band.filter(|_| wanted) {
        let looks = band::band_looks(band, &regions, canvas, p);
        regions.extend(looks);
    }
    regions
}

/// Plans the regions for `rois`.
pub fn plan(
    rois: &[RoiInput],
    canvas: &Canvas,
    max_regions: usize,
    p: &RegionParams,
) -> Vec<PlannedRegion> {
    plan_capped(rois, canvas, max_regions, p).0
}

/// `plan`, and whether `max_share` scaled its regions down.
pub fn plan_capped(
    rois: &[RoiInput],
    canvas: &Canvas,
    max_regions: usize,
    p: &RegionParams,
) -> (Vec<PlannedRegion>, bool) {
    let (width, height) = (canvas.width, canvas.height);
    let mut rois: Vec<Wanted> = rois
        .iter()
        .filter(|r| r.ctx.is_proper())
        .map(|&roi| Wanted {
            roi,
            scale: p.desired_scale(roi.height),
        })
        .collect();
    let max_regions = max_regions.max(1);
    // Over the pixel budget, in this order: leave out the lowest-priority ROIs (while a higher
    // priority remains), level by level; drop the upscale of the costliest upscaled region;
    // halve the costliest region of only tall ROIs; split the costliest region holding both
    // tall and short ROIs, its tall ones to the coarse look. Merge again after each step
    // (regions apart only because of their scales may share a crop).
    let budget = p.pixel_budget * width as f32 * height as f32;
    // Each step lowers a scale or removes ROIs, so this ends; the cap is a second guard.
    let mut steps = 0;
    let mut left_out: Vec<RoiInput> = Vec::new();
    // The near ROIs of mixed regions: the coarse look holds them whatever a region cuts.
    let mut split: Vec<RoiInput> = Vec::new();
    let mut regions = loop {
        steps += 1;
        let items = merge(&rois, max_regions, p);
        let regions: Vec<PlannedRegion> = items.iter().map(|it| p.snap(it, canvas)).collect();
        let total: usize = regions.iter().map(|r| r.pixels()).sum();
        let fits = total as f32 <= budget;
        if fits || steps > 64 {
            break regions;
        }
        if !cut_once(&mut rois, &mut left_out, &mut split, &items, &regions, p) {
            break regions;
        }
    };
    // A left-out ROI mostly inside a region was seen there.
    let unseen = |left_out: &mut Vec<RoiInput>, regions: &[PlannedRegion]| {
        left_out.retain(|r| {
            !regions
                .iter()
                .any(|g| r.ctx.covered_by(&g.crop_box()) >= p.seen_share)
        })
    };
    unseen(&mut left_out, &regions);
    // A near object split from a far one would have been seen at 1x: it is not shrunk further.
    let coarse_budget = if split.is_empty() {
        p.coarse_pixel_budget * width as f32 * height as f32
    } else {
        f32::INFINITY
    };
    left_out.extend(split);
    let fine = regions.len();
    regions.extend(coarse(&left_out, canvas, max_regions, coarse_budget, p));
    let cap = p.pixel_cap(canvas);
    if p.refill_runs > 0 {
        unseen(&mut left_out, &regions);
        let (planned, coarse) = regions.split_at(fine);
        // Nor past the cap below: over it, every region would be shrunk for this one.
        let coarse_px: usize = coarse.iter().map(|g| g.pixels()).sum();
        let room = cap.map_or(budget, |c| budget.min(c - coarse_px as f32));
        let extra = refill(planned, &left_out, canvas, p.refill_runs, room, p);
        regions.extend(extra);
    }
    // `fit` shrinks the regions exactly when they hold more than the cap.
    let capped = cap.is_some_and(|c| tensor_pixels(&regions) > c as u64);
    if let Some(cap) = cap {
        regions = fit(regions, cap as u64, canvas.stride);
    }
    regions.sort_by_key(|r| (r.y0, r.x0));
    (regions, capped)
}
