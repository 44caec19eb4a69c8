//! A labelled frame read back, and its boxes in the drive's first frame's axes.

use super::super::{Job, OutDir};
use super::TrackOptions;
use crate::api::{Class, DetectResult, Object};
use crate::error::{Error, Result};
use crate::frame::{Calib, PointCloud};
use crate::track::ego::{self, Pose2};
use crate::track::geometry::Box3;

/// One frame as the pass reads it back.
pub(super) struct FrameIn {
    pub result: DetectResult,
    pub calib: Calib,
    pub pose: Pose2,
}

/// A point in the frame's camera axes, in the drive's first frame's camera axes.
pub(super) fn to_world(f: &FrameIn, p: [f32; 3]) -> [f32; 3] {
    let v = f.calib.cam_to_velo(p);
    let [x, y] = f.pose.apply([v[0] as f64, v[1] as f64]);
    f.calib.velo_to_cam([x as f32, y as f32, v[2]])
}

/// KITTI rotation_y of a Velodyne-frame direction.
fn ry_of(calib: &Calib, d: [f64; 2]) -> f64 {
    let c = calib.velo_dir_to_cam([d[0] as f32, d[1] as f32, 0.0]);
    -(c[2] as f64).atan2(c[0] as f64)
}

/// An object's 3D box in the drive's first frame's camera axes.
pub(super) fn world_box(f: &FrameIn, o: &Object) -> Option<Box3> {
    let b = o.box_3d.as_ref()?;
    let [x, y, z] = to_world(f, b.location_cam);
    let d = f.pose.turn([b.yaw.cos() as f64, b.yaw.sin() as f64]);
    Some(Box3 {
        x: x as f64,
        y: y as f64,
        z: z as f64,
        h: b.size[2] as f64,
        w: b.size[1] as f64,
        l: b.size[0] as f64,
        ry: ry_of(&f.calib, d),
    })
}

/// Reads back a labelled frame: its JSON result, its scan's structure points (those not on
/// a road user by its point labels) and its calibration.
pub(super) fn read_frame(
    out: &OutDir,
    job: &Job,
    o: &TrackOptions,
) -> Result<(DetectResult, Calib, Vec<[f64; 2]>)> {
    let read = |p: std::path::PathBuf| {
        std::fs::read(&p).map_err(|e| Error::io(p.display().to_string(), e))
    };
    let json = read(out.json_path(job))?;
    let result: DetectResult = serde_json::from_slice(&json)
        .map_err(|e| Error::setup_from(format!("reading {}", out.json_path(job).display()), e))?;
    let labels = read(out.points_path(job))?;
    // The scan and the calibration only: the image is not needed here.
    let points =
        crate::frame::read_bounded(&job.frame.points, o.limits.max_scan_file_bytes(), "points")?;
    let calib_text = job.frame.calib_text()?;
    let cloud = PointCloud::from_kitti_bin(&points, o.limits.max_points)?;
    let calib = Calib::parse(&calib_text)?;
    let road_user = |i: usize| labels.get(i).is_some_and(|&l| l >= Class::Obstacle.id());
    Ok((
        result,
        calib,
        ego::structure(&cloud.points, road_user, &o.ego),
    ))
}
