//! What a track decides for its objects: the velocity from its whole path, the class by
//! vote, the median size, and one facing.

use super::world::FrameIn;
use super::{DriveTracks, TrackOptions};
use crate::api::{Class, FacingEvidence};
use crate::track::geometry::wrap;
use std::collections::BTreeMap;
use std::f64::consts::PI;

/// One object of a track.
#[derive(Clone, Debug)]
pub(super) struct Member {
    pub frame: usize,
    pub object: usize,
    pub score: f64,
    pub class: Class,
    /// The track's velocity over the ground (world camera axes): the filter's, until the
    /// whole track is known (`velocities`) ...
    pub velocity: [f64; 3],
    /// ... and the box's facing (rotation_y in world camera axes) ...
    pub ry: f64,
    /// ... and its centre (world camera axes).
    pub at: [f64; 3],
}

/// Frames a track needs before its motion decides its facing.
const MIN_MOVING_FRAMES: usize = 5;

/// Each member's velocity over the ground once the whole track is known: the least-squares
/// slope of the centres in the frames within `window_s` either side (`period_s` apart), or of
/// its own and the nearest other frame's where none is that near; the filter's for a track
/// of one frame or `window_s` 0.
pub(super) fn velocities(members: &[Member], window_s: f64, period_s: f64) -> Vec<[f64; 3]> {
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
pub(super) fn decide(
    frames: &mut [FrameIn],
    members: &[Member],
    o: &TrackOptions,
    r: &mut DriveTracks,
) {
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
