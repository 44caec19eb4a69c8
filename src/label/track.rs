//! `ryolo label --track`: once every frame of a drive is labelled, its objects are tracked over
//! the drive in recording order, in the drive's first frame's axes (the sensor's own motion
//! from its scans, `track::ego`), and the track decides what one frame cannot: the class (a
//! vote weighted by score), the size (the median of its boxes) and, for a moving object, the
//! facing direction (its motion over the ground). Written beside the per-frame outputs, which
//! stay as each frame saw them: `OUT/<drive>/label_02.txt` (KITTI tracking), and
//! `OUT/<drive>/tracked/{label_2,json}/` per frame. Cheap: a resumed run redoes only this.

use super::{Job, OutDir};
use crate::api::{Class, DetectResult, FacingEvidence, Object};
use crate::error::{Error, Result};
use crate::frame::{Calib, Limits, PointCloud};
use crate::track::ego::{self, EgoParams, Pose2};
use crate::track::geometry::{wrap, Box3};
use crate::track::params::ClassTrack;
use crate::track::tracker::{Detection, Tracker};
use crate::track::TrackParams;
use serde::Serialize;
use std::collections::BTreeMap;
use std::f64::consts::PI;

/// What the tracking pass of one drive did, for the summary and the README.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DriveTracks {
    pub frames: usize,
    /// Confirmed tracks, and the objects they hold.
    pub tracks: usize,
    pub tracked_objects: usize,
    /// Objects whose class the track's vote changed ...
    pub classes_changed: usize,
    /// ... whose facing the track's motion set, and of those how many it turned around.
    pub facing_from_motion: usize,
    pub facing_turned: usize,
    /// The sensor's path over the drive (metres) and the registrations' median and worst
    /// root mean square pair distance (metres).
    pub ego_path_m: f64,
    pub ego_rms_median_m: f64,
    pub ego_rms_max_m: f64,
    /// Where the sensor's motion came from: `oxts` (every frame has a GPS/IMU record) or
    /// `scans` (the registration above).
    pub ego_source: &'static str,
    /// With OXTS: how far the scans' registration strays from it.
    pub ego_scan_error: Option<EgoError>,
}

/// The scan registration's error against the OXTS poses over a drive.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct EgoError {
    /// Per frame-to-frame step: the median and worst distance between the two steps' shifts
    /// (metres) and the worst difference of their turns (degrees) ...
    pub step_median_m: f64,
    pub step_max_m: f64,
    pub step_yaw_max_deg: f64,
    /// ... and where the two paths end apart (metres).
    pub end_m: f64,
}

/// The drive's OXTS poses in the first frame's Velodyne axes, when every frame has a record.
fn oxts_poses(jobs: &[Job]) -> Result<Option<Vec<Pose2>>> {
    let Some(refs) = jobs
        .iter()
        .map(|j| j.frame.oxts.as_ref())
        .collect::<Option<Vec<_>>>()
    else {
        return Ok(None);
    };
    let Some(first) = refs.first() else {
        return Ok(None);
    };
    let imu_to_velo = crate::frame::read_imu_to_velo(&first.imu_to_velo)?;
    let records = crate::frame::read_records(&refs)?;
    Ok(Some(crate::frame::velo_poses(&records, &imu_to_velo)))
}

/// How far the scans' poses stray from the OXTS ones, step by step and at the end.
fn scan_error(scans: &[Pose2], oxts: &[Pose2]) -> EgoError {
    let step = |p: &[Pose2], k: usize| p[k - 1].inverse().compose(&p[k]);
    let mut shift: Vec<f64> = Vec::new();
    let mut turn: f64 = 0.0;
    for k in 1..scans.len().min(oxts.len()) {
        let (a, b) = (step(scans, k), step(oxts, k));
        shift.push((a.x - b.x).hypot(a.y - b.y));
        turn = turn.max(wrap(a.yaw - b.yaw).abs().to_degrees());
    }
    shift.sort_by(f64::total_cmp);
    let end = match (scans.last(), oxts.last()) {
        (Some(a), Some(b)) => (a.x - b.x).hypot(a.y - b.y),
        _ => 0.0,
    };
    EgoError {
        step_median_m: shift.get(shift.len() / 2).copied().unwrap_or(0.0),
        step_max_m: shift.last().copied().unwrap_or(0.0),
        step_yaw_max_deg: turn,
        end_m: end,
    }
}

/// The settings of the pass.
#[derive(Debug, Clone)]
pub struct TrackOptions {
    pub params: TrackParams,
    pub ego: EgoParams,
    /// A track faster than this over the ground (m/s) faces the way it moves.
    pub min_speed_mps: f64,
    /// Each tracked object's written velocity is the slope of its track's box centres over
    /// the frames within this many seconds either side (the whole track is known; 0: the
    /// filter's own estimate, which starts at 0 in a track's first frame).
    pub velocity_window_s: f64,
    pub limits: Limits,
    /// Render every Nth frame of the drive after its tracks (ids at the boxes) to
    /// `OUT/<drive>/tracked/render/` (0: none).
    pub render_every: usize,
}

impl Default for TrackOptions {
    fn default() -> Self {
        TrackOptions {
            params: TrackParams::default(),
            ego: EgoParams::default(),
            min_speed_mps: 2.0,
            velocity_window_s: 0.3,
            limits: Limits::default(),
            render_every: 0,
        }
    }
}

/// The trackers' groups: classes a track may move between by its vote.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Debug)]
enum Group {
    Vehicle,
    Person,
}

fn group(c: Class) -> Option<Group> {
    match c {
        Class::Car | Class::Truck => Some(Group::Vehicle),
        Class::Pedestrian | Class::Cyclist => Some(Group::Person),
        _ => None,
    }
}

/// One frame as the pass reads it back.
struct FrameIn {
    result: DetectResult,
    calib: Calib,
    pose: Pose2,
}

/// A point in the frame's camera axes, in the drive's first frame's camera axes.
fn to_world(f: &FrameIn, p: [f32; 3]) -> [f32; 3] {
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
fn world_box(f: &FrameIn, o: &Object) -> Option<Box3> {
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
fn read_frame(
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

/// One object of a track.
#[derive(Clone, Debug)]
struct Member {
    frame: usize,
    object: usize,
    score: f64,
    class: Class,
    /// The track's velocity over the ground (world camera axes): the filter's, until the
    /// whole track is known (`velocities`) ...
    velocity: [f64; 3],
    /// ... and the box's facing (rotation_y in world camera axes) ...
    ry: f64,
    /// ... and its centre (world camera axes).
    at: [f64; 3],
}

/// Frames a track needs before its motion decides its facing.
const MIN_MOVING_FRAMES: usize = 5;

/// Tracks every drive of `jobs` whose frames are all labelled, each on its own; a drive with
/// a frame missing (failed) is not tracked, and says so.
pub fn track_drives(
    out: &OutDir,
    jobs: &[Job],
    o: &TrackOptions,
) -> Vec<(String, Result<DriveTracks>)> {
    let mut drives: BTreeMap<&str, Vec<Job>> = BTreeMap::new();
    for j in jobs {
        drives.entry(j.drive.as_str()).or_default().push(j.clone());
    }
    drives
        .into_iter()
        .map(|(name, mut jobs)| {
            jobs.sort_by_key(|j| j.index);
            let missing = jobs.iter().filter(|j| !out.is_done(j)).count();
            let r = if missing > 0 {
                Err(Error::setup(format!(
                    "drive {name}: {missing} of {} frames are not labelled, so it is not tracked",
                    jobs.len()
                )))
            } else {
                let r = track_drive(out, &jobs, o);
                if let Ok(t) = &r {
                    let json = serde_json::to_vec_pretty(t).unwrap_or_default();
                    let path = out.drive_dir(&jobs[0]).join("tracks.json");
                    if let Err(e) = out.atomic_write(&path, &json) {
                        return (name.to_string(), Err(e));
                    }
                }
                r
            };
            (name.to_string(), r)
        })
        .collect()
}

/// Tracks one drive whose frames (`jobs`, in recording order) are all labelled.
pub fn track_drive(out: &OutDir, jobs: &[Job], o: &TrackOptions) -> Result<DriveTracks> {
    o.params.check()?;
    let mut frames = Vec::with_capacity(jobs.len());
    let mut structure = Vec::with_capacity(jobs.len());
    for job in jobs {
        let (result, calib, pts) = read_frame(out, job, o)?;
        frames.push(FrameIn {
            result,
            calib,
            pose: Pose2::default(),
        });
        structure.push(pts);
    }
    let poses = ego::odometry(&structure, &o.ego);
    let mut report = DriveTracks {
        frames: jobs.len(),
        ..DriveTracks::default()
    };
    let mut rms: Vec<f64> = poses.iter().skip(1).map(|p| p.1.rms_m).collect();
    rms.sort_by(f64::total_cmp);
    report.ego_rms_median_m = rms.get(rms.len() / 2).copied().unwrap_or(0.0);
    report.ego_rms_max_m = rms.last().copied().unwrap_or(0.0);
    let scans: Vec<Pose2> = poses.iter().map(|p| p.0).collect();
    let chosen = match oxts_poses(jobs)? {
        Some(oxts) => {
            report.ego_source = "oxts";
            report.ego_scan_error = Some(scan_error(&scans, &oxts));
            oxts
        }
        None => {
            report.ego_source = "scans";
            scans
        }
    };
    report.ego_path_m = chosen
        .windows(2)
        .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
        .sum();
    for (f, pose) in frames.iter_mut().zip(&chosen) {
        f.pose = *pose;
    }
    let mut tracks = run_trackers(&frames, o);
    let mut ids: BTreeMap<(usize, usize), (u32, [f64; 3])> = BTreeMap::new();
    for (id, members) in &mut tracks {
        report.tracks += 1;
        let vs = velocities(members, o.velocity_window_s, o.params.frame_period_s);
        for (m, v) in members.iter_mut().zip(vs) {
            m.velocity = v;
        }
        decide(&mut frames, members, o, &mut report);
        for m in members.iter() {
            ids.insert((m.frame, m.object), (*id, m.velocity));
        }
    }
    report.tracked_objects = ids.len();
    write_outputs(out, jobs, &mut frames, &ids)?;
    if o.render_every > 0 {
        for (job, f) in jobs.iter().zip(&frames).step_by(o.render_every) {
            render_tracked(out, job, &f.result, o)?;
        }
    }
    Ok(report)
}

/// Every group's tracker over the drive: track id -> its members.
fn run_trackers(frames: &[FrameIn], o: &TrackOptions) -> BTreeMap<u32, Vec<Member>> {
    let mut tracks: BTreeMap<u32, Vec<Member>> = BTreeMap::new();
    let mut next_id = 0u32;
    for g in [Group::Vehicle, Group::Person] {
        let p: ClassTrack = match g {
            Group::Vehicle => o.params.car.clone(),
            Group::Person => o.params.pedestrian.clone(),
        };
        let mut tracker = Tracker::new(p, o.params.frame_period_s);
        // Each frame's detections and the objects they are, kept: a track confirmed later
        // brings its earlier frames' boxes (`backfill`).
        let mut seen: Vec<(Vec<Detection>, Vec<usize>)> = Vec::with_capacity(frames.len());
        for (k, f) in frames.iter().enumerate() {
            let mut dets = Vec::new();
            let mut index = Vec::new();
            for (i, obj) in f.result.objects.iter().enumerate() {
                if group(obj.class_id) != Some(g) {
                    continue;
                }
                let (Some(box3), Some(score)) = (world_box(f, obj), obj.score) else {
                    continue;
                };
                let b = obj.box_2d;
                dets.push(Detection {
                    box3,
                    box2: [b.x1 as f64, b.y1 as f64, b.x2 as f64, b.y2 as f64],
                    score: score as f64,
                });
                index.push(i);
            }
            let written = tracker.step(k as u32, &dets, &mut next_id);
            seen.push((dets, index));
            // Interpolated frames (no detection) have no object of their own to label.
            for (at, t) in written {
                let Some(j) = t.detection else {
                    continue;
                };
                let (dets, index) = &seen[at as usize];
                let object = index[j];
                tracks.entry(t.id).or_default().push(Member {
                    frame: at as usize,
                    object,
                    score: dets[j].score,
                    class: frames[at as usize].result.objects[object].class_id,
                    velocity: t.velocity,
                    ry: dets[j].box3.ry,
                    at: [dets[j].box3.x, dets[j].box3.y, dets[j].box3.z],
                });
            }
        }
    }
    tracks
}

/// Each member's velocity over the ground once the whole track is known: the least-squares
/// slope of the centres in the frames within `window_s` either side (`period_s` apart), or of
/// its own and the nearest other frame's where none is that near; the filter's for a track
/// of one frame or `window_s` 0.
fn velocities(members: &[Member], window_s: f64, period_s: f64) -> Vec<[f64; 3]> {
    let reach = (window_s / period_s).round() as usize;
    if reach == 0 {
        return members.iter().map(|m| m.velocity).collect();
    }
    members
        .iter()
        .map(|m| {
            let mut near: Vec<&Member> = members
                .iter()
                .filter(|n| n.frame.abs_diff(m.frame) <= reach)
                .collect();
            if near.len() < 2 {
                let other = members
                    .iter()
                    .filter(|n| n.frame != m.frame)
                    .min_by_key(|n| n.frame.abs_diff(m.frame));
                near.extend(other);
            }
            let t: Vec<f64> = near.iter().map(|n| n.frame as f64 * period_s).collect();
            let mean_t = t.iter().sum::<f64>() / t.len() as f64;
            let stt: f64 = t.iter().map(|x| (x - mean_t).powi(2)).sum();
            if stt <= 0.0 {
                return m.velocity;
            }
            std::array::from_fn(|k| {
                let mean = near.iter().map(|n| n.at[k]).sum::<f64>() / near.len() as f64;
                near.iter()
                    .zip(&t)
                    .map(|(n, x)| (x - mean_t) * (n.at[k] - mean))
                    .sum::<f64>()
                    / stt
            })
        })
        .collect()
}

/// The track's decisions, written into its objects: the class of the largest summed score,
/// the median size, and one facing for the whole track: the way it moves when it moves
/// faster than `min_speed_mps` (its median speed, `velocities`), else the side
/// its boxes' own cues (the profile) vote for by score, else the side its likelier-direction
/// boxes vote for.
fn decide(frames: &mut [FrameIn], members: &[Member], o: &TrackOptions, r: &mut DriveTracks) {
    let mut votes: BTreeMap<u8, (f64, Class)> = BTreeMap::new();
    for m in members {
        votes.entry(m.class.id()).or_insert((0.0, m.class)).0 += m.score;
    }
    let class = votes
        .values()
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|v| v.1)
        .unwrap_or(Class::Car);
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied()
    };
    let size: Vec<Option<f64>> = (0..3)
        .map(|k| {
            let mut v: Vec<f64> = members
                .iter()
                .filter_map(|m| frames[m.frame].result.objects[m.object].box_3d.as_ref())
                .map(|b| b.size[k] as f64)
                .collect();
            median(&mut v)
        })
        .collect();
    let speed = |m: &Member| m.velocity[0].hypot(m.velocity[2]);
    let moving = members.len() >= MIN_MOVING_FRAMES
        && median(&mut members.iter().map(speed).collect()).unwrap_or(0.0) >= o.min_speed_mps;
    let facing = if moving {
        let (vx, vz) = members.iter().fold((0.0, 0.0), |a, m| {
            (a.0 + m.velocity[0], a.1 + m.velocity[2])
        });
        Some((-vz.atan2(vx), FacingEvidence::Motion))
    } else {
        facing_vote(frames, members)
    };
    for m in members {
        let f = &mut frames[m.frame];
        let obj = &mut f.result.objects[m.object];
        if obj.class_id != class {
            r.classes_changed += 1;
            obj.class_id = class;
            obj.class = class.name().to_string();
        }
        let Some(b) = obj.box_3d.as_mut() else {
            continue;
        };
        for (k, s) in size.iter().enumerate() {
            if let Some(s) = s {
                b.size[k] = *s as f32;
            }
        }
        let Some((want, evidence)) = facing else {
            continue;
        };
        // The track's direction where the frame's own was pi off it.
        if wrap(m.ry - want).abs() > PI / 2.0 {
            r.facing_turned += 1;
            b.rotation_y = wrap(b.rotation_y as f64 + PI) as f32;
            b.yaw = wrap(b.yaw as f64 + PI) as f32;
        }
        if evidence == FacingEvidence::Motion {
            r.facing_from_motion += 1;
        }
        b.facing_known = evidence != FacingEvidence::Prior;
        b.facing_evidence = evidence;
    }
}

/// The facing a still track's boxes vote for (world rotation_y), by score: the boxes whose
/// own cue said it, else all of them.
fn facing_vote(frames: &[FrameIn], members: &[Member]) -> Option<(f64, FacingEvidence)> {
    let reference = members.first()?.ry;
    let known = |m: &Member| {
        frames[m.frame].result.objects[m.object]
            .box_3d
            .as_ref()
            .is_some_and(|b| b.facing_known)
    };
    let any_known = members.iter().any(known);
    let sum: f64 = members
        .iter()
        .filter(|m| !any_known || known(m))
        .map(|m| m.score * (m.ry - reference).cos().signum())
        .sum();
    let evidence = if any_known {
        FacingEvidence::Profile
    } else {
        FacingEvidence::Prior
    };
    Some((
        if sum >= 0.0 {
            reference
        } else {
            wrap(reference + PI)
        },
        evidence,
    ))
}

/// The rendered view of a frame after its tracks, from its files and point labels.
fn render_tracked(out: &OutDir, job: &Job, result: &DetectResult, o: &TrackOptions) -> Result<()> {
    let frame = job.frame.load(&o.limits)?;
    let path = out.points_path(job);
    let bytes = std::fs::read(&path).map_err(|e| Error::io(path.display().to_string(), e))?;
    let labels: Vec<Class> = bytes
        .iter()
        .map(|&b| Class::from_id(b).unwrap_or(Class::None))
        .collect();
    let picture = crate::render::render(&frame, result, &labels);
    out.write_png(&out.tracked_path(job, "render", "png"), job, &picture)
}

/// `label_02.txt` and the tracked per-frame files.
fn write_outputs(
    out: &OutDir,
    jobs: &[Job],
    frames: &mut [FrameIn],
    ids: &BTreeMap<(usize, usize), (u32, [f64; 3])>,
) -> Result<()> {
    let mut lines = String::new();
    for (k, (job, f)) in jobs.iter().zip(frames.iter_mut()).enumerate() {
        for (i, obj) in f.result.objects.iter_mut().enumerate() {
            let Some(&(id, v)) = ids.get(&(k, i)) else {
                continue;
            };
            obj.track_id = Some(id);
            // The velocity in this frame's camera axes.
            let w = f
                .calib
                .cam_dir_to_velo([v[0] as f32, v[1] as f32, v[2] as f32]);
            let d = f.pose.inverse().turn([w[0] as f64, w[1] as f64]);
            let c = f.calib.velo_dir_to_cam([d[0] as f32, d[1] as f32, 0.0]);
            obj.velocity = Some(c);
        }
        lines.push_str(&super::kitti::tracking_lines(job.index, &f.result));
        let json = serde_json::to_vec(&f.result)
            .map_err(|e| Error::setup_from(format!("serialising {}", job.key()), e))?;
        out.atomic_write(
            &out.tracked_path(job, "label_2", "txt"),
            super::kitti_lines(&f.result).as_bytes(),
        )?;
        out.atomic_write(&out.tracked_path(job, "json", "json"), &json)?;
    }
    if let Some(job) = jobs.first() {
        out.atomic_write(&out.drive_dir(job).join("label_02.txt"), lines.as_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn member(frame: usize, x: f64) -> Member {
        Member {
            frame,
            object: 0,
            score: 1.0,
            class: Class::Car,
            // What the filter gives a track's first frame.
            velocity: [0.0; 3],
            ry: 0.0,
            at: [x, 1.6, 10.0],
        }
    }

    #[test]
    fn a_tracks_velocity_is_its_centres_slope_from_its_first_frame() {
        // 2 m/s along x, 0.1 s apart: every frame, the first included, moves at 2 m/s.
        let steady: Vec<Member> = (0..5).map(|k| member(k, 0.2 * k as f64)).collect();
        for v in velocities(&steady, 0.3, 0.1) {
            assert!((v[0] - 2.0).abs() < 1e-9 && v[1].abs() < 1e-9 && v[2].abs() < 1e-9);
        }
        // Frame 2's box 0.1 m ahead of its place: frame 0's window (frames 0-3) by hand:
        // sum (t - 0.15)(x - 0.325) / sum (t - 0.15)^2 = 0.105 / 0.05 = 2.1 m/s.
        let mut jolted = steady.clone();
        jolted[2].at[0] = 0.5;
        let v = velocities(&jolted, 0.3, 0.1);
        assert!((v[0][0] - 2.1).abs() < 1e-9, "{v:?}");
        // Off: the filter's own estimate.
        assert_eq!(velocities(&jolted, 0.0, 0.1)[0], [0.0; 3]);
    }

    #[test]
    fn a_frame_with_no_neighbour_in_the_window_takes_the_nearest_one() {
        // Frames 3 and 6 (a missed stretch), 0.9 m apart: 3 m/s, though 0.3 s is past 0.2.
        let gap = [member(3, 0.0), member(6, 0.9)];
        for v in velocities(&gap, 0.2, 0.1) {
            assert!((v[0] - 3.0).abs() < 1e-9, "{v:?}");
        }
        // One frame: nothing to take a slope of.
        assert_eq!(velocities(&gap[..1], 0.3, 0.1)[0], [0.0; 3]);
    }
}
