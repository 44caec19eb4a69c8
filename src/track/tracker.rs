//! One class's tracker over a sequence: predict every track, assign detections to tracks by
//! 3D GIoU (optimal assignment), correct the matched tracks (a detection pi off its track is
//! turned, not taken for a new object), start a track from each unmatched detection and end
//! those unmatched for longer than `max_age`. Offline where the settings say so: a track's
//! first boxes are written once it is confirmed, and the frames it missed once it is found
//! again.

use super::assign::maximise;
use super::geometry::{giou_3d, wrap, Box3};
use super::kalman::Filter;
use super::params::ClassTrack;
use super::scene::{Sample, SceneMotion};
use std::f64::consts::{FRAC_PI_2, PI};

/// One detection of a frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    pub box3: Box3,
    /// `[x1, y1, x2, y2]` in image pixels.
    pub box2: [f64; 4],
    pub score: f64,
}

/// A track's box in one frame, as written out.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracked {
    pub id: u32,
    pub box3: Box3,
    /// The image box of the track's last detection.
    pub box2: [f64; 4],
    /// The score of the track's last detection.
    pub score: f64,
    /// The centre's velocity, m/s (camera frame).
    pub velocity: [f64; 3],
    /// Frames since the track last had a detection (0: this frame).
    pub missed: u32,
    /// The index, in this frame's detections, of the one the track took (when `missed` is 0).
    pub detection: Option<usize>,
}

struct Track {
    id: u32,
    filter: Filter,
    hits: u32,
    missed: u32,
    last: Detection,
    /// This frame's detection it took, if any.
    taken: Option<usize>,
    /// Its boxes while not yet confirmed (frame, box), for `backfill`.
    pending: Vec<(u32, Tracked)>,
    /// Its state after its last detection, and that frame, for `fill_gaps` (kept, not
    /// derived from `missed`, which counts a repeated frame number as one more frame).
    anchor: (u32, Box3),
}

impl Track {
    /// The track as written now: its state, and its last detection's image box and score.
    fn written(&self) -> Tracked {
        Tracked {
            id: self.id,
            box3: self.filter.boxed(),
            box2: self.last.box2,
            score: self.last.score,
            velocity: self.filter.velocity(),
            missed: self.missed,
            detection: self.taken,
        }
    }
}

pub struct Tracker {
    p: ClassTrack,
    period_s: f64,
    tracks: Vec<Track>,
    frames: u32,
    last_frame: Option<u32>,
    /// The scene's motion new tracks start at (`None`: at rest).
    scene: Option<SceneMotion>,
}

/// Detections a track needs before its velocity speaks for the scene: two give a velocity
/// from one pair of boxes, three average out one box's error.
const SAMPLE_MIN_HITS: u32 = 3;

const SCALE: f64 = 1e6;

/// A detection turned by a half turn when that brings it within a quarter turn of the track.
fn facing(det: &Box3, track_yaw: f64) -> Box3 {
    let mut b = *det;
    if wrap(det.ry - track_yaw).abs() > FRAC_PI_2 {
        b.ry = wrap(det.ry + PI);
    }
    b
}

/// The box a share `a` of the way from `b0` to `b1` (yaw the short way round).
fn between(b0: &Box3, b1: &Box3, a: f64) -> Box3 {
    let l = |u: f64, v: f64| u + (v - u) * a;
    Box3 {
        x: l(b0.x, b1.x),
        y: l(b0.y, b1.y),
        z: l(b0.z, b1.z),
        h: l(b0.h, b1.h),
        w: l(b0.w, b1.w),
        l: l(b0.l, b1.l),
        ry: wrap(b0.ry + wrap(b1.ry - b0.ry) * a),
    }
}

fn lerp4(u: &[f64; 4], v: &[f64; 4], a: f64) -> [f64; 4] {
    std::array::from_fn(|i| u[i] + (v[i] - u[i]) * a)
}

impl Tracker {
    pub fn new(p: ClassTrack, period_s: f64) -> Tracker {
        Tracker {
            p,
            period_s,
            tracks: Vec::new(),
            frames: 0,
            last_frame: None,
            scene: None,
        }
    }

    /// The motion the tracks born from now on start at (`None`: at rest).
    pub fn set_scene(&mut self, scene: Option<SceneMotion>) {
        self.scene = scene;
    }

    /// Position and velocity of every track that took a detection this frame and has taken
    /// `SAMPLE_MIN_HITS`: what `SceneMotion::fit` reads.
    pub fn samples(&self) -> Vec<Sample> {
        self.tracks
            .iter()
            .filter(|t| t.missed == 0 && t.hits >= SAMPLE_MIN_HITS)
            .map(|t| {
                let (b, v) = (t.filter.boxed(), t.filter.velocity());
                Sample {
                    x: b.x,
                    z: b.z,
                    vx: v[0],
                    vz: v[2],
                }
            })
            .collect()
    }

    /// Advances to `frame` with its detections; new tracks take ids from `next_id`. Returns
    /// the boxes to write, each with its frame: this frame's tracks that are confirmed (or in
    /// the sequence's first `min_hits` frames) with a detection now, or missed for at most
    /// `write_missed` frames; with `backfill`, a track confirmed now brings its earlier
    /// boxes; with `fill_gaps`, a confirmed track that finds its object again brings the
    /// frames it missed (beyond `write_missed`), interpolated.
    pub fn step(
        &mut self,
        frame: u32,
        dets: &[Detection],
        next_id: &mut u32,
    ) -> Vec<(u32, Tracked)> {
        let gap = self
            .last_frame
            .map_or(1, |f| frame.saturating_sub(f).max(1));
        self.last_frame = Some(frame);
        self.frames += 1;
        let dt = gap as f64 * self.period_s;
        for t in &mut self.tracks {
            t.filter.predict(dt, &self.p);
            t.missed += gap;
            t.taken = None;
        }
        let pairs = self.associate(dets);
        let mut used = vec![false; dets.len()];
        let mut out = Vec::new();
        let early = self.frames <= self.p.min_hits;
        for &(ti, di) in &pairs {
            let t = &mut self.tracks[ti];
            let d = &dets[di];
            t.filter.update(&facing(&d.box3, t.filter.yaw()), &self.p);
            let was_confirmed = t.hits >= self.p.min_hits;
            if self.p.fill_gaps && was_confirmed && t.missed > self.p.write_missed {
                // Still the previous detection's image box and score, the updated state.
                let base = t.written();
                let (f0, b0) = t.anchor;
                for f in f0 + 1 + self.p.write_missed..frame {
                    let a = (f - f0) as f64 / (frame - f0) as f64;
                    out.push((
                        f,
                        Tracked {
                            box3: between(&b0, &base.box3, a),
                            box2: lerp4(&base.box2, &d.box2, a),
                            missed: f - f0,
                            detection: None,
                            ..base.clone()
                        },
                    ));
                }
            }
            t.hits += 1;
            t.missed = 0;
            t.last = d.clone();
            t.taken = Some(di);
            t.anchor = (frame, t.filter.boxed());
            used[di] = true;
        }
        self.tracks.retain(|t| t.missed <= self.p.max_age);
        for (di, d) in dets.iter().enumerate().filter(|(di, _)| !used[*di]) {
            let mut filter = Filter::new(&d.box3, &self.p);
            if let Some(scene) = &self.scene {
                filter.set_velocity(scene.at(d.box3.x, d.box3.z));
            }
            self.tracks.push(Track {
                id: *next_id,
                filter,
                hits: 1,
                missed: 0,
                last: d.clone(),
                taken: Some(di),
                pending: Vec::new(),
                anchor: (frame, d.box3),
            });
            *next_id += 1;
        }
        // A box is built only for the tracks that write or keep one.
        for t in &mut self.tracks {
            if t.hits >= self.p.min_hits || early {
                if t.missed <= self.p.write_missed {
                    out.append(&mut t.pending);
                    out.push((frame, t.written()));
                }
            } else if self.p.backfill && t.missed == 0 {
                let now = t.written();
                t.pending.push((frame, now));
            }
        }
        out
    }

    /// (track, detection) pairs: the assignment of largest total affinity above the floor.
    fn associate(&self, dets: &[Detection]) -> Vec<(usize, usize)> {
        let (rows, cols) = (self.tracks.len(), dets.len());
        let mut w = vec![0i64; rows * cols];
        for (i, t) in self.tracks.iter().enumerate() {
            let predicted = t.filter.boxed();
            for (j, d) in dets.iter().enumerate() {
                let (a, floor) = if self.p.max_centre_m > 0.0 {
                    let (p, b) = (&predicted, &d.box3);
                    let apart = [p.x - b.x, p.y - b.y, p.z - b.z];
                    let apart = apart.iter().map(|v| v * v).sum::<f64>().sqrt();
                    (-apart, -self.p.max_centre_m)
                } else {
                    (giou_3d(&predicted, &d.box3), self.p.min_affinity)
                };
                if a >= floor {
                    w[i * cols + j] = ((a - floor) * SCALE) as i64 + 1;
                }
            }
        }
        maximise(rows, cols, &w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(z: f64, ry: f64) -> Detection {
        Detection {
            box3: Box3 {
                x: 2.0,
                y: 1.6,
                z,
                h: 1.5,
                w: 1.6,
                l: 4.0,
                ry,
            },
            box2: [0.0, 0.0, 50.0, 50.0],
            score: 5.0,
        }
    }

    #[test]
    fn one_car_keeps_one_id_through_a_missed_frame_and_a_flipped_yaw() {
        let mut t = Tracker::new(ClassTrack::default(), 0.1);
        let mut next = 0;
        let mut ids = Vec::new();
        for f in 0..12u32 {
            // 0.8 m a frame; frame 5 has no detection; from frame 8 on the detector says the
            // car faces the other way.
            let ry = if f >= 8 { 0.1 - PI } else { 0.1 };
            let dets = if f == 5 {
                vec![]
            } else {
                vec![car(10.0 + 0.8 * f as f64, ry)]
            };
            for (_, o) in t.step(f, &dets, &mut next) {
                ids.push(o.id);
                assert!(
                    wrap(o.box3.ry - 0.1).abs() < 0.05,
                    "frame {f}: {:?}",
                    o.box3
                );
            }
        }
        assert_eq!(next, 1, "one track");
        assert_eq!(
            ids.len(),
            12,
            "11 frames seen and the missed one, filled in"
        );
    }

    #[test]
    fn a_confirmed_track_is_written_at_its_prediction_for_write_missed_frames() {
        let p = ClassTrack {
            write_missed: 1,
            max_age: 3,
            ..ClassTrack::default()
        };
        let mut t = Tracker::new(p, 0.1);
        let mut next = 0;
        // 1 m a frame (10 m/s) for 6 frames, then nothing.
        for f in 0..6u32 {
            t.step(f, &[car(10.0 + f as f64, 0.0)], &mut next);
        }
        let coasted = t.step(6, &[], &mut next);
        assert_eq!(coasted.len(), 1);
        let (at, c) = &coasted[0];
        assert_eq!((*at, c.missed, c.detection), (6, 1, None));
        assert!((c.box3.z - 16.0).abs() < 0.2, "{c:?}");
        assert!(
            t.step(7, &[], &mut next).is_empty(),
            "a second miss is not written"
        );
    }

    #[test]
    fn by_centre_distance_a_detection_joins_within_max_centre_m_only() {
        let p = ClassTrack {
            max_centre_m: 1.0,
            min_hits: 1,
            ..ClassTrack::default()
        };
        let walker = |x: f64| Detection {
            box3: Box3 {
                x,
                y: 1.7,
                z: 12.0,
                h: 1.7,
                w: 0.6,
                l: 0.8,
                ry: 0.0,
            },
            box2: [0.0, 0.0, 20.0, 50.0],
            score: 3.0,
        };
        let mut t = Tracker::new(p, 0.1);
        let mut next = 0;
        t.step(0, &[walker(0.0)], &mut next);
        // 0.9 m on: the boxes (0.8 m long) no longer touch, but the centres are within 1 m.
        let o = t.step(1, &[walker(0.9)], &mut next);
        assert_eq!((next, o[0].1.id), (1, 0), "{o:?}");
        // 1.6 m past the prediction: another walker.
        t.step(2, &[walker(0.9 + 0.9 + 1.6)], &mut next);
        assert_eq!(next, 2);
    }

    #[test]
    fn a_track_dies_after_max_age_and_two_cars_get_two_ids() {
        let p = ClassTrack::default();
        let mut t = Tracker::new(p.clone(), 0.1);
        let mut next = 0;
        t.step(0, &[car(10.0, 0.0), car(30.0, 0.0)], &mut next);
        assert_eq!(next, 2);
        for f in 1..=p.max_age + 1 {
            t.step(f, &[], &mut next);
        }
        t.step(p.max_age + 2, &[car(10.0, 0.0)], &mut next);
        assert_eq!(next, 3, "the car seen again after max_age is a new track");
    }

    /// Offline: a track confirmed at its `min_hits`-th detection brings the boxes of the
    /// frames before, each at its own frame with its own detection; online it does not.
    #[test]
    fn backfill_writes_a_confirmed_tracks_first_frames_at_their_own_frames() {
        for backfill in [true, false] {
            let p = ClassTrack {
                min_hits: 3,
                backfill,
                ..ClassTrack::default()
            };
            let mut t = Tracker::new(p, 0.1);
            let mut next = 0;
            let mut written = Vec::new();
            // The sequence's first frames are written anyway (min_hits frames): start later.
            t.step(0, &[], &mut next);
            t.step(1, &[], &mut next);
            t.step(2, &[], &mut next);
            for f in 3..7u32 {
                let d = [car(10.0 + 0.5 * f as f64, 0.0)];
                for (at, o) in t.step(f, &d, &mut next) {
                    written.push((f, at, o.detection, (o.box3.z * 10.0).round()));
                }
            }
            // Confirmed at frame 5 (its third detection).
            let want: Vec<(u32, u32, Option<usize>, f64)> = if backfill {
                vec![
                    (5, 3, Some(0), 115.0),
                    (5, 4, Some(0), 120.0),
                    (5, 5, Some(0), 125.0),
                    (6, 6, Some(0), 130.0),
                ]
            } else {
                vec![(5, 5, Some(0), 125.0), (6, 6, Some(0), 130.0)]
            };
            assert_eq!(written, want, "backfill {backfill}");
        }
    }

    /// Offline: the frames a confirmed track missed, once it finds its object again, are
    /// written at boxes on the straight line between the two; a track that never finds it
    /// again writes nothing for them.
    #[test]
    fn fill_gaps_interpolates_the_missed_frames_between_two_detections() {
        let p = ClassTrack {
            max_age: 4,
            ..ClassTrack::default()
        };
        let mut t = Tracker::new(p, 0.1);
        let mut next = 0;
        for f in 0..4u32 {
            t.step(f, &[car(10.0 + f as f64, 0.0)], &mut next);
        }
        // Frames 4, 5 and 6 missed; at frame 7 the car is 3 m on, at 17 m.
        for f in 4..7u32 {
            assert!(t.step(f, &[], &mut next).is_empty());
        }
        let out = t.step(7, &[car(17.0, 0.0)], &mut next);
        let at: Vec<u32> = out.iter().map(|(f, _)| *f).collect();
        assert_eq!(at, [4, 5, 6, 7]);
        for (f, o) in &out[..3] {
            assert_eq!((o.id, o.detection), (0, None));
            // On the line from 13 m (frame 3) to 17 m (frame 7), within the filter's pull.
            assert!((o.box3.z - (10.0 + *f as f64)).abs() < 0.1, "{f}: {o:?}");
        }
        // Lost for good: no box for the frames after the last detection.
        for f in 8..14u32 {
            assert!(t.step(f, &[], &mut next).is_empty(), "frame {f}");
        }
    }
}
