//! 3D multi-object tracking: per class, a constant-velocity Kalman filter over each box, GIoU
//! association by optimal assignment, births after `min_hits` and deaths after `max_age`
//! (`tracker`); the KITTI tracking benchmark's files (`kitti`) and its evaluation (`eval`).

pub mod assign;
pub mod ego;
pub mod eval;
pub mod geometry;
pub mod kalman;
pub mod kitti;
pub mod params;
pub mod scene;
pub mod tracker;

use crate::error::{Error, Result};
use kitti::TrackClass;
pub use params::TrackParams;
use scene::SceneMotion;
use std::collections::BTreeMap;
use std::path::Path;
use tracker::{Detection, Tracked, Tracker};

/// One sequence's detections: by class, by frame.
pub type SequenceDetections = BTreeMap<TrackClass, BTreeMap<u32, Vec<Detection>>>;

/// Tracks one sequence of `frames` frames, every class on its own (ids unique across them);
/// returns the written boxes in frame order.
pub fn track_sequence(
    dets: &SequenceDetections,
    frames: u32,
    p: &TrackParams,
) -> Vec<(u32, TrackClass, Tracked)> {
    let mut out = Vec::new();
    let mut next_id = 0u32;
    let none = Vec::new();
    // The scene's motion at each frame, from the car tracks (the most numerous, and mostly
    // parked or with the traffic): the cars' births take the previous frame's, the other
    // classes' that frame's.
    let mut scene: Vec<Option<SceneMotion>> = vec![None; frames as usize];
    let cars_first = dets
        .iter()
        .filter(|(c, _)| **c == TrackClass::Car)
        .chain(dets.iter().filter(|(c, _)| **c != TrackClass::Car));
    for (&class, by_frame) in cars_first {
        let cp = class_params(p, class);
        let mut tracker = Tracker::new(cp.clone(), p.frame_period_s);
        for f in 0..frames {
            let d = by_frame.get(&f).unwrap_or(&none);
            let is_car = class == TrackClass::Car;
            if cp.scene_motion {
                let at = if is_car { f.checked_sub(1) } else { Some(f) };
                tracker.set_scene(at.and_then(|k| scene[k as usize]));
            }
            for (at, t) in tracker.step(f, d, &mut next_id) {
                out.push((at, class, t));
            }
            if is_car {
                scene[f as usize] = SceneMotion::fit(&tracker.samples());
            }
        }
    }
    out.sort_by_key(|(f, c, t)| (*f, *c, t.id));
    out
}

fn class_params(p: &TrackParams, class: TrackClass) -> &params::ClassTrack {
    match class {
        TrackClass::Car => &p.car,
        TrackClass::Pedestrian => &p.pedestrian,
        TrackClass::Cyclist => &p.cyclist,
    }
}

/// Reads `dir/{Car,Pedestrian,Cyclist}/SEQ.txt` (a class without a file has no detections).
pub fn read_detections(dir: &Path, seq: &str) -> Result<SequenceDetections> {
    let mut out = SequenceDetections::new();
    for class in TrackClass::ALL {
        let path = dir.join(class.name()).join(format!("{seq}.txt"));
        if !path.exists() {
            continue;
        }
        let text = kitti::read(&path)?;
        out.insert(
            class,
            kitti::parse_detections(&text, &path.display().to_string())?,
        );
    }
    if out.is_empty() {
        return Err(none_under(dir, &format!("{seq}.txt")));
    }
    Ok(out)
}

/// A detections folder with no `file` in any class's folder.
fn none_under(dir: &Path, file: &str) -> Error {
    Error::invalid(
        "detections",
        format!(
            "no {file} under {}/{{Car,Pedestrian,Cyclist}}",
            dir.display()
        ),
    )
}

/// The sequences under a detections folder, with their frame counts from the detections.
pub fn discover(dir: &Path) -> Result<Vec<(String, u32)>> {
    let mut seqs: std::collections::BTreeSet<String> = Default::default();
    for class in TrackClass::ALL {
        let Ok(entries) = std::fs::read_dir(dir.join(class.name())) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "txt") {
                if let Some(stem) = p.file_stem().and_then(|s| s.to_str()) {
                    seqs.insert(stem.to_string());
                }
            }
        }
    }
    if seqs.is_empty() {
        return Err(none_under(dir, "SSSS.txt"));
    }
    seqs.into_iter()
        .map(|s| {
            let d = read_detections(dir, &s)?;
            let frames = d
                .values()
                .filter_map(|m| m.keys().next_back())
                .max()
                .map_or(0, |f| f + 1);
            Ok((s, frames))
        })
        .collect()
}

/// What a `track` run did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TrackRun {
    pub sequences: usize,
    pub frames: u64,
    pub detections: u64,
    pub boxes_written: u64,
    pub tracks: u64,
    /// Tracking alone (files read before, written after).
    pub track_seconds: f64,
}

/// `ryolo track`: every sequence's detections tracked and written to `out/data/SEQ.txt`.
pub fn track_dir(
    det_dir: &Path,
    seqs: &[(String, u32)],
    out: &Path,
    p: &TrackParams,
) -> Result<TrackRun> {
    p.check()?;
    let data = out.join("data");
    std::fs::create_dir_all(&data).map_err(|e| Error::io(data.display().to_string(), e))?;
    let inputs: Vec<SequenceDetections> = seqs
        .iter()
        .map(|(s, _)| read_detections(det_dir, s))
        .collect::<Result<_>>()?;
    let t0 = std::time::Instant::now();
    let tracked: Vec<_> = seqs
        .iter()
        .zip(&inputs)
        .map(|((_, frames), d)| track_sequence(d, *frames, p))
        .collect();
    let track_seconds = t0.elapsed().as_secs_f64();
    let mut run = TrackRun {
        sequences: seqs.len(),
        frames: seqs.iter().map(|(_, f)| *f as u64).sum(),
        detections: inputs
            .iter()
            .flat_map(|d| d.values())
            .flat_map(|m| m.values())
            .map(|v| v.len() as u64)
            .sum(),
        boxes_written: 0,
        tracks: 0,
        track_seconds,
    };
    for ((s, _), boxes) in seqs.iter().zip(&tracked) {
        let mut text = String::new();
        for (f, class, t) in boxes {
            text.push_str(&kitti::result_line(*f, *class, t));
            text.push('\n');
        }
        let mut ids: Vec<u32> = boxes.iter().map(|(_, _, t)| t.id).collect();
        ids.sort_unstable();
        ids.dedup();
        run.tracks += ids.len() as u64;
        run.boxes_written += boxes.len() as u64;
        let path = data.join(format!("{s}.txt"));
        std::fs::write(&path, text).map_err(|e| Error::io(path.display().to_string(), e))?;
    }
    Ok(run)
}

/// `ryolo eval-track`: the labels and results of `seqs`, each class at each setting.
pub fn evaluate_dir(
    labels: &Path,
    results: &Path,
    seqs: &[(String, u32)],
    settings: &[eval::Rules],
) -> Result<Vec<eval::ClassResult>> {
    let load = |dir: &Path, s: &str| -> Result<Vec<kitti::Labelled>> {
        let path = dir.join(format!("{s}.txt"));
        kitti::parse_labels(&kitti::read(&path)?, &path.display().to_string())
    };
    let mut files = Vec::new();
    for (s, frames) in seqs {
        files.push((s.as_str(), *frames, load(labels, s)?, load(results, s)?));
    }
    let mut out = Vec::new();
    for rules in settings {
        for class in TrackClass::ALL {
            let data: Vec<eval::SequenceData> = files
                .iter()
                .map(|(s, n, l, r)| eval::SequenceData::new(s, *n, l, r, class, rules))
                .collect();
            out.push(eval::evaluate(&data, class, rules));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::geometry::Box3;
    use super::*;

    fn det(x: f64, z: f64, (h, w, l): (f64, f64, f64)) -> Detection {
        Detection {
            box3: Box3 {
                x,
                y: 1.6,
                z,
                h,
                w,
                l,
                ry: 0.0,
            },
            box2: [0.0, 0.0, 40.0, 60.0],
            score: 5.0,
        }
    }

    /// The sensor drives at 11 m/s past four parked cars; from frame 5 a cyclist rides across
    /// its path towards it (1.15 m nearer and 0.3 m to the side each frame), its 1.77 m length
    /// across the road, so it is 0.53 m deep: a box at rest misses the next frame's, one at
    /// the parked cars' motion finds it.
    fn crossing_cyclist_ids(scene_motion: bool) -> Vec<u32> {
        let mut dets = SequenceDetections::new();
        let (car, cyclist) = ((1.5, 1.6, 4.0), (1.73, 0.53, 1.77));
        let mut cars = BTreeMap::new();
        let mut cyclists = BTreeMap::new();
        for f in 0..20u32 {
            let on = 1.1 * f as f64;
            let parked = [(-4.0, 30.0), (4.5, 38.0), (-4.2, 47.0), (5.0, 55.0)];
            let frame: Vec<Detection> = parked.iter().map(|&(x, z)| det(x, z - on, car)).collect();
            cars.insert(f, frame);
            if f >= 5 {
                let k = (f - 5) as f64;
                cyclists.insert(f, vec![det(-1.0 + 0.3 * k, 45.0 - 1.15 * k, cyclist)]);
            }
        }
        dets.insert(TrackClass::Car, cars);
        dets.insert(TrackClass::Cyclist, cyclists);
        let mut p = TrackParams::default();
        p.cyclist.scene_motion = scene_motion;
        track_sequence(&dets, 20, &p)
            .into_iter()
            .filter(|(_, c, _)| *c == TrackClass::Cyclist)
            .map(|(_, _, t)| t.id)
            .collect()
    }

    #[test]
    fn a_new_track_starts_at_the_scene_motion_and_finds_a_narrow_box_again() {
        let ids = crossing_cyclist_ids(true);
        // Written from its 4th detection (`min_hits`, online) to the last frame, one id.
        assert_eq!(ids.len(), 20 - 5 - 3, "{ids:?}");
        assert!(ids.iter().all(|&i| i == ids[0]), "{ids:?}");
        // At rest, each frame's cyclist is a new track that never reaches `min_hits`.
        assert!(crossing_cyclist_ids(false).is_empty());
    }
}
