//! Field-of-view crop: keep the returns in front of the camera that project into the image.

use super::rings::{self, diamond_angle, MIN_RING_POINTS};
use super::{fast_atan2, Params, ViewPoint};
use crate::frame::Calib;

/// Nearest camera depth a point may have (the homogeneous divide blows up near zero).
const MIN_DEPTH_M: f32 = 0.5;

/// Projects every point once with `P2 · R0_rect · Tr_velo_to_cam` and keeps those with positive
/// depth, inside the image, and within the configured range.
pub fn crop(
    points: &[[f32; 4]],
    ring: &[u16],
    calib: &Calib,
    width: u32,
    height: u32,
    p: &Params,
) -> Vec<ViewPoint> {
    let m = calib.image_rows();
    let (w, h) = (width as f32, height as f32);
    let (rmin2, rmax2) = (p.min_range_m * p.min_range_m, p.max_range_m * p.max_range_m);
    let mut out = Vec::with_capacity(points.len() / 4);
    for (i, pt) in points.iter().enumerate() {
        let [x, y, z, _] = *pt;
        // Behind the sensor: never in view of a forward camera; skips half the scan cheaply.
        if x <= 0.0 {
            continue;
        }
        let r2 = x * x + y * y;
        if r2 < rmin2 || r2 > rmax2 {
            continue;
        }
        let d = m[2][0] * x + m[2][1] * y + m[2][2] * z + m[2][3];
        if d < MIN_DEPTH_M {
            continue;
        }
        let u = (m[0][0] * x + m[0][1] * y + m[0][2] * z + m[0][3]) / d;
        let v = (m[1][0] * x + m[1][1] * y + m[1][2] * z + m[1][3]) / d;
        if !(u >= 0.0 && u < w && v >= 0.0 && v < h) {
            continue;
        }
        out.push(ViewPoint {
            idx: i as u32,
            x,
            y,
            z,
            range: r2.sqrt(),
            azimuth: fast_atan2(y, x),
            ring: ring[i],
            u,
            v,
        });
    }
    out
}

/// Ring recovery and the view crop in one pass over the scan (the scan is ~2 MB: reading it
/// once matters). Rings follow `rings::recover_rings`; behind the sensor only the quadrant of a
/// return is needed, since the seam where rings change lies straight ahead. Falls back to the
/// two-pass path (with elevation rings) when the scan order does not look like a sweep.
pub fn crop_with_rings(
    points: &[[f32; 4]],
    calib: &Calib,
    width: u32,
    height: u32,
    p: &Params,
) -> (Vec<ViewPoint>, usize) {
    let m = calib.image_rows();
    let (w, h) = (width as f32, height as f32);
    let (rmin2, rmax2) = (p.min_range_m * p.min_range_m, p.max_range_m * p.max_range_m);
    let mut out = Vec::with_capacity(points.len() / 4);
    let (mut current, mut start, mut prev) = (0u16, 0usize, f32::NAN);
    for (i, pt) in points.iter().enumerate() {
        let [x, y, z, _] = *pt;
        if x == 0.0 && y == 0.0 {
            continue;
        }
        let a = if x > 0.0 {
            diamond_angle(y, x)
        } else if y >= 0.0 {
            1.5
        } else {
            2.5
        };
        if prev - a > 2.0 && i - start >= MIN_RING_POINTS {
            current = current.saturating_add(1);
            start = i;
        }
        prev = a;
        if x <= 0.0 {
            continue;
        }
        let r2 = x * x + y * y;
        if r2 < rmin2 || r2 > rmax2 {
            continue;
        }
        let d = m[2][0] * x + m[2][1] * y + m[2][2] * z + m[2][3];
        if d < MIN_DEPTH_M {
            continue;
        }
        let u = (m[0][0] * x + m[0][1] * y + m[0][2] * z + m[0][3]) / d;
        let v = (m[1][0] * x + m[1][1] * y + m[1][2] * z + m[1][3]) / d;
        if !(u >= 0.0 && u < w && v >= 0.0 && v < h) {
            continue;
        }
        out.push(ViewPoint {
            idx: i as u32,
            x,
            y,
            z,
            range: r2.sqrt(),
            azimuth: fast_atan2(y, x),
            ring: current,
            u,
            v,
        });
    }
    let count = if points.is_empty() {
        0
    } else {
        current as usize + 1
    };
    if (8..=256).contains(&count) {
        return (out, count);
    }
    let r = rings::recover_rings(points);
    (crop(points, &r.ring, calib, width, height, p), r.count)
}
