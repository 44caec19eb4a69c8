//! Far road users the LiDAR sees too thinly to cluster (a car 60 m away leaves a handful of
//! returns, often in the ground band): a detection the gate refuses is kept, with the camera's
//! score, when the geometry the LiDAR does see agrees with it. Its box height gives the depth
//! of an object of the class's typical height; the ray through its bottom meets the LiDAR's
//! ground model at a depth of its own; the two must agree, and most returns inside the box
//! must not lie in front of it (then the box is on a nearer thing).

use super::{Candidate, FuseInput, FuseParams};
use crate::frame::Calib;
use crate::geom::Box2;
use crate::segment::Segmentation;

/// How far out the foot ray is followed (metres): past it the ground model is a guess.
const FOOT_SEARCH_MAX_M: f32 = 150.0;
/// Step of the foot search, as a share of the depth (1%: well inside the agreement band).
const FOOT_SEARCH_STEP: f32 = 0.01;

/// Whether a detection the gate refused is a far road user the camera alone sees.
pub(super) fn seen_by_camera_alone(d: &Candidate, input: &FuseInput, p: &FuseParams) -> bool {
    let Some(typical) = p.typical_height(d.class) else {
        return false;
    };
    let b = &d.bbox;
    if input.cut_vertically(b) || b.height() < 1.0 {
        return false;
    }
    let focal = input.calib.p2[(1, 1)] as f32;
    let depth = focal * typical / b.height();
    if depth < p.far_min_depth_m {
        return false;
    }
    let Some(foot) = foot_depth(input.seg, input.calib, 0.5 * (b.x1 + b.x2), b.y2) else {
        return false;
    };
    let ratio = depth / foot;
    if ratio > p.far_depth_ratio || ratio * p.far_depth_ratio < 1.0 {
        return false;
    }
    let (inside, nearer) = returns_nearer(b, depth / p.far_depth_ratio, input.seg, input.calib);
    nearer as f32 <= p.far_occluded_share * inside as f32
}

/// The view points inside the box, and how many of them are not ground and lie nearer than
/// `depth` (camera z, metres).
pub fn returns_nearer(b: &Box2, depth: f32, seg: &Segmentation, calib: &Calib) -> (usize, usize) {
    let (mut inside, mut nearer) = (0usize, 0usize);
    for vp in seg.view.iter().filter(|vp| b.contains(vp.u, vp.v, 0.0)) {
        inside += 1;
        if !vp.ground && calib.velo_to_cam([vp.x, vp.y, vp.z])[2] < depth {
            nearer += 1;
        }
    }
    (inside, nearer)
}

/// Camera depth at which the ray through pixel (u, v) first reaches the ground model; `None`
/// above the horizon or past `FOOT_SEARCH_MAX_M`.
pub fn foot_depth(seg: &Segmentation, calib: &Calib, u: f32, v: f32) -> Option<f32> {
    let p2 = &calib.p2;
    let (f, cx, cy) = (p2[(0, 0)] as f32, p2[(0, 2)] as f32, p2[(1, 2)] as f32);
    let fy = p2[(1, 1)] as f32;
    // The pixel's ray in the rectified camera frame is a + z b (z the depth); in the Velodyne
    // frame it is a line too.
    let a = [-(p2[(0, 3)] as f32) / f, -(p2[(1, 3)] as f32) / fy, 0.0];
    let ab = [a[0] + (u - cx) / f, a[1] + (v - cy) / fy, 1.0];
    let (o, e) = (calib.cam_to_velo(a), calib.cam_to_velo(ab));
    let dir = [e[0] - o[0], e[1] - o[1], e[2] - o[2]];
    let ground = &seg.ground_model;
    let mut z = 1.0f32;
    while z < FOOT_SEARCH_MAX_M {
        let q = [o[0] + z * dir[0], o[1] + z * dir[1], o[2] + z * dir[2]];
        if q[2] <= ground.height_at(q[0], q[1]) {
            return Some(z);
        }
        z *= 1.0 + FOOT_SEARCH_STEP;
    }
    None
}
