//! Camera projection of clusters: each cluster's image box (its points were projected with
//! `P2 · R0_rect · Tr_velo_to_cam` and the homogeneous divide during the view crop).

use crate::segment::Cluster;

/// How much context a region gets around a cluster's box. The projected box is shorter than
/// the object (beams miss roofs and heads), so more margin goes on top.
#[derive(Debug, Clone, PartialEq)]
pub struct RoiParams {
    pub margin_px: f32,
    pub margin_ratio: f32,
    pub top_margin_ratio: f32,
}

impl Default for RoiParams {
    fn default() -> Self {
        RoiParams {
            margin_px: 8.0,
            margin_ratio: 0.15,
            top_margin_ratio: 0.4,
        }
    }
}

/// Projects a Velodyne point into the image: `Some((u, v, depth))` when it lies in front of the
/// camera.
pub fn project(rows: &[[f32; 4]; 3], p: [f32; 3]) -> Option<(f32, f32, f32)> {
    let h = |r: &[f32; 4]| r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + r[3];
    let d = h(&rows[2]);
    (d > 1e-3).then(|| (h(&rows[0]) / d, h(&rows[1]) / d, d))
}

pub fn clip(b: [f32; 4], width: u32, height: u32) -> [f32; 4] {
    let (w, h) = (width as f32, height as f32);
    [
        b[0].clamp(0.0, w),
        b[1].clamp(0.0, h),
        b[2].clamp(0.0, w),
        b[3].clamp(0.0, h),
    ]
}

/// The tight image box of a cluster (its points' projections, one pixel wide each), clipped.
pub fn cluster_box(c: &Cluster, width: u32, height: u32) -> [f32; 4] {
    let b = c.image_box;
    clip([b[0], b[1], b[2] + 1.0, b[3] + 1.0], width, height)
}

/// The box with its context margin, clipped to the image.
pub fn with_margin(b: [f32; 4], p: &RoiParams, width: u32, height: u32) -> [f32; 4] {
    let (w, h) = (b[2] - b[0], b[3] - b[1]);
    let mx = p.margin_px + p.margin_ratio * w;
    let my = p.margin_px + p.margin_ratio * h;
    let top = p.margin_px + p.top_margin_ratio * h;
    clip([b[0] - mx, b[1] - top, b[2] + mx, b[3] + my], width, height)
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
        assert_eq!(
            clip([-5.0, 10.0, 2000.0, 400.0], 1242, 375),
            [0.0, 10.0, 1242.0, 375.0]
        );
        let m = with_margin(
            [100.0, 100.0, 200.0, 200.0],
            &RoiParams::default(),
            1242,
            375,
        );
        assert_eq!(m, [77.0, 52.0, 223.0, 223.0]);
    }
}
