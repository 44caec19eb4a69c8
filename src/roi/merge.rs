//! Bottom-up merging of ROIs into regions by the detector pixels a merge adds, and the snap
//! of a merged box to the detector's stride grid.

use super::{Canvas, PlannedRegion, RegionParams, RoiInput};
use crate::api::Box2;

/// An ROI with the scale it asks for (or was given, once the budget is short).
#[derive(Debug, Clone, Copy)]
pub(super) struct Wanted {
    pub(super) roi: RoiInput,
    pub(super) scale: f32,
}

#[derive(Clone)]
pub(super) struct Item {
    pub(super) b: Box2,
    pub(super) scale: f32,
    /// Indices of the ROIs merged into this item.
    pub(super) members: Vec<usize>,
}

fn cost(b: &Box2, scale: f32, p: &RegionParams) -> f32 {
    b.width() * b.height() * scale * scale + p.run_overhead_px
}

/// What merging `a` and `b` adds (`a` the one earlier in the list: the sum is not reordered).
pub(super) fn merge_cost(a: &Item, b: &Item, p: &RegionParams) -> f32 {
    let s = a.scale.max(b.scale);
    cost(&a.b.union(&b.b), s, p) - cost(&a.b, a.scale, p) - cost(&b.b, b.scale, p)
}

/// Bottom-up merging: always the merge that adds the fewest detector pixels; continues past
/// `max_regions` only while merges save pixels. The pairs' costs are kept between merges and
/// only the two items a merge changes (the merged one, and the last one moved into the freed
/// place) are costed again, so a crowded frame's hundred ROIs plan in O(n^2) costings; each
/// row's cheapest pair is kept too, so finding the next merge reads a row per item, not every
/// pair (the same pair as a scan of every pair, ties included: the first in (i, j) order).
pub(super) fn merge(rois: &[Wanted], max_regions: usize, p: &RegionParams) -> Vec<Item> {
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
    // row[i]: the first cheapest pair (i, j), j in i + 1..m, and its cost.
    let row_of = |pair: &[f32], i: usize, m: usize| {
        let mut best = (f32::INFINITY, usize::MAX);
        for (j, &delta) in pair[i * n + i + 1..i * n + m].iter().enumerate() {
            if delta < best.0 {
                best = (delta, i + 1 + j);
            }
        }
        best
    };
    let mut row: Vec<(f32, usize)> = (0..n).map(|i| row_of(&pair, i, n)).collect();
    while items.len() > 1 {
        let m = items.len();
        let mut best = (f32::INFINITY, 0, 0);
        for (i, &(delta, j)) in row[..m].iter().enumerate() {
            if delta < best.0 {
                best = (delta, i, j);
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
        let moved = j < items.len();
        if moved {
            recost(j, &items);
        }
        // Rows i and j are new; another row keeps its cheapest pair unless that pair changed
        // or left (columns i, j and the old last one), and else only columns i and j can
        // undercut it.
        let m = items.len();
        for (k, r) in row[..m].iter_mut().enumerate() {
            if k == i || (moved && k == j) || [i, j, m].contains(&r.1) {
                *r = row_of(&pair, k, m);
                continue;
            }
            for c in [i, j] {
                if c > k && c < m {
                    let delta = pair[k * n + c];
                    if delta < r.0 || (delta == r.0 && c < r.1) {
                        *r = (delta, c);
                    }
                }
            }
        }
    }
    items
}

impl RegionParams {
    /// The crop of a merged item: grown to `min_side_px` for context, snapped to the stride
    /// grid at its scale, inside the image.
    pub(super) fn snap(&self, it: &Item, canvas: &Canvas) -> PlannedRegion {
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
