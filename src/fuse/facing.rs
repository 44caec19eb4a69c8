//! Which end of a box's length axis is its front. The LiDAR sees a car's shape, and a car is
//! not the same at both ends: the bonnet in front stands at about two thirds of the car's
//! height for its first metre, while at the rear the roof, the hatch or the boot reaches
//! higher. So the end whose top is lower is the front; with one end seen, its top against the
//! car's height says which end it is. Where neither says, the direction is the likelier one
//! for where the car stands, and the box says it was not known.

use super::shape::Geometry;
use super::FuseParams;
use crate::api::{Class, FacingEvidence};

/// The tops of the two ends of a footprint along its length axis: the highest point above
/// the ground within `end_m` of each end, and how many points lie there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Ends {
    /// The end at +axis: (top above the ground, points).
    pub plus: (f32, usize),
    /// The end at -axis.
    pub minus: (f32, usize),
}

impl Ends {
    pub fn of(geom: &Geometry, center: [f32; 2], axis: [f32; 2], length: f32, end_m: f32) -> Ends {
        let mut ends = Ends {
            plus: (f32::NEG_INFINITY, 0),
            minus: (f32::NEG_INFINITY, 0),
        };
        let inner = length / 2.0 - end_m;
        for (q, z) in geom.xy.iter().zip(&geom.z) {
            let t = (q[0] - center[0]) * axis[0] + (q[1] - center[1]) * axis[1];
            let end = if t >= inner {
                &mut ends.plus
            } else if t <= -inner {
                &mut ends.minus
            } else {
                continue;
            };
            end.0 = end.0.max(z - geom.ground_z);
            end.1 += 1;
        }
        ends
    }
}

/// The facing of a box whose length runs along `axis` (Velodyne x, y; a unit vector), centred
/// at `center`: +1 when it faces along `axis`, -1 when against it, and what decided.
pub(super) fn facing(
    geom: &Geometry,
    class: Class,
    center: [f32; 2],
    axis: [f32; 2],
    length: f32,
    p: &FuseParams,
) -> (f32, FacingEvidence) {
    if class == Class::Car && p.facing_profile {
        let ends = Ends::of(geom, center, axis, length, p.facing_end_m);
        if let Some(sign) = from_profile(ends, geom.height(), near_end(center, axis), p) {
            return (sign, FacingEvidence::Profile);
        }
    }
    (likelier(center, axis, p), FacingEvidence::Prior)
}

/// Which end of the axis is nearer the sensor: +1 or -1.
fn near_end(center: [f32; 2], axis: [f32; 2]) -> f32 {
    if axis[0] * center[0] + axis[1] * center[1] <= 0.0 {
        1.0
    } else {
        -1.0
    }
}

/// The front from the ends' tops: with both ends seen, the lower one by `facing_min_step_m`;
/// else the near end's top against the car's height (`height`, metres above the ground).
fn from_profile(ends: Ends, height: f32, near: f32, p: &FuseParams) -> Option<f32> {
    let min = p.facing_end_min_points;
    let seen = |e: (f32, usize)| e.1 >= min;
    if seen(ends.plus) && seen(ends.minus) {
        let step = ends.plus.0 - ends.minus.0;
        if step.abs() >= p.facing_min_step_m {
            return Some(if step < 0.0 { 1.0 } else { -1.0 });
        }
    }
    let near_top = if near > 0.0 { ends.plus } else { ends.minus };
    if !seen(near_top) || height <= 0.0 {
        return None;
    }
    let share = near_top.0 / height;
    if share >= p.facing_rear_share {
        Some(-near)
    } else if share <= p.facing_front_share {
        Some(near)
    } else {
        None
    }
}

/// The likelier direction with no cue: along the road (the axis nearer the sensor's x), cars
/// in the lanes more than `facing_oncoming_left_m` to the left come towards the sensor, the
/// others drive ahead of it (right-hand traffic; a negative value: the lanes more than its
/// size to the right, left-hand traffic; 0 turns the lanes off); across the road, away from
/// the sensor.
fn likelier(center: [f32; 2], axis: [f32; 2], p: &FuseParams) -> f32 {
    let ahead = if axis[0] >= 0.0 { 1.0 } else { -1.0 };
    let along_road = axis[0].abs() >= axis[1].abs();
    let lanes = p.facing_oncoming_left_m;
    // Velodyne y points left; the sign of `lanes` says which side the oncoming lanes are on.
    if along_road && lanes != 0.0 {
        if center[1] * lanes.signum() > lanes.abs() {
            -ahead
        } else {
            ahead
        }
    } else {
        -near_end(center, axis)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ends(plus: (f32, usize), minus: (f32, usize)) -> Ends {
        Ends { plus, minus }
    }

    #[test]
    fn the_lower_end_is_the_front() {
        let p = FuseParams::default();
        // A car seen along its side: the bonnet's top 0.9 m at +axis, the hatch 1.4 m.
        let e = ends((0.9, 30), (1.4, 20));
        assert_eq!(from_profile(e, 1.5, 1.0, &p), Some(1.0));
        assert_eq!(from_profile(e, 1.5, -1.0, &p), Some(1.0));
        // Ends of one height: no step; the near end's top alone is then read.
        let flat = ends((1.15, 30), (1.17, 30));
        assert_eq!(from_profile(flat, 1.5, 1.0, &p), None);
    }

    #[test]
    fn one_end_seen_is_read_against_the_height() {
        let p = FuseParams::default();
        // Seen from behind at +axis (the near end): the roof's rear edge at 1.45 of 1.5 m.
        let rear = ends((1.45, 80), (f32::NEG_INFINITY, 0));
        assert_eq!(from_profile(rear, 1.5, 1.0, &p), Some(-1.0));
        // Seen from the front: the bonnet, 0.95 of a 1.5 m car.
        let front = ends((0.95, 80), (f32::NEG_INFINITY, 0));
        assert_eq!(from_profile(front, 1.5, 1.0, &p), Some(1.0));
        // A saloon's boot (1.15 of 1.5 m) is between: not known.
        let boot = ends((1.15, 80), (f32::NEG_INFINITY, 0));
        assert_eq!(from_profile(boot, 1.5, 1.0, &p), None);
        // Too few points at the near end to read.
        let few = ends((1.45, 2), (f32::NEG_INFINITY, 0));
        assert_eq!(from_profile(few, 1.5, 1.0, &p), None);
    }

    #[test]
    fn the_likelier_direction_follows_the_lanes() {
        let p = FuseParams::default();
        // Ahead in the sensor's lane, axis given either way: it drives ahead (+x).
        assert_eq!(likelier([20.0, 0.0], [1.0, 0.0], &p), 1.0);
        assert_eq!(likelier([20.0, 0.0], [-1.0, 0.0], &p), -1.0);
        // In the lane to the left (y 3.5 m): oncoming (-x).
        assert_eq!(likelier([20.0, 3.5], [1.0, 0.0], &p), -1.0);
        // Crossing ahead, axis along y: away from the sensor, whichever side it is on.
        assert_eq!(likelier([15.0, 4.0], [0.1, 1.0], &p), 1.0);
        assert_eq!(likelier([15.0, -4.0], [0.1, 1.0], &p), -1.0);
    }

    #[test]
    fn left_hand_traffic_mirrors_the_lanes() {
        let p = FuseParams {
            facing_oncoming_left_m: -2.0,
            ..FuseParams::default()
        };
        // The lane to the right (y -3.5 m) comes towards the sensor; the one to the left
        // and the sensor's own drive ahead (+x).
        assert_eq!(likelier([20.0, -3.5], [1.0, 0.0], &p), -1.0);
        assert_eq!(likelier([20.0, 3.5], [1.0, 0.0], &p), 1.0);
        assert_eq!(likelier([20.0, 0.0], [-1.0, 0.0], &p), -1.0);
        // Within 2 m either way is the sensor's lane.
        assert_eq!(likelier([20.0, -1.5], [1.0, 0.0], &p), 1.0);
        // Off: away from the sensor, a car ahead as one behind.
        let off = FuseParams {
            facing_oncoming_left_m: 0.0,
            ..FuseParams::default()
        };
        assert_eq!(likelier([20.0, -3.5], [1.0, 0.0], &off), 1.0);
        assert_eq!(likelier([-20.0, -3.5], [1.0, 0.0], &off), -1.0);
    }
}
