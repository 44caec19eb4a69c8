//! Camera projection: `P2 · R0_rect · Tr_velo_to_cam` and the homogeneous divide (the view crop
//! projects every point with it, and each cluster keeps the image box of its points), and the
//! context margin an ROI gets around a cluster's box.

use crate::api::{Box2, Box3d};

crate::params! {
    /// How much context a region gets around a cluster's box. The projected box is shorter
    /// than the object (beams miss roofs and heads), so more margin goes on top.
    pub struct RoiParams {
        /// Fixed margin on every side, pixels.
        pub margin_px: f32 = 8.0,
        /// Margin on the sides and below, as a share of the box's width or height.
        pub margin_ratio: f32 = 0.15,
        /// Margin on top, as a share of the box's height.
        pub top_margin_ratio: f32 = 0.4,
    }
}

/// Projects a Velodyne point into the image: `Some((u, v, depth))` when it lies in front of the
/// camera.
pub fn project(rows: &[[f32; 4]; 3], p: [f32; 3]) -> Option<(f32, f32, f32)> {
    let h = |r: &[f32; 4]| r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + r[3];
    let d = h(&rows[2]);
    (d > 1e-3).then(|| (h(&rows[0]) / d, h(&rows[1]) / d, d))
}

/// The image box of a 3D box's eight corners; `None` when one lies behind the camera.
pub fn image_box_of(rows: &[[f32; 4]; 3], b: &Box3d) -> Option<Box2> {
    let h = b.size[2];
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for [x, y] in b.footprint() {
        for z in [b.center[2] - h / 2.0, b.center[2] + h / 2.0] {
            let (u, v, _) = project(rows, [x, y, z])?;
            lo = [lo[0].min(u), lo[1].min(v)];
            hi = [hi[0].max(u), hi[1].max(v)];
        }
    }
    Some(Box2::new(lo[0], lo[1], hi[0], hi[1]))
}

/// The box with its context margin, clipped to the image.
pub fn with_margin(b: &Box2, p: &RoiParams, width: u32, height: u32) -> Box2 {
    let (w, h) = (b.width(), b.height());
    let mx = p.margin_px + p.margin_ratio * w;
    let my = p.margin_px + p.margin_ratio * h;
    let top = p.margin_px + p.top_margin_ratio * h;
    b.expand(mx, top, mx, my).clip(width, height)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::Calib;

    #[test]
    fn projection_matches_the_camera_model() {
        // A pure pinhole: camera frame = Velodyne frame rotated so that x_velo is forward.
        let p2 = nalgebra::Matrix3x4::new(
            700.0, 0.0, 600.0, 0.0, 0.0, 700.0, 180.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        );
        let tr =
            nalgebra::Matrix3x4::new(0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0);
        let c = Calib::from_matrices(p2, nalgebra::Matrix3::identity(), tr).unwrap();
        let rows = c.image_rows();
        // 10 m ahead, 1 m left, 0.5 m up: u = 600 - 700*1/10, v = 180 - 700*0.5/10.
        let (u, v, d) = project(&rows, [10.0, 1.0, 0.5]).unwrap();
        assert!((u - 530.0).abs() < 1e-3 && (v - 145.0).abs() < 1e-3 && (d - 10.0).abs() < 1e-4);
        assert!(project(&rows, [-5.0, 0.0, 0.0]).is_none());
        // 8 px + 15% of 100 on the sides and below, 8 px + 40% on top.
        let m = with_margin(
            &Box2::new(100.0, 100.0, 200.0, 200.0),
            &RoiParams::default(),
            1242,
            375,
        );
        assert_eq!(m, Box2::new(77.0, 52.0, 223.0, 223.0));
    }
}
