//! One class's tracker over a sequence: predict every track, assign detections to tracks by
//! 3D GIoU (optimal assignment), correct the matched tracks (a detection pi off its track is
//! turned, not taken for a new object), start a track from each unmatched detection and end
//! those unmatched for longer than `max_age`.

use super::assign::maximise;
use super::geometry::{giou_3d, wrap, Box3};
use super::kalman::Filter;
use super::params::ClassTrack;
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
}

pub struct Tracker {
    p: ClassTrack,
    period_s: f64,
    tracks: Vec<Track>,
    frames: u32,
    last_frame: Option<u32>,
}

const SCALE: f64 = 1e6;

/// A detection turned by a half turn when that brings it within a quarter turn of the track.
fn facing(det: &Box3, track_yaw: f64) -> Box3 {
    let mut b = *det;
    if wrap(det.ry - track_yaw).abs() > FRAC_PI_2 {
        b.ry = wrap(det.ry + PI);
    }
    b
}

impl Tracker {
    pub fn new(p: ClassTrack, period_s: f64) -> Tracker {
        Tracker {
            p,
            period_s,
            tracks: Vec::new(),
            frames: 0,
            last_frame: None,
        }
    }

    /// Advances to `frame` with its detections; new tracks take ids from `next_id`. Returns
    /// the tracks to write for this frame: those confirmed (or in the sequence's first
    /// `min_hits` frames) with a detection now, or missed for at most `write_missed` frames.
    pub fn step(&mut self, frame: u32, dets: &[Detection], next_id: &mut u32) -> Vec<Tracked> {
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
        for &(ti, di) in &pairs {
            let t = &mut self.tracks[ti];
            let d = &dets[di];
            t.filter.update(&facing(&d.box3, t.filter.yaw()), &self.p);
            t.hits += 1;
            t.missed = 0;
            t.last = d.clone();
            t.taken = Some(di);
            used[di] = true;
        }
        self.tracks.retain(|t| t.missed <= self.p.max_age);
        for (di, d) in dets.iter().enumerate().filter(|(di, _)| !used[*di]) {
            self.tracks.push(Track {
                id: *next_id,
                filter: Filter::new(&d.box3, &self.p),
                hits: 1,
                missed: 0,
                last: d.clone(),
                taken: Some(di),
            });
            *next_id += 1;
        }
        let early = self.frames <= self.p.min_hits;
        self.tracks
            .iter()
            .filter(|t| t.missed <= self.p.write_missed && (t.hits >= self.p.min_hits || early))
            .map(|t| Tracked {
                id: t.id,
                box3: t.filter.boxed(),
                box2: t.last.box2,
                score: t.last.score,
                velocity: t.filter.velocity(),
                missed: t.missed,
                detection: t.taken,
            })
            .collect()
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
            for o in t.step(f, &dets, &mut next) {
                ids.push(o.id);
                assert!(
                    wrap(o.box3.ry - 0.1).abs() < 0.05,
                    "frame {f}: {:?}",
                    o.box3
                );
            }
        }
        assert_eq!(next, 1, "one track");
        assert_eq!(ids.len(), 11);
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
        assert_eq!((coasted[0].missed, coasted[0].detection), (1, None));
        assert!((coasted[0].box3.z - 16.0).abs() < 0.2, "{:?}", coasted[0]);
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
        assert_eq!((next, o[0].id), (1, 0), "{o:?}");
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
}
