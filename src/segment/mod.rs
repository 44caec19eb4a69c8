//! LiDAR segmentation without a neural net, following the paper: crop to the camera's view,
//! recover the laser rings, remove the ground, segment each ring, merge the segments of
//! neighbouring rings into clusters, drop background structures.
//!
//! Every parameter is a physical quantity with an HDL-64E / KITTI default (see `Params`).

pub mod cluster;
pub mod fov;
pub mod ground;
pub mod rings;
#[cfg(test)]
pub mod synthetic;

use crate::api::{Box2, Class, SegmentStats};
use crate::frame::Calib;
use std::time::Instant;

/// The farthest `max_range_m` (`pipeline::Config::check` refuses more): the ground grid holds
/// 4 range bins a metre (the HDL-64E reaches 120 m).
pub const MAX_RANGE_M: f32 = 1000.0;

crate::params! {
    /// Segmentation parameters, in physical units (HDL-64E / KITTI defaults).
    pub struct Params {
        /// Height of the LiDAR above the road (KITTI: 1.73 m). Seeds the ground search only:
        /// the ground itself is followed outwards cell by cell, so slopes and curbs are handled.
        pub sensor_height_m: f32 = 1.73,
        /// Points nearer than this (the ego vehicle) are ignored.
        pub min_range_m: f32 = 2.0,
        /// Points farther than this are ignored.
        pub max_range_m: f32 = 80.0,
        /// Steepest road grade followed by the ground search (10 deg ~ an 18% ramp).
        pub max_ground_slope_deg: f32 = 10.0,
        /// Points up to this height above the local ground are ground (road texture, curb
        /// edges).
        pub ground_thickness_m: f32 = 0.15,
        /// Width of the ground grid's azimuth sectors.
        pub ground_sector_deg: f32 = 2.0,
        /// Vertical noise of the HDL-64E (~2 cm) with margin, allowed on top of the grade.
        pub ground_noise_m: f32 = 0.05,
        /// Longest stretch over which the ground may climb at the steepest grade without a
        /// return in between (behind an occluder the next return may be far).
        pub ground_max_gap_m: f32 = 5.0,
        /// ... and over at most this for a sector's first climb from the seed under the sensor
        /// (0.4 m at 10 deg): where a vehicle beside the sensor hides the near road, its
        /// underside is the sector's first return in view and must not pass for ground.
        pub ground_seed_gap_m: f32 = 2.0,
        /// Most a cell's ground may stand above that of the sectors beside it (a curb is
        /// ~0.15 m).
        pub ground_step_m: f32 = 0.2,
        /// A cell whose returns within this range of its lowest one rise more than
        /// `ground_face_height_m` holds a vertical face ...
        pub ground_face_range_m: f32 = 0.5,
        /// ... (the rise that makes a face) ...
        pub ground_face_height_m: f32 = 0.2,
        /// ... and its foot is ground only within this of the ground before it.
        pub ground_face_step_m: f32 = 0.12,
        /// Two neighbouring returns belong to one object when closer than
        /// `link_distance_m + link_distance_per_m * range`: the beams spread with range.
        pub link_distance_m: f32 = 0.45,
        /// See `link_distance_m`.
        pub link_distance_per_m: f32 = 0.012,
        /// A cluster needs this many points (a third of the objects under 25 px tall have
        /// fewer than 10 returns, so this stays low).
        pub min_points: usize = 5,
        /// Kept clusters reach at least this high above the local ground.
        pub min_height_m: f32 = 0.4,
        /// Kept clusters reach at most this high (taller is a building, tree or pole).
        pub max_height_m: f32 = 3.2,
        /// The bottom of a kept cluster lies at most this above the ground (higher is a
        /// canopy or a sign).
        pub max_floor_gap_m: f32 = 1.2,
        /// Longest horizontal side of a kept cluster (a car is ~4.5 m; walls and hedges are
        /// longer).
        pub max_length_m: f32 = 7.5,
        /// Shortest longest-horizontal-side of a kept cluster: a single column of returns (a
        /// pole, a strip of wall seen edge-on) is no road user; a person is 0.3 m or more.
        pub min_footprint_m: f32 = 0.2,
        /// A cluster "looks like a road user" when its bottom is within this of the ground ...
        pub plausible_floor_gap_m: f32 = 0.6,
        /// ... and it reaches this high (a car's body seen past an occluder still does; a curb
        /// or a low bush does not): the region planner keeps those first when pixels are short.
        pub plausible_min_height_m: f32 = 0.5,
        /// The tallest car, pedestrian or cyclist. Taller kept clusters (vans, trucks, hedges,
        /// walls, trees) are the first the region planner leaves out when pixels are short.
        pub road_user_max_height_m: f32 = 2.0,
        /// Clusters removed as too big are cut again with the link distance times this (a
        /// person against a wall parts from it).
        pub resplit_factor: f32 = 0.5,
    }
}

/// Index of a point in the input cloud (and of its point label).
#[repr(transparent)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct CloudIdx(pub u32);

/// Index of a point in `Segmentation::view`.
#[repr(transparent)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct ViewIdx(pub u32);

/// Index of a kept cluster in `Segmentation::clusters` (an object's `clusters`, a ROI's
/// `cluster` on the wire).
#[repr(transparent)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct ClusterId(pub u32);

impl CloudIdx {
    pub fn get(self) -> usize {
        self.0 as usize
    }
}

impl ViewIdx {
    pub fn get(self) -> usize {
        self.0 as usize
    }
}

impl ClusterId {
    pub fn get(self) -> usize {
        self.0 as usize
    }
}

/// A point inside the camera's view.
#[derive(Debug, Clone, Copy, Default)]
pub struct ViewPoint {
    pub idx: CloudIdx,
    pub x: f32,
    pub y: f32,
    pub z: f32,
    /// Horizontal range from the sensor.
    pub range: f32,
    /// Azimuth (radians, 0 = forward, positive to the left).
    pub azimuth: f32,
    pub ring: u16,
    /// Removed as ground (set by the ground stage).
    pub ground: bool,
    /// Image pixel.
    pub u: f32,
    pub v: f32,
    /// The return's reflectance as the scan gives it (KITTI: 0-1).
    pub reflectance: f32,
}

/// One object candidate: a connected set of non-ground points.
#[derive(Debug, Clone)]
pub struct Cluster {
    pub points: Vec<CloudIdx>,
    pub view_points: Vec<ViewIdx>,
    pub min: [f32; 3],
    pub max: [f32; 3],
    /// Local ground height under the cluster.
    pub ground_z: f32,
    /// Nearest horizontal range of any point.
    pub distance: f32,
    /// The tight image box of the points (each one pixel wide), clipped to the image.
    pub image_box: Box2,
}

/// How much a kept cluster looks like a car, pedestrian or cyclist, lowest first (the region
/// planner's order for leaving ROIs out when pixels are short).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Priority {
    /// Taller than any car, pedestrian or cyclist: a van, truck, or a structure.
    Tall = 0,
    /// Road-user height, but floating or low: a fragment (a car's windows), a bush, a curb.
    Fragment = 1,
    /// Stands on the ground and reaches road-user height.
    RoadUser = 2,
}

impl Cluster {
    pub fn priority(&self, p: &Params) -> Priority {
        let h = self.height_above_ground();
        if h > p.road_user_max_height_m {
            Priority::Tall
        } else if self.min[2] - self.ground_z <= p.plausible_floor_gap_m
            && h >= p.plausible_min_height_m
        {
            Priority::RoadUser
        } else {
            Priority::Fragment
        }
    }

    pub fn height_above_ground(&self) -> f32 {
        self.max[2] - self.ground_z
    }
    pub fn length(&self) -> f32 {
        (self.max[0] - self.min[0]).max(self.max[1] - self.min[1])
    }
    /// The diagonal of the footprint's box: a thin face's length at any angle.
    pub fn footprint_diagonal(&self) -> f32 {
        (self.max[0] - self.min[0]).hypot(self.max[1] - self.min[1])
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
    /// Kept clusters (road-user candidates), nearest first.
    pub clusters: Vec<Cluster>,
    /// Clusters removed as background (their view points).
    pub background: Vec<ViewIdx>,
    /// The part of `background` removed for too few returns or too little height, before any
    /// oversized cluster was cut again: where a far road user's few returns would be.
    pub sparse: Vec<ViewIdx>,
    pub stats: SegmentStats,
    pub times: StageTimes,
    pub ground_model: ground::GroundGrid,
    /// Every return in view has a reflectance within 0-1, KITTI's scale (another sensor's
    /// intensities, 0-255 say, mean nothing to the rules chosen on it).
    pub unit_reflectance: bool,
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
    // Rings and the view crop share one pass over the scan: `rings` reports 0 and `fov` the
    // pass.
    let (view, n_rings) = fov::crop_with_rings(points, calib, width, height, p);
    let t_fov = ms(t);
    let t_rings = 0.0;

    let t = Instant::now();
    let mut view = view;
    let ground_model = ground::remove_ground(&mut view, p);
    let t_ground = ms(t);

    let t = Instant::now();
    let (clusters, background, sparse, n_found) =
        clusters(&view, &ground_model, n_rings, (width, height), p);
    let t_clusters = ms(t);

    let stats = SegmentStats {
        points: points.len() as u32,
        points_in_view: view.len() as u32,
        rings: n_rings as u32,
        ground_points: view.iter().filter(|vp| vp.ground).count() as u32,
        clusters_found: n_found as u32,
        clusters_kept: clusters.len() as u32,
    };
    let unit_reflectance = view.iter().all(|vp| (0.0..=1.0).contains(&vp.reflectance));
    Segmentation {
        unit_reflectance,
        view,
        clusters,
        background,
        sparse,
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

/// The kept clusters (nearest first), the background's points, its sparse part
/// (`Segmentation::sparse`) and how many components were found, the oversized ones cut again
/// included.
fn clusters(
    view: &[ViewPoint],
    ground_model: &ground::GroundGrid,
    n_rings: usize,
    image: (u32, u32),
    p: &Params,
) -> (Vec<Cluster>, Vec<ViewIdx>, Vec<ViewIdx>, usize) {
    let ring_order = cluster::RingOrder::non_ground(view, n_rings);
    let found = cluster::components(view, &ring_order, p);
    let mut n_found = found.len();
    let cluster::Filtered {
        kept: mut clusters,
        mut background,
        oversized,
        sparse,
    } = cluster::filter(&found, view, ground_model, image, p);
    // A person against a wall, or a car against a hedge, is joined to it and the whole is too
    // big. Cut what was too big again with half the link distance: the gap between a road user
    // and a wall is wider than the spacing of returns on either, so they part and the wall
    // stays whole (and is dropped again).
    if !oversized.is_empty() {
        let mut keep = vec![false; view.len()];
        for &i in &oversized {
            keep[i.get()] = true;
        }
        let tight = Params {
            link_distance_m: p.link_distance_m * p.resplit_factor,
            link_distance_per_m: p.link_distance_per_m * p.resplit_factor,
            ..p.clone()
        };
        let again = cluster::components(view, &ring_order.subset(&keep), &tight);
        n_found += again.len();
        let more = cluster::filter(&again, view, ground_model, image, p);
        clusters.extend(more.kept);
        background.extend(more.background);
        background.extend(more.oversized);
        clusters.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    }
    (clusters, background, sparse, n_found)
}

impl Segmentation {
    /// Keeps the `max` nearest clusters; the farther ones become background.
    pub fn keep_nearest(&mut self, max: usize) {
        if self.clusters.len() <= max {
            return;
        }
        for c in self.clusters.split_off(max) {
            self.background.extend(c.view_points);
        }
        self.stats.clusters_kept = self.clusters.len() as u32;
    }

    /// The view point `i`.
    pub fn at(&self, i: ViewIdx) -> &ViewPoint {
        &self.view[i.get()]
    }

    /// The kept cluster `id`.
    pub fn cluster(&self, id: ClusterId) -> &Cluster {
        &self.clusters[id.get()]
    }

    /// The kept clusters with their ids.
    pub fn clusters_by_id(&self) -> impl Iterator<Item = (ClusterId, &Cluster)> {
        self.clusters
            .iter()
            .enumerate()
            .map(|(i, c)| (ClusterId(i as u32), c))
    }

    /// Per-point labels for the whole cloud from segmentation alone: ground, background,
    /// obstacle (every kept cluster). Fusion then overwrites the clusters' points with classes.
    pub fn base_labels(&self, n_points: usize) -> Vec<Class> {
        let mut labels = vec![Class::None; n_points];
        for vp in self.view.iter().filter(|vp| vp.ground) {
            labels[vp.idx.get()] = Class::Ground;
        }
        for &i in &self.background {
            labels[self.at(i).idx.get()] = Class::Background;
        }
        for c in &self.clusters {
            for &i in &c.points {
                labels[i.get()] = Class::Obstacle;
            }
        }
        labels
    }
}

/// atan2 to about 2e-6 rad at a fraction of libm's cost: it runs once per point in view.
/// Branch-free (selects only), so a loop over a group of returns runs it in SIMD lanes.
#[inline]
#[allow(clippy::excessive_precision)]
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, PI};
    let ax = x.abs();
    let ay = y.abs();
    let mx = ax.max(ay);
    // NaN when mx is 0, replaced by 0 at the end.
    let a = ax.min(ay) / mx;
    let s = a * a;
    // Minimax odd polynomial of degree 11 for atan on [0, 1]: |error| <= 1.7e-6 rad.
    let p = 0.052_653_32 + s * -0.011_721_20;
    let p = -0.116_432_87 + s * p;
    let p = 0.193_543_46 + s * p;
    let p = -0.332_623_47 + s * p;
    let p = 0.999_977_26 + s * p;
    let r = a * p;
    let r = if ay > ax { FRAC_PI_2 - r } else { r };
    let r = if x < 0.0 { PI - r } else { r };
    let r = if y < 0.0 { -r } else { r };
    if mx == 0.0 {
        0.0
    } else {
        r
    }
}

#[cfg(test)]
mod tests;
