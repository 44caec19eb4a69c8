//! `ryolo label --track`: once every frame of a drive is labelled, its objects are tracked over
//! the drive in recording order, in the drive's first frame's axes (the sensor's own motion
//! from its scans, `track::ego`), and the track decides what one frame cannot: the class (a
//! vote weighted by score), the size (the median of its boxes) and, for a moving object, the
//! facing direction (its motion over the ground). Written beside the per-frame outputs, which
//! stay as each frame saw them: `OUT/<drive>/label_02.txt` (KITTI tracking), and
//! `OUT/<drive>/tracked/{label_2,json}/` per frame. Cheap: a resumed run redoes only this.

mod decide;
mod poses;
mod world;

use super::{Job, OutDir};
use crate::api::{Class, DetectResult};
use crate::error::{Error, Result};
use crate::frame::Limits;
use crate::track::ego::{self, EgoParams, Pose2};
use crate::track::params::ClassTrack;
use crate::track::tracker::{Detection, Tracker};
use crate::track::TrackParams;
use decide::{decide, velocities, Member};
pub use poses::EgoError;
use poses::{oxts_poses, scan_error};
use serde::Serialize;
use std::collections::BTreeMap;
use world::{read_frame, world_box, FrameIn};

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
