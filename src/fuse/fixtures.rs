//! Scenes the fusion tests share: synthetic scans ray-cast from known boxes, fused with the
//! detections a test gives for the cluster segmentation keeps.

use super::{fuse, Found, FuseInput, FuseParams};
use crate::api::{Box2, Class, ImageSize, Object, Source};
use crate::class::CocoClass;
use crate::detect::RawDetection;
use crate::segment::synthetic::{camera, flat, scan, SceneBox};
use crate::segment::{segment, Params, Segmentation};

/// A fused object of `class` on `b`'s 3D box, with the image box `box_2d`: what the fusion
/// stages after matching work on.
pub fn fused(b: &SceneBox, class: Class, box_2d: Box2) -> Found {
    Found {
        class: class.name(),
        class_id: class,
        score: Some(0.9),
        camera_score: Some(0.9),
        source: Source::Fused,
        box_2d,
        clusters: vec![],
        num_points: 100,
        box_3d: Some(b.box3d()),
        distance_m: Some(b.cx - b.l / 2.0),
        class_evidence: Default::default(),
    }
}

/// One box of the scene, ray-cast; the detections `dets` gives for its cluster's image
/// box; the fused objects.
pub fn fuse_one(b: SceneBox, dets: impl FnOnce(Box2) -> Vec<RawDetection>) -> Vec<Object> {
    fuse_scene(b, false, 0.3, dets)
}

/// `fuse_one`, gated (and so verified) or not, at a score threshold.
pub fn fuse_scene(
    b: SceneBox,
    gate: bool,
    score_threshold: f32,
    dets: impl FnOnce(Box2) -> Vec<RawDetection>,
) -> Vec<Object> {
    let p = FuseParams {
        verify: true,
        ..FuseParams::default()
    };
    fuse_scene_with(b, &[], gate, score_threshold, &p, dets)
}

/// `fuse_scene` on a scan whose every return has this reflectance, but for the first
/// return in view, which has `first` when given.
pub fn fuse_scene_reflecting(
    b: SceneBox,
    reflectance: f32,
    first: Option<f32>,
    dets: impl FnOnce(Box2) -> Vec<RawDetection>,
) -> Vec<Object> {
    fuse_scene_reflecting_by(b, |_| reflectance, first, dets)
}

/// `fuse_scene_reflecting` with each return's reflectance from `reflectance(point)`.
pub fn fuse_scene_reflecting_by(
    b: SceneBox,
    reflectance: impl Fn(&[f32; 4]) -> f32,
    first: Option<f32>,
    dets: impl FnOnce(Box2) -> Vec<RawDetection>,
) -> Vec<Object> {
    let p = FuseParams {
        verify: true,
        ..FuseParams::default()
    };
    let mut pts = scan(flat, &[b], 2000);
    pts.iter_mut().for_each(|q| q[3] = reflectance(q));
    if let Some(r) = first {
        // A return on the road 10 m or more ahead is in view (the image shows the road from
        // 6.5 m on).
        let ahead = pts
            .iter_mut()
            .find(|q| q[0] > 10.0 && q[1].abs() < 1.0)
            .unwrap();
        ahead[3] = r;
    }
    fuse_points(&pts, true, 0.05, &p, dets)
}

/// `fuse_scene` with parameters, and `background` boxes in the scan that segmentation
/// removes (too tall to be a cluster).
pub fn fuse_scene_with(
    b: SceneBox,
    background: &[SceneBox],
    gate: bool,
    score_threshold: f32,
    p: &FuseParams,
    dets: impl FnOnce(Box2) -> Vec<RawDetection>,
) -> Vec<Object> {
    let mut boxes = vec![b];
    boxes.extend_from_slice(background);
    fuse_points(&scan(flat, &boxes, 2000), gate, score_threshold, p, dets)
}

/// Fusion of `dets` on the one cluster segmentation keeps from the scan `pts`.
pub fn fuse_points(
    pts: &[[f32; 4]],
    gate: bool,
    score_threshold: f32,
    p: &FuseParams,
    dets: impl FnOnce(Box2) -> Vec<RawDetection>,
) -> Vec<Object> {
    fuse_segmented(pts, gate, score_threshold, p, |seg| {
        assert_eq!(seg.clusters.len(), 1, "one cluster for the box");
        dets(seg.clusters[0].image_box)
    })
}

/// Fusion of the detections `dets` makes from the segmentation of the scan `pts`.
pub fn fuse_segmented(
    pts: &[[f32; 4]],
    gate: bool,
    score_threshold: f32,
    p: &FuseParams,
    dets: impl FnOnce(&Segmentation) -> Vec<RawDetection>,
) -> Vec<Object> {
    let calib = camera();
    let seg = segment(pts, &calib, 1242, 375, &Params::default());
    let detections = dets(&seg);
    let input = FuseInput {
        detections: &detections,
        seg: &seg,
        calib: &calib,
        scan: pts,
        gate,
        score_threshold,
        image: ImageSize {
            width: 1242,
            height: 375,
        },
        min_points: 5,
    };
    fuse(&input, p).objects
}

/// The image box of a scene box's near face, by hand: `camera()` is a pinhole at the
/// LiDAR with fx = fy = 700 and centre (621, 187), u = 621 - 700 y / x, v = 187 - 700 z / x.
pub fn face_box(b: SceneBox) -> Box2 {
    let x = b.cx - b.l / 2.0;
    let u = |y: f32| 621.0 - 700.0 * y / x;
    let v = |z: f32| 187.0 - 700.0 * z / x;
    Box2::new(
        u(b.cy + b.w / 2.0),
        v(b.bottom + b.h),
        u(b.cy - b.w / 2.0),
        v(b.bottom),
    )
}

pub fn person_at(cx: f32, h: f32) -> SceneBox {
    SceneBox {
        cx,
        cy: 0.5,
        l: 0.6,
        w: 0.6,
        h,
        bottom: -1.73,
    }
}

pub fn one(coco: CocoClass, bbox: Box2, score: f32) -> Vec<RawDetection> {
    vec![RawDetection { bbox, score, coco }]
}

/// Log-odds by hand: logit(0.2) = ln 0.25.
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}
