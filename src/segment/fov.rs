//! Field-of-view crop: keep the returns in front of the camera that project into the image.

use super::rings::{self, diamond_angle, RingTracker};
use super::{fast_atan2, Params, ViewPoint};
use crate::frame::Calib;

/// Nearest camera depth a point may have (the homogeneous divide blows up near zero).
const MIN_DEPTH_M: f32 = 0.5;

/// The per-point view test: in front, in range, inside the image after the homogeneous divide.
struct Projector {
    m: [[f32; 4]; 3],
    w: f32,
    h: f32,
    rmin2: f32,
    rmax2: f32,
}

impl Projector {
    fn new(calib: &Calib, width: u32, height: u32, p: &Params) -> Projector {
        Projector {
            m: calib.image_rows(),
            w: width as f32,
            h: height as f32,
            rmin2: p.min_range_m * p.min_range_m,
            rmax2: p.max_range_m * p.max_range_m,
        }
    }

    #[inline]
    fn view_point(&self, i: usize, pt: &[f32; 4], ring: u16) -> Option<ViewPoint> {
        let [x, y, z, _] = *pt;
        // Behind the sensor: never in view of a forward camera; skips half the scan cheaply.
        if x <= 0.0 {
            return None;
        }
        let r2 = x * x + y * y;
        if r2 < self.rmin2 || r2 > self.rmax2 {
            return None;
        }
        let m = &self.m;
        let d = m[2][0] * x + m[2][1] * y + m[2][2] * z + m[2][3];
        if d < MIN_DEPTH_M {
            return None;
        }
        let u = (m[0][0] * x + m[0][1] * y + m[0][2] * z + m[0][3]) / d;
        let v = (m[1][0] * x + m[1][1] * y + m[1][2] * z + m[1][3]) / d;
        if !(u >= 0.0 && u < self.w && v >= 0.0 && v < self.h) {
            return None;
        }
        Some(ViewPoint {
            idx: i as u32,
            x,
            y,
            z,
            range: r2.sqrt(),
            azimuth: fast_atan2(y, x),
            ring,
            u,
            v,
        })
    }
}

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
    let proj = Projector::new(calib, width, height, p);
    points
        .iter()
        .enumerate()
        .filter_map(|(i, pt)| proj.view_point(i, pt, ring[i]))
        .collect()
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
    let proj = Projector::new(calib, width, height, p);
    let mut out = Vec::with_capacity(points.len() / 4);
    let mut tracker = RingTracker::default();
    for (i, pt) in points.iter().enumerate() {
        let (x, y) = (pt[0], pt[1]);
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
        let ring = tracker.step(i, a);
        if let Some(vp) = proj.view_point(i, pt, ring) {
            out.push(vp);
        }
    }
    let current = tracker.current();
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
