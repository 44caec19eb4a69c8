//! The far band: the rows where road users far out stand, looked at upscaled where the LiDAR
//! saw something there that no kept cluster explains.
//!
//! Past ~50 m a car returns a handful of points, a ring or two: too few for a cluster, or low
//! enough to pass for ground, so no ROI asks for it and no region may hold it. The camera
//! still sees it, 15-30 px tall, where the ground at that range meets the image. The band is
//! those rows; its columns are those holding far returns of components too small or too low
//! to be kept (`Segmentation::sparse`: not walls, trees or buildings, which are too big), and
//! no fine region at 1x or more already holds them.

use super::{Canvas, PlannedRegion, RegionParams};
use crate::api::Look;
use crate::project::project;
use crate::segment::{self, Segmentation, ViewPoint};

/// Where the far band lies in one frame and what the LiDAR left unexplained in it.
#[derive(Debug, Clone, PartialEq)]
pub struct FarBand {
    /// The band's rows, `[y0, y1)` in image pixels.
    pub y0: f32,
    pub y1: f32,
    /// Per image column, the far returns in the band that no kept cluster explains (of
    /// components too small or too low to be kept, up to a road user's height).
    pub unexplained: Vec<u16>,
}

/// Rows above and below the band's projected edges: a far box's own slack (the ground model
/// and the calibration are a few pixels off at 50-80 m).
const ROW_MARGIN_PX: f32 = 4.0;
/// Columns either side of a span's outermost unexplained return: the returns of a far car may
/// lie at one end of it (a car side-on at 50 m is 65 px long).
const SPAN_PAD_PX: f32 = 32.0;
/// The narrowest part of a span worth a look: a car side-on at 50 m and a little context.
const MIN_PART_PX: f32 = 96.0;

impl FarBand {
    /// The band of the frame whose camera rows are `rows` (`Calib::image_rows`): the ground
    /// straight ahead from `far_band_near_m` out to `max_range_m`, and objects up to
    /// `far_band_top_m` over it. `None` when it misses the image or is off.
    pub fn of(
        seg: &Segmentation,
        rows: &[[f32; 4]; 3],
        (width, height): (u32, u32),
        p: &RegionParams,
        sp: &segment::Params,
    ) -> Option<FarBand> {
        let (near, far) = (p.far_band_near_m, sp.max_range_m);
        if p.far_band_pixel_budget <= 0.0 || near >= far || near.is_nan() {
            return None;
        }
        let ground = &seg.ground_model;
        let row = |x: f32, up: f32| project(rows, [x, 0.0, ground.height_at(x, 0.0) + up]);
        let (_, bottom, _) = row(near, 0.0)?;
        let (_, top, _) = row(far, p.far_band_top_m)?;
        let (_, top_near, _) = row(near, p.far_band_top_m)?;
        let y0 = (top.min(top_near) - ROW_MARGIN_PX).max(0.0);
        let y1 = (bottom + ROW_MARGIN_PX).min(height as f32);
        if y1 - y0 < 1.0 || (y1 - y0).is_nan() {
            return None;
        }
        let mut unexplained = vec![0u16; width as usize];
        // Most sparse returns are near clutter: the range and rows first, the ground lookup
        // only for the far ones in the band.
        let in_band = |vp: &&ViewPoint| {
            (near..=far).contains(&vp.range) && vp.v >= y0 && vp.v < y1 && vp.u >= 0.0
        };
        for vp in seg.sparse.iter().map(|&i| seg.at(i)).filter(in_band) {
            if vp.z - ground.height_at(vp.x, vp.y) <= sp.road_user_max_height_m {
                if let Some(n) = unexplained.get_mut(vp.u as usize) {
                    *n = n.saturating_add(1);
                }
            }
        }
        Some(FarBand {
            y0,
            y1,
            unexplained,
        })
    }
}

/// The band's looks: each span of columns with at least `far_band_min_returns` unexplained
/// returns that no fine region at 1x or more holds, at `upscale`, the fullest spans first,
/// within `far_band_pixel_budget` and what `max_share` leaves over `planned` (a span wider
/// than what is left is looked at where it is fullest).
pub(super) fn band_looks(
    band: &FarBand,
    planned: &[PlannedRegion],
    canvas: &Canvas,
    p: &RegionParams,
) -> Vec<PlannedRegion> {
    let (width, height) = (canvas.width, canvas.height);
    let image_px = width as f32 * height as f32;
    let spent: usize = planned.iter().map(|r| r.pixels()).sum();
    let room = p
        .pixel_cap(canvas)
        .map_or(f32::INFINITY, |c| c - spent as f32);
    let budget = (p.far_band_pixel_budget * image_px).min(room);
    let band_h = band.y1 - band.y0;
    let mut held = vec![false; width as usize];
    for r in planned
        .iter()
        .filter(|r| r.look == Look::Rois && r.scale >= 1.0)
    {
        let rows = (r.y1 as f32).min(band.y1) - (r.y0 as f32).max(band.y0);
        if rows >= 0.9 * band_h {
            let end = (r.x1 as usize).min(held.len());
            held[(r.x0 as usize).min(end)..end].fill(true);
        }
    }
    // Spans of unheld columns with returns, joined across gaps up to twice the pad.
    let mut spans: Vec<(f32, f32, u32)> = Vec::new();
    for (x, &n) in band.unexplained.iter().enumerate() {
        if n == 0 || held.get(x).copied().unwrap_or(true) {
            continue;
        }
        let x = x as f32;
        match spans.last_mut() {
            Some((_, hi, count)) if x - *hi <= 2.0 * SPAN_PAD_PX => {
                *hi = x + 1.0;
                *count += n as u32;
            }
            _ => spans.push((x, x + 1.0, n as u32)),
        }
    }
    let mut looks: Vec<(PlannedRegion, u32)> = Vec::new();
    for (lo, hi, count) in spans
        .into_iter()
        .filter(|s| s.2 as usize >= p.far_band_min_returns)
    {
        let r = snapped(lo - SPAN_PAD_PX, hi + SPAN_PAD_PX, band, canvas, p.upscale);
        // Snapping may make neighbouring spans overlap: one crop for both.
        match looks.last_mut() {
            Some((last, n)) if last.x1 >= r.x0 => {
                *last = snapped(last.x0 as f32, r.x1 as f32, band, canvas, p.upscale);
                *n += count;
            }
            _ => looks.push((r, count)),
        }
    }
    looks.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.x0.cmp(&b.0.x0)));
    let mut total = 0.0f32;
    let mut out: Vec<PlannedRegion> = Vec::new();
    for (r, _) in looks {
        // A look wider than what is left is cut down to its fullest part that fits.
        let fitted = if total + r.pixels() as f32 <= budget {
            Some(r)
        } else {
            fullest_part(&r, budget - total, band, &held, canvas, p.upscale)
        };
        if let Some(r) = fitted {
            total += r.pixels() as f32;
            out.push(r);
        }
    }
    out.sort_by_key(|r| r.x0);
    out
}

/// The part of `look` within `room` tensor pixels that holds the most unheld unexplained
/// returns, on the grid, at least `MIN_PART_PX` wide; `None` when none fits.
fn fullest_part(
    look: &PlannedRegion,
    room: f32,
    band: &FarBand,
    held: &[bool],
    canvas: &Canvas,
    scale: f32,
) -> Option<PlannedRegion> {
    let g = (canvas.stride as f32 / scale).max(1.0);
    let rows = look.tensor.height as f32;
    // Image columns whose tensor fits the room, whole grid steps.
    let width = ((room / rows / scale / g).floor() * g).min(look.crop_w() as f32);
    if width < MIN_PART_PX {
        return None;
    }
    let count = |x0: f32| -> u32 {
        let (a, b) = (
            x0 as usize,
            ((x0 + width) as usize).min(band.unexplained.len()),
        );
        (a..b)
            .filter(|&x| !held[x])
            .map(|x| band.unexplained[x] as u32)
            .sum()
    };
    let mut best = (0u32, look.x0 as f32);
    let mut x0 = look.x0 as f32;
    while x0 + width <= look.x1 as f32 {
        let n = count(x0);
        if n > best.0 {
            best = (n, x0);
        }
        x0 += g;
    }
    let r = snapped(best.1, best.1 + width, band, canvas, scale);
    (best.0 > 0 && r.pixels() as f32 <= room).then_some(r)
}

/// The band's rows over `[x0, x1)` at `scale`, the origin on the detector's stride grid (as
/// every region's: a box then maps back exactly).
fn snapped(x0: f32, x1: f32, band: &FarBand, canvas: &Canvas, scale: f32) -> PlannedRegion {
    let g = (canvas.stride as f32 / scale).max(1.0);
    let (w, h) = (canvas.width as f32, canvas.height as f32);
    let floor = |v: f32| ((v.max(0.0) / g).floor() * g) as u32;
    // The far end grows to fill the tensor the stride rounds up to: those pixels are paid for.
    let fill = |lo: u32, hi: f32, max: f32| {
        let side = ((hi - lo as f32).max(1.0) / g).ceil() * g;
        (lo as f32 + side).min(max) as u32
    };
    let (cx0, cy0) = (floor(x0), floor(band.y0));
    let (cx1, cy1) = (fill(cx0, x1, w), fill(cy0, band.y1, h));
    PlannedRegion {
        look: Look::Band,
        ..PlannedRegion::new(cx0, cy0, cx1, cy1, scale, canvas.stride)
    }
}

#[cfg(test)]
#[path = "band_tests.rs"]
mod tests;
