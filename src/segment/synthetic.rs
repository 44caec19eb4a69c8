//! Synthetic HDL-64E scans of known scenes, ray-cast exactly: sloped and curbed ground, boxes
//! at known places. The segmentation tests assert on them.

use crate::api::Box3d;
use crate::frame::Calib;
use crate::geom::Box2;

/// An axis-aligned box on the ground: centre (x, y), size (l along x, w along y, h), and
/// the z of its bottom.
#[derive(Debug, Clone, Copy)]
pub struct SceneBox {
    pub cx: f32,
    pub cy: f32,
    pub l: f32,
    pub w: f32,
    pub h: f32,
    pub bottom: f32,
}

impl SceneBox {
    /// The box as fusion would fit it: heading along x.
    pub fn box3d(&self) -> Box3d {
        Box3d {
            center: [self.cx, self.cy, self.bottom + self.h / 2.0],
            size: [self.l, self.w, self.h],
            yaw: 0.0,
            location_cam: [0.0; 3],
            rotation_y: 0.0,
            heading_ambiguous: false,
            facing_known: false,
            facing_evidence: Default::default(),
        }
    }

    /// The image box of its corners in `camera()`, worked from the pinhole:
    /// u = 621 - 700 y / x, v = 187 - 700 z / x.
    pub fn image_box(&self) -> Box2 {
        let (mut u, mut v) = ([f32::MAX, f32::MIN], [f32::MAX, f32::MIN]);
        for x in [self.cx - self.l / 2.0, self.cx + self.l / 2.0] {
            for y in [self.cy - self.w / 2.0, self.cy + self.w / 2.0] {
                for z in [self.bottom, self.bottom + self.h] {
                    let (pu, pv) = (621.0 - 700.0 * y / x, 187.0 - 700.0 * z / x);
                    u = [u[0].min(pu), u[1].max(pu)];
                    v = [v[0].min(pv), v[1].max(pv)];
                }
            }
        }
        Box2::new(u[0], v[0], u[1], v[1])
    }
}

/// Ground height as a function of (x, y).
pub type GroundFn = fn(f32, f32) -> f32;

/// Level ground at KITTI's mounting height below the sensor.
pub fn flat(_: f32, _: f32) -> f32 {
    -1.73
}

/// A car 4 m long along x and as wide as the prior (1.6 m), 13-17 m ahead and 3.2-4.8 m to
/// the right (bearings 10.7-20.3 deg): its back and its left side are seen.
pub const CAR: SceneBox = SceneBox {
    cx: 15.0,
    cy: -4.0,
    l: 4.0,
    w: 1.6,
    h: 1.5,
    bottom: -1.73,
};

/// 64 lasers from +2 deg to -24.8 deg, KITTI's sweep order (top laser first, each from just
/// left of straight ahead counter-clockwise), `firings` a turn, returns within 80 m.
pub fn scan(ground: GroundFn, boxes: &[SceneBox], firings: usize) -> Vec<[f32; 4]> {
    let mut pts = Vec::new();
    for ring in 0..64 {
        let el = (2.0 - ring as f32 * (26.8 / 63.0)).to_radians();
        for k in 0..firings {
            let az = (0.05 + k as f32 * 360.0 / firings as f32).to_radians();
            let d = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
            if let Some(t) = cast(d, ground, boxes) {
                pts.push([d[0] * t, d[1] * t, d[2] * t, 0.5]);
            }
        }
    }
    pts
}

fn cast(d: [f32; 3], ground: GroundFn, boxes: &[SceneBox]) -> Option<f32> {
    let mut best = f32::INFINITY;
    for b in boxes {
        let lo = [b.cx - b.l / 2.0, b.cy - b.w / 2.0, b.bottom];
        let hi = [b.cx + b.l / 2.0, b.cy + b.w / 2.0, b.bottom + b.h];
        let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
        for k in 0..3 {
            if d[k].abs() < 1e-9 {
                if 0.0 < lo[k] || 0.0 > hi[k] {
                    t0 = f32::INFINITY;
                }
                continue;
            }
            let (a, c) = (lo[k] / d[k], hi[k] / d[k]);
            t0 = t0.max(a.min(c));
            t1 = t1.min(a.max(c));
        }
        if t0 <= t1 && t0 > 0.0 {
            best = best.min(t0);
        }
    }
    // Ground: march along the ray, then refine (the ground is any height field).
    if d[2] < 0.0 {
        let mut t = 0.5f32;
        while t < 80.0 && t < best {
            let p = [d[0] * t, d[1] * t, d[2] * t];
            if p[2] <= ground(p[0], p[1]) {
                let (mut a, mut b) = (t - 0.1, t);
                for _ in 0..30 {
                    let m = (a + b) / 2.0;
                    if d[2] * m <= ground(d[0] * m, d[1] * m) {
                        b = m;
                    } else {
                        a = m;
                    }
                }
                best = best.min(b);
                break;
            }
            t += 0.1;
        }
    }
    // Buildings all around at 75 m, so that every laser returns something (as in a street;
    // a laser that never returns cannot be counted from the scan order).
    let horiz = (d[0] * d[0] + d[1] * d[1]).sqrt();
    if horiz > 1e-6 {
        best = best.min(75.0 / horiz);
    }
    (best < 80.0).then_some(best)
}

/// A pinhole camera at the LiDAR looking along +x: 1242 x 375, fx = fy = 700.
pub fn camera() -> Calib {
    let p2 = nalgebra::Matrix3x4::new(
        700.0, 0.0, 621.0, 0.0, 0.0, 700.0, 187.0, 0.0, 0.0, 0.0, 1.0, 0.0,
    );
    let tr = nalgebra::Matrix3x4::new(0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0);
    Calib::from_matrices(p2, nalgebra::Matrix3::identity(), tr).unwrap()
}
