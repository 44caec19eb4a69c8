//! Field-of-view crop: keep the returns in front of the camera that project into the image.

use super::rings::{self, RingTracker};
use super::{fast_atan2, CloudIdx, Params, ViewPoint};
use crate::frame::Calib;

/// Nearest camera depth a point may have (the homogeneous divide blows up near zero).
const MIN_DEPTH_M: f32 = 0.5;

/// The per-point view test: in front, in range, inside the image after the homogeneous divide.
struct Projector {
    m: [[f32; 4]; 3],
    w: f32,
    h: f32,
    /// The largest f32 below `w` and `h`.
    w_below: f32,
    h_below: f32,
    rmin2: f32,
    rmax2: f32,
}

impl Projector {
    fn new(calib: &Calib, width: u32, height: u32, p: &Params) -> Projector {
        Projector {
            m: calib.image_rows(),
            w: width as f32,
            h: height as f32,
            w_below: f32::from_bits((width as f32).to_bits().saturating_sub(1)),
            h_below: f32::from_bits((height as f32).to_bits().saturating_sub(1)),
            rmin2: p.min_range_m * p.min_range_m,
            rmax2: p.max_range_m * p.max_range_m,
        }
    }

    /// In front, in range, inside the image: every test is evaluated (no short circuit) so
    /// that a block of returns is tested without branches, in SIMD lanes.
    #[inline]
    fn in_view(&self, x: f32, y: f32, z: f32) -> bool {
        let m = &self.m;
        let r2 = x * x + y * y;
        let d = m[2][0] * x + m[2][1] * y + m[2][2] * z + m[2][3];
        // u = nu / d in [0, w) is nu in [0, w d) once d > 0: no division for the returns
        // that miss (most of those in front of the sensor).
        let nu = m[0][0] * x + m[0][1] * y + m[0][2] * z + m[0][3];
        let nv = m[1][0] * x + m[1][1] * y + m[1][2] * z + m[1][3];
        // Behind the sensor (x <= 0) is never in view of a forward camera.
        (x > 0.0)
            & (r2 >= self.rmin2)
            & (r2 <= self.rmax2)
            & (d >= MIN_DEPTH_M)
            & (nu >= 0.0)
            & (nu < self.w * d)
            & (nv >= 0.0)
            & (nv < self.h * d)
    }

    /// Range, azimuth and pixel of a return that passed `in_view`: the one copy of this
    /// arithmetic, for the one-at-a-time path and the group's lanes alike.
    #[inline(always)]
    fn place(&self, x: f32, y: f32, z: f32) -> (f32, f32, f32, f32) {
        let m = &self.m;
        let inv = 1.0 / (m[2][0] * x + m[2][1] * y + m[2][2] * z + m[2][3]);
        let nu = m[0][0] * x + m[0][1] * y + m[0][2] * z + m[0][3];
        let nv = m[1][0] * x + m[1][1] * y + m[1][2] * z + m[1][3];
        // Rounding of the product may land exactly on the far edge: keep u < w, v < h.
        (
            (x * x + y * y).sqrt(),
            fast_atan2(y, x),
            (nu * inv).min(self.w_below),
            (nv * inv).min(self.h_below),
        )
    }

    /// The view point of a return that passed `in_view`, at `place`'s range, azimuth and pixel.
    #[inline]
    fn view_point(
        &self,
        i: usize,
        pt: &[f32; 4],
        ring: u16,
        (range, azimuth, u, v): (f32, f32, f32, f32),
    ) -> ViewPoint {
        ViewPoint {
            idx: CloudIdx(i as u32),
            x: pt[0],
            y: pt[1],
            z: pt[2],
            range,
            azimuth,
            ring,
            ground: false,
            u,
            v,
            reflectance: pt[3],
        }
    }
}

/// `place` for a whole group, laid out field by field so the lanes vectorise (an array of
/// `place`'s tuples does not: the crop took 1.6x as long).
struct Lanes {
    range: [f32; LANES],
    azimuth: [f32; LANES],
    u: [f32; LANES],
    v: [f32; LANES],
}

impl Lanes {
    /// Every lane, in view or not: branch-free is cheaper than one at a time for the few in
    /// view.
    #[inline]
    fn of(proj: &Projector, group: &[[f32; 4]; LANES]) -> Lanes {
        let mut l = Lanes {
            range: [0.0; LANES],
            azimuth: [0.0; LANES],
            u: [0.0; LANES],
            v: [0.0; LANES],
        };
        for (k, pt) in group.iter().enumerate() {
            (l.range[k], l.azimuth[k], l.u[k], l.v[k]) = proj.place(pt[0], pt[1], pt[2]);
        }
        l
    }

    fn at(&self, k: usize) -> (f32, f32, f32, f32) {
        (self.range[k], self.azimuth[k], self.u[k], self.v[k])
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
        .filter(|(_, pt)| proj.in_view(pt[0], pt[1], pt[2]))
        .map(|(i, pt)| proj.view_point(i, pt, ring[i], proj.place(pt[0], pt[1], pt[2])))
        .collect()
}

/// Ring recovery and the view crop in one pass over the scan (the scan is ~2 MB: reading it
/// once matters). Rings follow `rings::recover_rings`. The view comes out sorted by ring, then
/// azimuth, which the clustering needs: each ring's sweep enters the view at straight ahead,
/// runs left out of it, and re-enters from the right, so its view returns are two ascending
/// runs: the right-hand one goes first, and `sort_ring` mends the few seam returns out of
/// place. Falls back to the two-pass path (with elevation rings, then sorted) when the scan
/// order does not look like a sweep.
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
    let mut ring_start = 0usize;
    let mut last_ring = 0u16;
    // A ring's sweep crosses the view from straight ahead to the left edge first (azimuth
    // ascending from 0) and from the right edge back to straight ahead last: its left-hand
    // returns wait here and follow the right-hand ones when the ring ends, which puts the
    // ring in azimuth order without a sort.
    let mut left: Vec<ViewPoint> = Vec::with_capacity(512);
    for (g, group) in points.chunks(LANES).enumerate() {
        let Some(seen) = lanes_in_view(group, &proj, &mut tracker) else {
            continue;
        };
        let lanes = <&[[f32; 4]; LANES]>::try_from(group)
            .ok()
            .filter(|_| seen.contains(&true))
            .map(|g| Lanes::of(&proj, g));
        for (k, pt) in group.iter().enumerate() {
            let i = g * LANES + k;
            let ring = tracker.step(i, pt[0], pt[1]);
            if ring != last_ring {
                out.append(&mut left);
                sort_ring(&mut out[ring_start..]);
                ring_start = out.len();
                last_ring = ring;
            }
            if seen[k] {
                let place = match &lanes {
                    Some(l) => l.at(k),
                    None => proj.place(pt[0], pt[1], pt[2]),
                };
                let vp = proj.view_point(i, pt, ring, place);
                if vp.azimuth >= 0.0 {
                    left.push(vp);
                } else {
                    out.push(vp);
                }
            }
        }
    }
    out.append(&mut left);
    sort_ring(&mut out[ring_start..]);
    let count = if points.is_empty() {
        0
    } else {
        tracker.current() as usize + 1
    };
    if (8..=256).contains(&count) {
        return (out, count);
    }
    two_pass(points, calib, width, height, p)
}

/// Returns per group in `crop_with_rings`.
const LANES: usize = 8;

/// Which returns of a group of `LANES` are in view; `None` when the group can be passed over
/// whole (none in view, no ring change in it). The per-return tests run branch-free over a
/// group (the compiler puts them in SIMD lanes), skipping the projection when the whole group
/// is behind the sensor; only a group holding a return in view or a possible ring change is
/// walked one return at a time. A sweep crosses the view and its seam in runs, so most groups
/// are not.
#[inline]
fn lanes_in_view(
    group: &[[f32; 4]],
    proj: &Projector,
    tracker: &mut RingTracker,
) -> Option<[bool; LANES]> {
    let mut seen = [false; LANES];
    if let Ok(group) = <&[[f32; 4]; LANES]>::try_from(group) {
        let (mut x, mut y, mut z) = ([0f32; LANES], [0f32; LANES], [0f32; LANES]);
        for (k, pt) in group.iter().enumerate() {
            (x[k], y[k], z[k]) = (pt[0], pt[1], pt[2]);
        }
        let mut any_seen = false;
        if x.iter().fold(false, |f, &x| f | (x > 0.0)) {
            for k in 0..LANES {
                seen[k] = proj.in_view(x[k], y[k], z[k]);
                any_seen |= seen[k];
            }
        }
        if !any_seen && tracker.pass_quiet(&x, &y) {
            return None;
        }
    } else {
        for (v, pt) in seen.iter_mut().zip(group) {
            *v = proj.in_view(pt[0], pt[1], pt[2]);
        }
    }
    Some(seen)
}

/// Rings by elevation, then the crop, then a sort: for scans not in sweep order.
fn two_pass(
    points: &[[f32; 4]],
    calib: &Calib,
    width: u32,
    height: u32,
    p: &Params,
) -> (Vec<ViewPoint>, usize) {
    let r = rings::recover_rings(points);
    let mut view = crop(points, &r.ring, calib, width, height, p);
    view.sort_by(|a, b| a.ring.cmp(&b.ring).then(a.azimuth.total_cmp(&b.azimuth)));
    (view, r.count)
}

/// Mends the azimuth order of one ring's view returns: a sweep gives them in order but for a
/// few returns at the seam, which an insertion pass moves cheaply. Past a budget of moves (the
/// input is no sweep) a stable sort takes over, so any input costs O(n log n) at worst.
fn sort_ring(ring: &mut [ViewPoint]) {
    let mut budget = 8 * ring.len() + 64;
    for i in 1..ring.len() {
        let mut j = i;
        while j > 0 && ring[j].azimuth < ring[j - 1].azimuth {
            if budget == 0 {
                ring.sort_by(|a, b| a.azimuth.total_cmp(&b.azimuth));
                return;
            }
            budget -= 1;
            ring.swap(j, j - 1);
            j -= 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vp(azimuth: f32) -> ViewPoint {
        ViewPoint {
            azimuth,
            ..ViewPoint::default()
        }
    }

    #[test]
    fn sort_ring_orders_sweeps_and_anything_else() {
        let az = |r: &[ViewPoint]| r.iter().map(|p| p.azimuth).collect::<Vec<_>>();
        // The right-hand run, then the left-hand one, with a seam return at the front.
        let mut ring: Vec<ViewPoint> = [-0.01, -0.7, -0.3, -0.1, 0.0, 0.3, 0.7]
            .into_iter()
            .map(vp)
            .collect();
        sort_ring(&mut ring);
        assert_eq!(az(&ring), [-0.7, -0.3, -0.1, -0.01, 0.0, 0.3, 0.7]);
        let mut ring: Vec<ViewPoint> = [3.0, 1.0, 2.0, 0.5, 0.4, 2.5].into_iter().map(vp).collect();
        sort_ring(&mut ring);
        assert_eq!(az(&ring), [0.4, 0.5, 1.0, 2.0, 2.5, 3.0]);
        // Reversed: far past the insertion budget, the sort finishes it.
        let mut ring: Vec<ViewPoint> = (0..2000).rev().map(|i| vp(i as f32)).collect();
        sort_ring(&mut ring);
        assert!(ring.windows(2).all(|w| w[0].azimuth <= w[1].azimuth));
        sort_ring(&mut []);
    }
}
