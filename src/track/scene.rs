//! The motion of the tracked scene in the sensor's frame, for the velocity a new track starts
//! with. Without ego-motion every static thing moves at minus the sensor's motion: a planar
//! turn and shift, so over the ground plane (camera x, z) an object at `p` moves at
//! `a + omega x p`. A track born at rest must first be found again one frame later where its
//! box may no longer overlap (a cyclist 0.5 m deep, the sensor 1.1 m on); started at the
//! scene's motion it is predicted where a static or slowly moving thing will be. The motion is
//! fitted to the confirmed tracks' filter velocities, trimmed so that the moving ones do not
//! count.

use nalgebra::{Matrix3, Vector3};

/// Fewest tracks the fit rests on: three pin a shift and a turn with one to spare.
pub const MIN_TRACKS: usize = 3;
/// A track moves with the scene when its velocity is within this of the fit (m/s): a new
/// track's filter velocity is the difference of two boxes 0.1 s apart, each placed to ~0.05 m,
/// so ~0.7 m/s of noise; a walker's 1.4 m/s is outside.
pub const INLIER_MPS: f64 = 1.5;
/// The turn is held towards 0 as if by a track this far out (m): tracks bunched together
/// measure a shift, not a turn.
const TURN_LEVER_M: f64 = 2.0;
/// Re-fits to the tracks that move with the best proposal.
const ROUNDS: usize = 3;
/// Tracks the fit reads (the pairs it tries grow with their square).
const MAX_SAMPLES: usize = 48;

/// Planar motion of the scene in the camera frame: velocity `(vx, vz)` at the origin and the
/// yaw rate about the camera's y axis (rad/s).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SceneMotion {
    pub vx: f64,
    pub vz: f64,
    pub yaw_rate: f64,
}

/// One confirmed track: its position `(x, z)` and velocity `(vx, vz)`, camera frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub x: f64,
    pub z: f64,
    pub vx: f64,
    pub vz: f64,
}

impl SceneMotion {
    /// The velocity of a thing at `(x, z)` that moves with the scene (y: 0).
    pub fn at(&self, x: f64, z: f64) -> [f64; 3] {
        [
            self.vx + self.yaw_rate * z,
            0.0,
            self.vz - self.yaw_rate * x,
        ]
    }

    fn residual(&self, s: &Sample) -> f64 {
        let [vx, _, vz] = self.at(s.x, s.z);
        (s.vx - vx).hypot(s.vz - vz)
    }

    /// How many samples move with `self`, and their summed residual.
    fn support(&self, samples: &[Sample]) -> (usize, f64) {
        samples
            .iter()
            .map(|s| self.residual(s))
            .filter(|r| *r <= INLIER_MPS)
            .fold((0, 0.0), |(n, sum), r| (n + 1, sum + r))
    }

    /// The motion most of `samples` share, or `None` when fewer than `MIN_TRACKS` agree on it.
    /// Every pair of tracks proposes one (a pair pins a shift and a turn) and so do the
    /// medians; the one the most tracks move with is refitted to them.
    pub fn fit(samples: &[Sample]) -> Option<SceneMotion> {
        if samples.len() < MIN_TRACKS {
            return None;
        }
        let samples = &samples[..samples.len().min(MAX_SAMPLES)];
        let median = |f: fn(&Sample) -> f64| {
            let mut v: Vec<f64> = samples.iter().map(f).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let mut best = SceneMotion {
            vx: median(|s| s.vx),
            vz: median(|s| s.vz),
            yaw_rate: 0.0,
        };
        let mut best_support = best.support(samples);
        for (i, a) in samples.iter().enumerate() {
            for b in &samples[i + 1..] {
                let Some(m) = least_squares([a, b].into_iter()) else {
                    continue;
                };
                let s = m.support(samples);
                if s.0 > best_support.0 || (s.0 == best_support.0 && s.1 < best_support.1) {
                    (best, best_support) = (m, s);
                }
            }
        }
        for _ in 0..ROUNDS {
            let inliers = samples.iter().filter(|s| best.residual(s) <= INLIER_MPS);
            best = least_squares(inliers)?;
        }
        (best.support(samples).0 >= MIN_TRACKS).then_some(best)
    }
}

/// `vx = a_x + w z`, `vz = a_z - w x` over the samples, with `w` held towards 0 by one more
/// equation of lever `TURN_LEVER_M`.
fn least_squares<'a>(samples: impl Iterator<Item = &'a Sample>) -> Option<SceneMotion> {
    let mut ata = Matrix3::<f64>::zeros();
    let mut atb = Vector3::<f64>::zeros();
    let mut add = |row: Vector3<f64>, b: f64| {
        ata += row * row.transpose();
        atb += row * b;
    };
    for s in samples {
        add(Vector3::new(1.0, 0.0, s.z), s.vx);
        add(Vector3::new(0.0, 1.0, -s.x), s.vz);
    }
    add(Vector3::new(0.0, 0.0, TURN_LEVER_M), 0.0);
    let q = ata.try_inverse()? * atb;
    Some(SceneMotion {
        vx: q[0],
        vz: q[1],
        yaw_rate: q[2],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn moving_with(m: &SceneMotion, x: f64, z: f64) -> Sample {
        let [vx, _, vz] = m.at(x, z);
        Sample { x, z, vx, vz }
    }

    #[test]
    fn a_turning_sensor_is_recovered_past_the_moving_tracks() {
        // The sensor drives 10 m/s ahead turning left at 0.2 rad/s: static things come towards
        // it and swing right.
        let truth = SceneMotion {
            vx: 0.0,
            vz: -10.0,
            yaw_rate: 0.2,
        };
        let mut s: Vec<Sample> = [(-8.0, 12.0), (6.0, 20.0), (-4.0, 35.0), (10.0, 8.0)]
            .iter()
            .map(|&(x, z)| moving_with(&truth, x, z))
            .collect();
        // A car ahead at the sensor's speed and an oncoming one: outliers.
        s.push(Sample {
            x: 0.5,
            z: 15.0,
            vx: 0.0,
            vz: 0.2,
        });
        s.push(Sample {
            x: -3.5,
            z: 40.0,
            vx: 0.0,
            vz: -22.0,
        });
        let m = SceneMotion::fit(&s).expect("four static tracks");
        // The turn's hold towards 0 costs a little of it.
        for (got, want, within) in [
            (m.vx, 0.0, 0.1),
            (m.vz, -10.0, 0.1),
            (m.yaw_rate, 0.2, 0.005),
        ] {
            assert!((got - want).abs() < within, "{m:?}");
        }
        // A new thing 30 m ahead is expected to come at 10 m/s and swing right at 6 m/s.
        let [vx, _, vz] = m.at(0.0, 30.0);
        assert!(
            (vx - 6.0).abs() < 0.3 && (vz + 10.0).abs() < 0.3,
            "{vx} {vz}"
        );
    }

    #[test]
    fn too_few_or_disagreeing_tracks_give_no_motion() {
        let still = SceneMotion::default();
        let two = [
            moving_with(&still, 1.0, 10.0),
            moving_with(&still, -2.0, 20.0),
        ];
        assert_eq!(SceneMotion::fit(&two), None);
        // Three tracks, each its own way: no three share a motion.
        let apart = [
            Sample {
                x: 0.0,
                z: 10.0,
                vx: 0.0,
                vz: 0.0,
            },
            Sample {
                x: 0.0,
                z: 20.0,
                vx: 0.0,
                vz: -8.0,
            },
            Sample {
                x: 0.0,
                z: 30.0,
                vx: 6.0,
                vz: 6.0,
            },
        ];
        assert_eq!(SceneMotion::fit(&apart), None);
        // Tracks in one spot give the shift, and no turn out of nothing.
        let bunched = [
            moving_with(&still, 2.0, 10.0),
            moving_with(&still, 2.1, 10.2),
            moving_with(&still, 1.9, 9.9),
        ];
        let m = SceneMotion::fit(&bunched).unwrap();
        assert!(m.yaw_rate.abs() < 1e-9 && m.vx.abs() < 1e-9 && m.vz.abs() < 1e-9);
    }
}
