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

use crate::api::{Box2, Look};
use crate::detect::preprocess::Crop;
use crate::detect::TensorShape;
use crate::segment::Priority;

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

/// A crop of the image and how it is fed to the detector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannedRegion {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
    pub scale: f32,
    /// The detector input: the resized crop pasted top-left, padded up to the stride.
    pub tensor: TensorShape,
    pub look: Look,
}

impl PlannedRegion {
    pub fn crop_w(&self) -> u32 {
        self.x1 - self.x0
    }
    pub fn crop_h(&self) -> u32 {
        self.y1 - self.y0
    }
    pub fn pixels(&self) -> usize {
        self.tensor.pixels()
    }

    /// The crop as an image box.
    pub fn crop_box(&self) -> Box2 {
        Box2::new(
            self.x0 as f32,
            self.y0 as f32,
            self.x1 as f32,
            self.y1 as f32,
        )
    }

    /// A crop of `[x0, x1) x [y0, y1)` at `scale`, tensor padded up to the stride.
    pub fn new(x0: u32, y0: u32, x1: u32, y1: u32, scale: f32, stride: u32) -> PlannedRegion {
        let up = |v: f32| ((v / stride as f32).ceil().max(1.0) as usize) * stride as usize;
        PlannedRegion {
            x0,
            y0,
            x1,
            y1,
            scale,
            tensor: TensorShape {
                width: up((x1 - x0) as f32 * scale),
                height: up((y1 - y0) as f32 * scale),
            },
            look: Look::Rois,
        }
    }

    /// The whole image at scale 1 (the `full-native` baseline).
    pub fn whole(width: u32, height: u32, stride: u32) -> PlannedRegion {
        PlannedRegion {
            look: Look::Whole,
            ..PlannedRegion::new(0, 0, width, height, 1.0, stride)
        }
    }

    /// The whole image letterboxed into `side x side` (the `full` baseline).
    pub fn letterbox(width: u32, height: u32, tensor: TensorShape) -> PlannedRegion {
        let scale = (tensor.width as f32 / width as f32).min(tensor.height as f32 / height as f32);
        PlannedRegion {
            x0: 0,
            y0: 0,
            x1: width,
            y1: height,
            scale,
            tensor,
            look: Look::Letterbox,
        }
    }

    /// Does the image box `b` reach within `tol` pixels of an edge of this crop that lies
    /// inside the `width x height` image (where the crop may have cut an object)?
    pub fn cuts(&self, b: &Box2, width: u32, height: u32, tol: f32) -> bool {
        let c = self.crop_box();
        (self.x0 > 0 && b.x1 <= c.x1 + tol)
            || (self.y0 > 0 && b.y1 <= c.y1 + tol)
            || (self.x1 < width && b.x2 >= c.x2 - tol)
            || (self.y1 < height && b.y2 >= c.y2 - tol)
    }

    /// Does this crop hold all of the image box `b`?
    pub fn holds(&self, b: &Box2) -> bool {
        b.covered_by(&self.crop_box()) >= 0.999
    }

    /// The same crop at `factor` times its scale.
    pub fn rescaled(&self, factor: f32, stride: u32) -> PlannedRegion {
        PlannedRegion {
            look: self.look,
            ..PlannedRegion::new(
                self.x0,
                self.y0,
                self.x1,
                self.y1,
                self.scale * factor,
                stride,
            )
        }
    }

    /// What the preprocessor cuts out of the image for this region.
    pub fn crop(&self) -> Crop {
        Crop {
            x0: self.x0,
            y0: self.y0,
            width: self.crop_w(),
            height: self.crop_h(),
            resized: self.resized(),
            tensor: self.tensor,
        }
    }

    /// A box in this region's tensor pixels, in image pixels.
    pub fn to_image(&self, b: &Box2) -> Box2 {
        b.unscale(self.scale, self.x0 as f32, self.y0 as f32)
    }

    /// The resized crop's size inside the tensor.
    pub fn resized(&self) -> (u32, u32) {
        let w = (self.crop_w() as f32 * self.scale).round() as u32;
        let h = (self.crop_h() as f32 * self.scale).round() as u32;
        (
            w.clamp(1, self.tensor.width as u32),
            h.clamp(1, self.tensor.height as u32),
        )
    }
}

/// An ROI with the scale it asks for (or was given, once the budget is short).
#[derive(Debug, Clone, Copy)]
struct Wanted {
    roi: RoiInput,
    scale: f32,
}

#[derive(Clone)]
struct Item {
    b: Box2,
    scale: f32,
    /// Indices of the ROIs merged into this item.
    members: Vec<usize>,
}

fn cost(b: &Box2, scale: f32, p: &RegionParams) -> f32 {
    b.width() * b.height() * scale * scale + p.run_overhead_px
}

/// What merging `a` and `b` adds (`a` the one earlier in the list: the sum is not reordered).
fn merge_cost(a: &Item, b: &Item, p: &RegionParams) -> f32 {
    let s = a.scale.max(b.scale);
    cost(&a.b.union(&b.b), s, p) - cost(&a.b, a.scale, p) - cost(&b.b, b.scale, p)
}

/// Bottom-up merging: always the merge that adds the fewest detector pixels; continues past
/// `max_regions` only while merges save pixels. The pairs' costs are kept between merges and
/// only the two items a merge changes (the merged one, and the last one moved into the freed
/// place) are costed again, so a crowded frame's hundred ROIs plan in O(n^2) costings.
fn merge(rois: &[Wanted], max_regions: usize, p: &RegionParams) -> Vec<Item> {
    let mut items: Vec<Item> = rois
        .iter()
        .enumerate()
        .map(|(i, w)| Item {
            b: w.roi.ctx,
            scale: w.scale,
            members: vec![i],
        })
        .collect();
    let n = items.len();
    // pair[i * n + j], i < j: merge_cost(items[i], items[j]).
    let mut pair = vec![0.0f32; n * n];
    for i in 0..n {
        for j in i + 1..n {
            pair[i * n + j] = merge_cost(&items[i], &items[j], p);
        }
    }
    while items.len() > 1 {
        let m = items.len();
        let mut best = (f32::INFINITY, 0, 0);
        for i in 0..m {
            for (j, &delta) in pair[i * n + i + 1..i * n + m].iter().enumerate() {
                if delta < best.0 {
                    best = (delta, i, i + 1 + j);
                }
            }
        }
        if m <= max_regions && best.0 > 0.0 {
            break;
        }
        let (_, i, j) = best;
        let b = items.swap_remove(j);
        let a = &mut items[i];
        a.b = a.b.union(&b.b);
        a.scale = a.scale.max(b.scale);
        a.members.extend(b.members);
        let mut recost = |k: usize, items: &[Item]| {
            for l in 0..items.len() {
                let (lo, hi) = (k.min(l), k.max(l));
                if lo != hi {
                    pair[lo * n + hi] = merge_cost(&items[lo], &items[hi], p);
                }
            }
        };
        recost(i, &items);
        if j < items.len() {
            recost(j, &items);
        }
    }
    items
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
}

impl RegionParams {
    /// Is an ROI of this tight height a near object, one the coarse look can see at
    /// `downscale` (at least `large_height_px` / 2 tall)?
    fn is_near(&self, height: f32) -> bool {
        height >= self.large_height_px / 2.0
    }

    /// The scale an ROI of this tight height asks for.
    fn desired_scale(&self, height: f32) -> f32 {
        if height < self.small_height_px {
            self.upscale
        } else if height >= self.large_height_px {
            self.downscale
        } else {
            1.0
        }
    }

    /// The crop of a merged item: grown to `min_side_px` for context, snapped to the stride
    /// grid at its scale, inside the image.
    fn snap(&self, it: &Item, canvas: &Canvas) -> PlannedRegion {
        let (width, height) = (canvas.width, canvas.height);
        let g = (canvas.stride as f32 / it.scale).max(1.0);
        let mut b = it.b;
        let grow = |lo: &mut f32, hi: &mut f32, max: f32| {
            if *hi - *lo < self.min_side_px {
                let c = (*lo + *hi) / 2.0;
                *lo = (c - self.min_side_px / 2.0).max(0.0);
                *hi = (*lo + self.min_side_px).min(max);
            }
        };
        grow(&mut b.x1, &mut b.x2, width as f32);
        grow(&mut b.y1, &mut b.y2, height as f32);
        let x0 = ((b.x1 / g).floor() * g).max(0.0) as u32;
        let y0 = ((b.y1 / g).floor() * g).max(0.0) as u32;
        let x1 = (((b.x2 - x0 as f32) / g).ceil() * g + x0 as f32).min(width as f32) as u32;
        let y1 = (((b.y2 - y0 as f32) / g).ceil() * g + y0 as f32).min(height as f32) as u32;
        PlannedRegion::new(
            x0,
            y0,
            x1.max(x0 + 1),
            y1.max(y0 + 1),
            it.scale,
            canvas.stride,
        )
    }
}

/// `regions` scaled down alike until their tensors hold at most `max_pixels` together (a
/// huge image, or regions over a huge image, cost no more than that); unchanged when they fit.
pub fn fit(regions: Vec<PlannedRegion>, max_pixels: u64, stride: u32) -> Vec<PlannedRegion> {
    let total = |r: &[PlannedRegion]| r.iter().map(|g| g.pixels() as u64).sum::<u64>();
    let t = total(&regions);
    if t <= max_pixels {
        return regions;
    }
    let mut f = (max_pixels as f64 / t as f64).sqrt() as f32;
    loop {
        let scaled: Vec<PlannedRegion> = regions.iter().map(|r| r.rescaled(f, stride)).collect();
        // Tensors round up to the stride: shrink a little more until they fit (or cannot).
        if total(&scaled) <= max_pixels || f < 1e-3 {
            return scaled;
        }
        f *= 0.95;
    }
}

/// Plans the regions for `rois`.
pub fn plan(
    rois: &[RoiInput],
    canvas: &Canvas,
    max_regions: usize,
    p: &RegionParams,
) -> Vec<PlannedRegion> {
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
    left_out.retain(|r| {
        !regions
            .iter()
            .any(|g| r.ctx.covered_by(&g.crop_box()) >= p.seen_share)
    });
    // A near object split from a far one would have been seen at 1x: it is not shrunk further.
    let coarse_budget = if split.is_empty() {
        p.coarse_pixel_budget * width as f32 * height as f32
    } else {
        f32::INFINITY
    };
    left_out.extend(split);
    regions.extend(coarse(&left_out, canvas, max_regions, coarse_budget, p));
    regions.sort_by_key(|r| (r.y0, r.x0));
    regions
}

/// One step toward the pixel budget (see `plan`); false when no step is left.
fn cut_once(
    rois: &mut Vec<Wanted>,
    left_out: &mut Vec<RoiInput>,
    split: &mut Vec<RoiInput>,
    items: &[Item],
    regions: &[PlannedRegion],
    p: &RegionParams,
) -> bool {
    let lowest = rois.iter().map(|r| r.roi.priority).min();
    if let Some(lowest) = lowest.filter(|&l| rois.iter().any(|r| r.roi.priority > l)) {
        let (kept, out): (Vec<Wanted>, Vec<Wanted>) = std::mem::take(rois)
            .into_iter()
            .partition(|r| r.roi.priority > lowest);
        *rois = kept;
        left_out.extend(out.into_iter().map(|w| w.roi));
        return true;
    }
    let costliest = |pred: &dyn Fn(&Item) -> bool| {
        (0..items.len())
            .filter(|&k| pred(&items[k]))
            .max_by_key(|&k| regions[k].pixels())
    };
    if let Some(k) = costliest(&|it: &Item| it.scale > 1.0 && it.scale > p.downscale) {
        items[k].members.iter().for_each(|&m| rois[m].scale = 1.0);
        return true;
    }
    let tall = |m: usize| p.is_near(rois[m].roi.height);
    let only_tall = |it: &Item| it.scale > p.downscale && it.members.iter().all(|&m| tall(m));
    if let Some(k) = costliest(&only_tall) {
        items[k]
            .members
            .iter()
            .for_each(|&m| rois[m].scale = p.downscale);
        return true;
    }
    let mixed = |it: &Item| {
        p.split_mixed && it.members.iter().any(|&m| tall(m)) && it.members.iter().any(|&m| !tall(m))
    };
    if let Some(k) = costliest(&mixed) {
        let near: Vec<usize> = items[k]
            .members
            .iter()
            .copied()
            .filter(|&m| tall(m))
            .collect();
        let (out, kept): (Vec<_>, Vec<_>) = std::mem::take(rois)
            .into_iter()
            .enumerate()
            .partition(|(m, _)| near.contains(m));
        split.extend(out.into_iter().map(|(_, w)| w.roi));
        *rois = kept.into_iter().map(|(_, w)| w).collect();
        // Without the near ones, the far ones may fit at the scales they asked for.
        rois.iter_mut()
            .for_each(|w| w.scale = p.desired_scale(w.roi.height));
        return true;
    }
    false
}

/// The regions for the large ROIs the budget left out: at `downscale`, merged like the others,
/// shrunk alike to fit `coarse_pixel_budget`. A near object is many pixels tall, so a coarse
/// look finds it at a small share of what the fine regions cost.
fn coarse(
    left_out: &[RoiInput],
    canvas: &Canvas,
    max_regions: usize,
    budget: f32,
    p: &RegionParams,
) -> Vec<PlannedRegion> {
    let large: Vec<Wanted> = left_out
        .iter()
        .filter(|r| p.is_near(r.height))
        .map(|&roi| Wanted {
            roi,
            scale: p.downscale,
        })
        .collect();
    let budget = budget.max(0.0);
    if large.is_empty() || budget < 1.0 {
        return Vec::new();
    }
    let regions = merge(&large, max_regions, p)
        .iter()
        .map(|it| PlannedRegion {
            look: Look::Coarse,
            ..p.snap(it, canvas)
        })
        .collect();
    fit(regions, budget as u64, canvas.stride)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A KITTI image under YOLOX's stride.
    const KITTI: Canvas = Canvas {
        width: 1242,
        height: 375,
        stride: 32,
    };

    #[test]
    fn merges_to_at_most_n_on_the_stride_grid() {
        let p = RegionParams::default();
        let rois = [
            Box2::new(100.0, 150.0, 300.0, 300.0),
            Box2::new(310.0, 160.0, 420.0, 290.0),
            Box2::new(900.0, 170.0, 930.0, 200.0),
            Box2::new(950.0, 165.0, 980.0, 195.0),
            Box2::new(600.0, 140.0, 700.0, 320.0),
        ];
        let heights = [150.0, 130.0, 25.0, 25.0, 150.0];
        let inputs: Vec<RoiInput> = rois
            .iter()
            .zip(heights)
            .map(|(b, h)| RoiInput {
                ctx: *b,
                height: h,
                priority: Priority::RoadUser,
            })
            .collect();
        let r = plan(&inputs, &KITTI, 2, &p);
        assert_eq!(r.len(), 2);
        for reg in &r {
            let g = (32.0 / reg.scale) as u32;
            assert_eq!(reg.x0 % g, 0);
            assert_eq!(reg.y0 % g, 0);
            assert_eq!(reg.tensor.width % 32, 0);
            assert_eq!(reg.tensor.height % 32, 0);
            assert!(reg.x1 <= 1242 && reg.y1 <= 375);
        }
        // Every ROI lies inside some region.
        for b in &rois {
            assert!(
                r.iter().any(|g| g.crop_box().union(b) == g.crop_box()),
                "{b:?}"
            );
        }
        // The two far, short ROIs got their own upscaled region.
        let far = r
            .iter()
            .find(|g| g.x0 as f32 <= 900.0 && g.x1 as f32 >= 980.0)
            .unwrap();
        assert_eq!(far.scale, 2.0);
        let total: usize = r.iter().map(|g| g.pixels()).sum();
        assert!(total as f32 <= 0.4 * 1242.0 * 375.0, "{total}");
        assert!(plan(&[], &KITTI, 2, &p).is_empty());
        assert_eq!(plan(&inputs, &KITTI, 1, &p).len(), 1);
    }

    #[test]
    fn budget_drops_the_upscale() {
        let p = RegionParams {
            pixel_budget: 0.2,
            ..Default::default()
        };
        // One wide band of short ROIs across the image: 2x would cost far too much.
        let rois = [
            Box2::new(0.0, 150.0, 600.0, 200.0),
            Box2::new(620.0, 150.0, 1240.0, 200.0),
        ];
        let inputs: Vec<RoiInput> = rois
            .iter()
            .map(|b| RoiInput {
                ctx: *b,
                height: 30.0,
                priority: Priority::RoadUser,
            })
            .collect();
        let r = plan(&inputs, &KITTI, 1, &p);
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].scale, 1.0);
        let r = PlannedRegion::new(32, 64, 96, 128, 2.0, 32);
        assert_eq!(
            r.to_image(&Box2::new(0.0, 0.0, 4.0, 8.0)),
            Box2::new(32.0, 64.0, 34.0, 68.0)
        );
        let lb = PlannedRegion::letterbox(
            1242,
            375,
            TensorShape {
                width: 416,
                height: 416,
            },
        );
        assert_eq!(lb.resized(), (416, 126));
    }

    /// Over budget, the lowest priority goes first, level by level; within budget nothing
    /// is left out.
    #[test]
    fn budget_leaves_out_the_lowest_priority_first() {
        let roi = |x0: f32, x1: f32, priority: Priority| RoiInput {
            ctx: Box2::new(x0, 120.0, x1, 300.0),
            height: 150.0,
            priority,
        };
        // A road user in the middle, a fragment left of it, a tall hedge at the right edge.
        let inputs = [
            roi(500.0, 700.0, Priority::RoadUser),
            roi(300.0, 400.0, Priority::Fragment),
            roi(1000.0, 1240.0, Priority::Tall),
        ];
        let covers = |r: &[PlannedRegion], x0: f32, x1: f32| {
            r.iter().any(|g| g.x0 as f32 <= x0 && g.x1 as f32 >= x1)
        };
        let plan_at = |budget: f32| {
            let p = RegionParams {
                pixel_budget: budget,
                coarse_pixel_budget: 0.0,
                ..Default::default()
            };
            plan(&inputs, &KITTI, 2, &p)
        };
        // Enough pixels: all three are looked at.
        let r = plan_at(1.0);
        assert!(covers(&r, 500.0, 700.0) && covers(&r, 300.0, 400.0) && covers(&r, 1000.0, 1240.0));
        // Short: the tall one is left out, the fragment stays.
        let r = plan_at(0.25);
        assert!(covers(&r, 500.0, 700.0) && covers(&r, 300.0, 400.0));
        assert!(!covers(&r, 1000.0, 1240.0), "{r:?}");
        // Shorter: only the road user is left.
        let r = plan_at(0.12);
        assert!(covers(&r, 500.0, 700.0));
        assert!(
            !covers(&r, 300.0, 400.0) && !covers(&r, 1000.0, 1240.0),
            "{r:?}"
        );
        // Never below one level: with only road users over budget, they all stay.
        let r = plan_at(0.01);
        assert!(covers(&r, 500.0, 700.0), "{r:?}");
    }

    /// A near van the budget leaves out is seen at `downscale` within the coarse budget; a
    /// short one left out stays unseen (at half scale the detector would not find it).
    #[test]
    fn left_out_large_rois_get_a_coarse_region() {
        let roi = |x0: f32, x1: f32, y0: f32, y1: f32, priority: Priority| RoiInput {
            ctx: Box2::new(x0, y0, x1, y1),
            height: y1 - y0,
            priority,
        };
        // A far car (2x), a near van taller than any car, a short post far off to the right.
        let inputs = [
            roi(600.0, 640.0, 170.0, 200.0, Priority::RoadUser),
            roi(20.0, 320.0, 110.0, 310.0, Priority::Tall),
            roi(1150.0, 1160.0, 160.0, 220.0, Priority::Tall),
        ];
        let at = |coarse: f32| {
            let p = RegionParams {
                pixel_budget: 0.05,
                coarse_pixel_budget: coarse,
                ..Default::default()
            };
            plan(&inputs, &KITTI, 2, &p)
        };
        let holds = |r: &[PlannedRegion], b: &RoiInput| r.iter().any(|g| g.holds(&b.ctx));
        let off = at(0.0);
        assert!(
            holds(&off, &inputs[0]) && !holds(&off, &inputs[1]),
            "{off:?}"
        );
        let on = at(0.1);
        let van: Vec<_> = on.iter().filter(|g| g.holds(&inputs[1].ctx)).collect();
        assert_eq!(van.len(), 1, "{on:?}");
        assert_eq!(van[0].scale, 0.5);
        assert!(!holds(&on, &inputs[2]), "{on:?}");
        // The response tells the coarse look from the regions made for the ROIs.
        assert_eq!(van[0].look, Look::Coarse);
        assert!(off.iter().all(|g| g.look == Look::Rois), "{off:?}");
        // The fine regions are as they were; the coarse one costs at most its budget.
        assert!(off.iter().all(|g| on.contains(g)));
        assert!(van[0].pixels() as f32 <= 0.1 * 1242.0 * 375.0);
        // A tighter coarse budget shrinks the look, it does not drop it.
        let tight = at(0.03);
        let van: Vec<_> = tight.iter().filter(|g| g.holds(&inputs[1].ctx)).collect();
        assert!(van.len() == 1 && van[0].scale < 0.5, "{tight:?}");
        assert_eq!(van[0].look, Look::Coarse);
        assert!(van[0].pixels() as f32 <= 0.03 * 1242.0 * 375.0);
    }

    /// Over budget, a region holding a near car and a far one gives the near car to the
    /// coarse look at `downscale` (a car 200 px tall is 100 px there), and the far car, alone,
    /// gets back the 2x it asked for; with `split_mixed` off they share one region at 1x.
    #[test]
    fn a_mixed_region_gives_its_near_rois_to_the_coarse_look() {
        let roi = |x0: f32, x1: f32, y0: f32, y1: f32| RoiInput {
            ctx: Box2::new(x0, y0, x1, y1),
            height: y1 - y0,
            priority: Priority::RoadUser,
        };
        let near = roi(0.0, 420.0, 170.0, 375.0);
        let far = roi(1100.0, 1140.0, 170.0, 200.0);
        let plan_with = |split_mixed: bool| {
            let p = RegionParams {
                split_mixed,
                ..Default::default()
            };
            plan(&[near, far], &KITTI, 1, &p)
        };
        let total = |r: &[PlannedRegion]| r.iter().map(|g| g.pixels()).sum::<usize>();
        let off = plan_with(false);
        assert_eq!(off.len(), 1, "{off:?}");
        assert_eq!(off[0].scale, 1.0);
        assert!(off[0].holds(&near.ctx) && off[0].holds(&far.ctx));
        let on = plan_with(true);
        assert_eq!(on.len(), 2, "{on:?}");
        let coarse: Vec<_> = on.iter().filter(|g| g.look == Look::Coarse).collect();
        assert_eq!(coarse.len(), 1, "{on:?}");
        assert!(
            coarse[0].holds(&near.ctx) && coarse[0].scale == 0.5,
            "{on:?}"
        );
        let fine: Vec<_> = on.iter().filter(|g| g.look == Look::Rois).collect();
        assert!(fine[0].holds(&far.ctx) && fine[0].scale == 2.0, "{on:?}");
        assert!(!fine[0].holds(&near.ctx));
        assert!(total(&on) < total(&off), "{on:?} {off:?}");
        // Within budget, nothing is split.
        let both_near = plan(
            &[near, roi(440.0, 860.0, 170.0, 375.0)],
            &KITTI,
            1,
            &Default::default(),
        );
        assert!(
            both_near.iter().all(|g| g.look == Look::Rois),
            "{both_near:?}"
        );
    }

    /// The cached pair costs pick the same merges, in the same order, as costing every pair
    /// again after each merge (the plain algorithm, written out here).
    #[test]
    fn cached_merging_matches_costing_every_pair_again() {
        fn plain(rois: &[Wanted], max_regions: usize, p: &RegionParams) -> Vec<Item> {
            let mut items: Vec<Item> = (0..rois.len())
                .map(|i| Item {
                    b: rois[i].roi.ctx,
                    scale: rois[i].scale,
                    members: vec![i],
                })
                .collect();
            while items.len() > 1 {
                let mut best = (f32::INFINITY, 0, 0);
                for i in 0..items.len() {
                    for j in i + 1..items.len() {
                        let d = merge_cost(&items[i], &items[j], p);
                        if d < best.0 {
                            best = (d, i, j);
                        }
                    }
                }
                if items.len() <= max_regions && best.0 > 0.0 {
                    break;
                }
                let b = items.swap_remove(best.2);
                let a = &mut items[best.1];
                a.b = a.b.union(&b.b);
                a.scale = a.scale.max(b.scale);
                a.members.extend(b.members);
            }
            items
        }
        // A fixed pseudo-random street: 90 ROIs of every height, then 20 repeated or nested, then
        // 12 equal ones in a row.
        let mut state = 0x2545_f491_u32;
        let mut next = |n: u32| {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            (state % n) as f32
        };
        let p = RegionParams::default();
        let mut rois: Vec<Wanted> = (0..90)
            .map(|_| {
                let (x, y, w, h) = (
                    next(1100),
                    100.0 + next(150),
                    8.0 + next(300),
                    8.0 + next(200),
                );
                let roi = RoiInput {
                    ctx: Box2::new(x, y, (x + w).min(1242.0), (y + h).min(375.0)),
                    height: h,
                    priority: Priority::RoadUser,
                };
                Wanted {
                    roi,
                    scale: p.desired_scale(h),
                }
            })
            .collect();
        // Ties: the same box twice, and boxes inside others, cost alike to merge.
        for k in 0..20 {
            let mut w = rois[k * 3];
            if k % 2 == 1 {
                let b = w.roi.ctx;
                w.roi.ctx = Box2::new(
                    b.x1 + 1.0,
                    b.y1 + 1.0,
                    b.x2.max(b.x1 + 3.0) - 1.0,
                    b.y2.max(b.y1 + 3.0) - 1.0,
                );
            }
            rois.push(w);
        }
        // A row of equal cars a stride apart: many merges cost exactly alike.
        for k in 0..12 {
            let x = 32.0 * k as f32;
            rois.push(Wanted {
                roi: RoiInput {
                    ctx: Box2::new(x, 160.0, x + 30.0, 190.0),
                    height: 30.0,
                    priority: Priority::RoadUser,
                },
                scale: 1.0,
            });
        }
        for max_regions in [1, 2, 4] {
            let (a, b) = (merge(&rois, max_regions, &p), plain(&rois, max_regions, &p));
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                assert_eq!((x.b, x.scale, &x.members), (y.b, y.scale, &y.members));
            }
        }
    }

    #[test]
    fn fit_caps_the_detector_pixels() {
        // A 4000 x 3999 image at native scale: 4000 x 4000 tensor pixels, 8x the cap.
        let whole = PlannedRegion::whole(4000, 3999, 32);
        assert_eq!(whole.pixels(), 4000 * 4000);
        let fitted = fit(vec![whole], 2_000_000, 32);
        assert!(fitted[0].pixels() <= 2_000_000, "{:?}", fitted[0]);
        // Shrunk by about sqrt(8), not more than the stride rounding needs.
        assert!(fitted[0].pixels() >= 1_800_000, "{:?}", fitted[0]);
        assert_eq!(
            (fitted[0].x1, fitted[0].y1),
            (4000, 3999),
            "the whole image is seen"
        );
        // Within the cap, nothing changes.
        let small = PlannedRegion::whole(1242, 375, 32);
        assert_eq!(fit(vec![small], 2_000_000, 32), vec![small]);
    }

    #[test]
    fn cuts_only_at_crop_edges_inside_the_image() {
        let r = PlannedRegion::new(320, 64, 960, 375, 1.0, 32);
        // Reaches the crop's left edge at x = 320, inside the image: may be cut.
        assert!(r.cuts(&Box2::new(321.0, 150.0, 400.0, 250.0), 1242, 375, 2.0));
        // Reaches the right edge at 960.
        assert!(r.cuts(&Box2::new(900.0, 150.0, 959.0, 250.0), 1242, 375, 2.0));
        // Reaches the top at 64.
        assert!(r.cuts(&Box2::new(400.0, 65.0, 500.0, 250.0), 1242, 375, 2.0));
        // Reaches the bottom, which is the image's own edge: not cut.
        assert!(!r.cuts(&Box2::new(400.0, 150.0, 500.0, 375.0), 1242, 375, 2.0));
        // Well inside.
        assert!(!r.cuts(&Box2::new(400.0, 150.0, 500.0, 250.0), 1242, 375, 2.0));
        // The whole image has no inner edges.
        let w = PlannedRegion::whole(1242, 375, 32);
        assert!(!w.cuts(&Box2::new(0.0, 0.0, 1242.0, 375.0), 1242, 375, 2.0));
    }
}
