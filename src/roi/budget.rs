//! The steps that bring the regions within the pixel budget, and the coarse look at the near
//! ROIs they leave out.

use super::merge::{merge, Item, Wanted};
use super::{fit, Canvas, PlannedRegion, RegionParams, RoiInput};
use crate::api::Look;
use crate::segment::Priority;

/// One step toward the pixel budget (see `plan`); false when no step is left.
pub(super) fn cut_once(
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
pub(super) fn coarse(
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

/// Spends what the budget steps left unspent on the far ROIs of vehicle size, taller than a road
/// user, that they left out: a far van or truck goes with every cluster taller than a car when
/// pixels are short, and that step leaves out a whole level at once, often far more than it
/// needed. They get regions of their own (at most `runs`), at 1x at most, where the baseline
/// finds them, the smallest first, while the fine regions (`planned`) stay within `budget`;
/// the regions already planned are not touched, so what those find is unchanged. `left_out`:
/// the ROIs no region holds.
pub(super) fn refill(
    planned: &[PlannedRegion],
    left_out: &[RoiInput],
    canvas: &Canvas,
    runs: usize,
    budget: f32,
    p: &RegionParams,
) -> Vec<PlannedRegion> {
    let pixels = |it: &Item| p.snap(it, canvas).pixels() as f32;
    let mut total: f32 = planned.iter().map(|r| r.pixels() as f32).sum();
    let mut order: Vec<RoiInput> = left_out
        .iter()
        .filter(|r| {
            r.priority == Priority::Tall
                && !p.is_near(r.height)
                && r.footprint_m >= p.refill_min_footprint_m
        })
        .copied()
        .collect();
    order.sort_by(|a, b| a.ctx.area().total_cmp(&b.ctx.area()));
    let mut items: Vec<Item> = Vec::new();
    for roi in order {
        let scale = p.desired_scale(roi.height).min(1.0);
        let alone = Item {
            b: roi.ctx,
            scale,
            members: Vec::new(),
        };
        // The cheapest place: a region of its own while one is left, or the refill region it
        // grows least.
        let mut best = (items.len() < runs).then(|| (pixels(&alone), None, alone));
        for (k, it) in items.iter().enumerate() {
            let grown = Item {
                b: it.b.union(&roi.ctx),
                scale: it.scale.max(scale),
                members: Vec::new(),
            };
            let added = pixels(&grown) - pixels(it);
            if best.as_ref().is_none_or(|(c, _, _)| added < *c) {
                best = Some((added, Some(k), grown));
            }
        }
        if let Some((added, at, item)) = best.filter(|(c, _, _)| total + c <= budget) {
            total += added;
            match at {
                Some(k) => items[k] = item,
                None => items.push(item),
            }
        }
    }
    items.iter().map(|it| p.snap(it, canvas)).collect()
}
