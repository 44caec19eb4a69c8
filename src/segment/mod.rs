//! LiDAR segmentation without a neural net, following the paper: crop to the camera's view,
//! recover the laser rings, remove the ground, segment each ring, merge the segments of
//! neighbouring rings into clusters, drop background structures.
//!
//! Every parameter is a physical quantity with an HDL-64E / KITTI default (see `Params`).

pub mod cluster;
pub mod fov;
pub mod ground;
pub mod rings;

use crate::api::{label, SegmentStats};
use crate::frame::Calib;
use std::time::Instant;

/// Segmentation parameters, in physical units.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Height of the LiDAR above the road (KITTI: 1.73 m). Seeds the ground search only: the
    /// ground itself is followed outwards cell by cell, so slopes and curbs are handled.
    pub sensor_height_m: f32,
    /// Points nearer than this (the ego vehicle) or farther than `max_range_m` are ignored.
    pub min_range_m: f32,
    pub max_range_m: f32,
    /// Steepest road grade followed by the ground search (10 deg ~ an 18% ramp).
    pub max_ground_slope_deg: f32,
    /// Points up to this height above the local ground are ground (road texture, curbs ~0.15 m).
    pub ground_thickness_m: f32,
    /// Width of the ground grid's azimuth sectors.
    pub ground_sector_deg: f32,
    /// Two neighbouring returns belong to one object when closer than
    /// `link_distance_m + link_distance_per_m * range`: the beams spread with range.
    pub link_distance_m: f32,
    pub link_distance_per_m: f32,
    /// A cluster needs this many points (the study: a third of the objects under 25 px tall
    /// have fewer than 10 returns, so this stays low).
    pub min_points: usize,
    /// Kept clusters reach at least `min_height_m` above the local ground and at most
    /// `max_height_m` (taller is a building, tree or pole), and their bottom lies at most
    /// `max_floor_gap_m` above it (higher is a canopy or a sign).
    pub min_height_m: f32,
    pub max_height_m: f32,
    pub max_floor_gap_m: f32,
    /// Longest horizontal side of a kept cluster (a car is ~4.5 m; walls and hedges are longer).
    pub max_length_m: f32,
    /// A cluster "looks like a road user" when it stands on the ground (bottom within this of
    /// it) and reaches this high: the region planner keeps those first when pixels are short.
    pub plausible_floor_gap_m: f32,
    pub plausible_min_height_m: f32,
    /// Clusters removed as too big are cut again with the link distance times this.
    pub resplit_factor: f32,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            sensor_height_m: 1.73,
            min_range_m: 2.0,
            max_range_m: 80.0,
            max_ground_slope_deg: 10.0,
            ground_thickness_m: 0.2,
            ground_sector_deg: 2.0,
            link_distance_m: 0.45,
            link_distance_per_m: 0.012,
            min_points: 5,
            min_height_m: 0.4,
            max_height_m: 3.2,
            max_floor_gap_m: 1.2,
            max_length_m: 7.5,
            plausible_floor_gap_m: 0.6,
            plausible_min_height_m: 0.8,
            resplit_factor: 0.5,
        }
    }
}

/// A point inside the camera's view.
#[derive(Debug, Clone, Copy, Default)]
pub struct ViewPoint {
    /// Index into the input cloud.
    pub idx: u32,
    pub x: f32,
    pub y: f32,
    pub z: f32,
    /// Horizontal range from the sensor.
    pub range: f32,
    /// Azimuth (radians, 0 = forward, positive to the left).
    pub azimuth: f32,
    pub ring: u16,
    /// Image pixel.
    pub u: f32,
    pub v: f32,
}

/// One object candidate: a connected set of non-ground points.
#[derive(Debug, Clone)]
pub struct Cluster {
    /// Indices into the input cloud.
    pub points: Vec<u32>,
    /// Indices into `Segmentation::view`.
    pub view_points: Vec<u32>,
    pub min: [f32; 3],
    pub max: [f32; 3],
    /// Local ground height under the cluster.
    pub ground_z: f32,
    /// Nearest horizontal range of any point.
    pub distance: f32,
    /// Image bounds of the points `[u_min, v_min, u_max, v_max]`.
    pub image_box: [f32; 4],
}

impl Cluster {
    pub fn height_above_ground(&self) -> f32 {
        self.max[2] - self.ground_z
    }
    pub fn length(&self) -> f32 {
        (self.max[0] - self.min[0]).max(self.max[1] - self.min[1])
    }
}

#[derive(Debug, Clone, Default)]
pub struct StageTimes {
    pub fov: f64,
    pub rings: f64,
    pub ground: f64,
    pub clusters: f64,
}

#[derive(Debug, Clone, Default)]
pub struct Segmentation {
    pub view: Vec<ViewPoint>,
    /// Per view point: is it ground?
    pub ground: Vec<bool>,
    /// Kept clusters (road-user candidates).
    pub clusters: Vec<Cluster>,
    /// Clusters removed as background (their view points).
    pub background: Vec<u32>,
    pub stats: SegmentStats,
    pub times: StageTimes,
    pub ground_model: ground::GroundGrid,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Runs the whole segmentation on one scan.
pub fn segment(
    points: &[[f32; 4]],
    calib: &Calib,
    width: u32,
    height: u32,
    p: &Params,
) -> Segmentation {
    let t = Instant::now();
    let rings = rings::recover_rings(points);
    let t_rings = ms(t);

    let t = Instant::now();
    let view = fov::crop(points, &rings.ring, calib, width, height, p);
    let t_fov = ms(t);

    let t = Instant::now();
    let (ground_model, ground) = ground::remove_ground(&view, p);
    let t_ground = ms(t);

    let t = Instant::now();
    let found = cluster::cluster(&view, &ground, rings.count, p);
    let mut n_found = found.len();
    let (mut clusters, mut background, oversized) = cluster::filter(found, &view, &ground_model, p);
    // A person against a wall, or a car against a hedge, is joined to it and the whole is too
    // big. Cut what was too big again with half the link distance: the gap between a road user
    // and a wall is wider than the spacing of returns on either, so they part and the wall
    // stays whole (and is dropped again).
    if !oversized.is_empty() {
        let mut exclude = vec![true; view.len()];
        for &i in &oversized {
            exclude[i as usize] = false;
        }
        let tight = Params {
            link_distance_m: p.link_distance_m * p.resplit_factor,
            link_distance_per_m: p.link_distance_per_m * p.resplit_factor,
            ..p.clone()
        };
        let again = cluster::cluster(&view, &exclude, rings.count, &tight);
        n_found += again.len();
        let (more, bg, still_big) = cluster::filter(again, &view, &ground_model, p);
        clusters.extend(more);
        background.extend(bg);
        background.extend(still_big);
        clusters.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    }
    let t_clusters = ms(t);

    let stats = SegmentStats {
        points: points.len() as u32,
        points_in_view: view.len() as u32,
        rings: rings.count as u32,
        ground_points: ground.iter().filter(|g| **g).count() as u32,
        clusters_found: n_found as u32,
        clusters_kept: clusters.len() as u32,
    };
    Segmentation {
        view,
        ground,
        clusters,
        background,
        stats,
        times: StageTimes {
            fov: t_fov,
            rings: t_rings,
            ground: t_ground,
            clusters: t_clusters,
        },
        ground_model,
    }
}

impl Segmentation {
    /// Per-point labels for the whole cloud from segmentation alone: ground, background,
    /// obstacle (every kept cluster). Fusion then overwrites the clusters' points with classes.
    pub fn base_labels(&self, n_points: usize) -> Vec<u8> {
        let mut labels = vec![label::NONE; n_points];
        for (vp, g) in self.view.iter().zip(&self.ground) {
            if *g {
                labels[vp.idx as usize] = label::GROUND;
            }
        }
        for &i in &self.background {
            labels[self.view[i as usize].idx as usize] = label::BACKGROUND;
        }
        for c in &self.clusters {
            for &i in &c.points {
                labels[i as usize] = label::OBSTACLE;
            }
        }
        labels
    }
}

/// atan2 to about 1e-5 rad at a fraction of libm's cost: it runs once per point in view.
#[inline]
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, PI};
    let ax = x.abs();
    let ay = y.abs();
    let mx = ax.max(ay);
    if mx == 0.0 {
        return 0.0;
    }
    let a = ax.min(ay) / mx;
    let s = a * a;
    // Abramowitz & Stegun 4.4.49: |error| <= 2e-8 on [0, 1] (f32 rounding dominates).
    let p = -0.016_165_737 + s * 0.002_866_226;
    let p = 0.042_909_614 + s * p;
    let p = -0.075_289_64 + s * p;
    let p = 0.106_562_64 + s * p;
    let p = -0.142_088_99 + s * p;
    let p = 0.199_935_51 + s * p;
    let p = -0.333_331_45 + s * p;
    let mut r = a + a * s * p;
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 {
        -r
    } else {
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_atan2_is_accurate() {
        let mut worst = 0.0f32;
        for i in 0..3600 {
            let a = (i as f32 / 10.0 - 180.0).to_radians();
            for r in [0.5f32, 10.0, 80.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                worst = worst.max((fast_atan2(y, x) - y.atan2(x)).abs());
            }
        }
        assert!(worst < 2e-5, "worst error {worst}");
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
    }
}
