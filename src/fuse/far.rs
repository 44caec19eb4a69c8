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

#[cfg(test)]
mod tests {
    use crate::api::{Box2, Class, Object, Source};
    use crate::class::CocoClass;
    use crate::fuse::fixtures::{face_box, fuse_scene_with, one, person_at};
    use crate::fuse::FuseParams;
    use crate::segment::synthetic::SceneBox;

    /// A car box as the camera would see a 1.53 m car (the typical height) whose bottom is
    /// `foot_m` ahead on the flat ground 1.73 m under `camera()`, were it `depth_m` away by its
    /// height: top at 187 + 700 (1.73 - 1.53) / depth, bottom at 187 + 700 1.73 / foot.
    fn far_car_box(depth_m: f32, foot_m: f32) -> Box2 {
        let bottom = 187.0 + 700.0 * 1.73 / foot_m;
        Box2::new(800.0, bottom - 700.0 * 1.53 / depth_m, 840.0, bottom)
    }

    /// Gated, a person at 12 m (its cluster), the `background` boxes, and a car detection at
    /// 0.6 in `car_box`, clear of the cluster: the car objects that come out.
    fn far_cars(car_box: Box2, background: &[SceneBox], far_camera: bool) -> Vec<Object> {
        let p = FuseParams {
            far_camera,
            ..FuseParams::default()
        };
        let b = person_at(12.0, 1.75);
        let objects = fuse_scene_with(b, background, true, 0.3, &p, |_| {
            let mut d = one(CocoClass::PERSON, face_box(b), 0.9);
            d.extend(one(CocoClass::CAR, car_box, 0.6));
            d
        });
        assert!(objects.iter().any(|o| o.class_id == Class::Pedestrian));
        objects
            .into_iter()
            .filter(|o| o.class_id == Class::Car)
            .collect()
    }

    #[test]
    fn a_far_car_on_the_ground_passes_without_a_cluster() {
        // 60 m by its height and by its foot: the rays in its box reach the ground and the
        // buildings at 75 m, nothing nearer.
        let cars = far_cars(far_car_box(60.0, 60.0), &[], true);
        assert_eq!(cars.len(), 1, "{cars:?}");
        assert_eq!(cars[0].source, Source::Camera);
        assert_eq!(cars[0].score, Some(0.6));
        assert_eq!(cars[0].num_points, 0);
        // Off, the gate refuses it.
        assert!(far_cars(far_car_box(60.0, 60.0), &[], false).is_empty());
    }

    #[test]
    fn a_far_car_box_off_the_ground_or_near_is_refused() {
        // Its bottom row meets the ground at 30 m: half the depth its height says.
        assert!(far_cars(far_car_box(60.0, 30.0), &[], true).is_empty());
        // Its bottom is above the horizon: no ground under it.
        let floating = Box2::new(800.0, 160.0, 840.0, 178.0);
        assert!(far_cars(floating, &[], true).is_empty());
        // 30 m by height and foot: a car that near leaves a cluster, and there is none.
        assert!(far_cars(far_car_box(30.0, 30.0), &[], true).is_empty());
        // Behind a sign 15 m away, 1.4-2.6 m above the road (background: it floats), over the
        // box's columns u 800-840 (y -3.8 to -4.7 m) and its rows above v 202: most of the
        // returns in the box are the sign's.
        let sign = SceneBox {
            cx: 15.0,
            cy: -4.27,
            l: 0.3,
            w: 1.6,
            h: 1.2,
            bottom: -0.33,
        };
        assert!(far_cars(far_car_box(60.0, 60.0), &[sign], true).is_empty());
        // The same sign beside the box's columns leaves the car.
        let aside = SceneBox { cy: -2.0, ..sign };
        assert_eq!(far_cars(far_car_box(60.0, 60.0), &[aside], true).len(), 1);
    }
}
