//! Fusion: detections x clusters -> objects, and a label for every point.
//!
//! - Gating (R-YOLO default): a detection survives when its IoU with some cluster's box, or
//!   its intersection over the smaller of the two boxes, is at least 0.5. The projected box of
//!   a cluster is shorter than the object, so "inside the ROI" would throw true detections away.
//!   A far road user too thinly seen to cluster passes on the LiDAR's ground instead (`far`).
//! - Matching, best detection first: the clusters whose box lies mostly inside the detection
//!   are candidates; the one overlapping it most sets the depth, and the other candidates within
//!   the class's length of that depth join it. One detection over several over-segmented
//!   clusters becomes one object (the paper's Fig. 5 -> Fig. 6).
//! - The LiDAR corrects the camera where the COCO model is weak: a bicycle detection joins the
//!   person riding it (union box), and a "person" whose cluster is long on the ground is a
//!   cyclist.
//! - Verification (gated runs): each score moves in log-odds with the LiDAR's agreement with
//!   the class (box height at the points' depth, the points' top; a person's points may not
//!   be retroreflective); a detection left with no points of its own (all taken by better
//!   ones) is contradicted.
//! - Occluded sides of cars go out to the completed 3D box (`hidden`); every object gets
//!   KITTI's truncation and occlusion (`visibility`).
//! - Clusters no detection explains are reported as `obstacle`s: never dropped.

use crate::api::{Box2, Box3d, Class, ImageSize, Object, Source};
use crate::class::CocoClass;
use crate::detect::RawDetection;
use crate::frame::Calib;
use crate::segment::{Cluster, Segmentation, ViewIdx, ViewPoint};

pub mod far;
mod hidden;
mod visibility;

crate::params! {
    /// Fusion parameters: the gate, matching, the LiDAR's class rules and the class priors
    /// used to complete partly seen boxes (KITTI means).
    pub struct FuseParams {
        /// A detection passes the gate when its IoU with some cluster's box reaches this ...
        pub gate_iou: f32 = 0.5,
        /// ... or its intersection over the smaller of the two boxes does.
        pub gate_ios: f32 = 0.5,
        /// A cluster is a candidate for a detection when this share of its box is inside it.
        pub cover: f32 = 0.5,
        /// A detection no cluster's box matches (gate, cover) takes, and passes the gate on,
        /// a cluster with this share of its points inside its box, when no better-ranked
        /// object took a point there (0: off). A far car merged with a neighbour into one
        /// cluster is a strip of a few rings that only partly overlaps its box.
        pub gate_point_share: f32 = 0.3,
        /// A view point belongs to a detection when it projects within this many pixels of
        /// the box.
        pub box_tolerance_px: f32 = 1.0,
        /// Points this far nearer than the object's nearest point still join it (beam
        /// noise, a mirror).
        pub depth_slack_m: f32 = 0.5,
        /// How far behind its nearest point a pedestrian's points may lie.
        pub pedestrian_depth_m: f32 = 1.0,
        /// How far behind its nearest point a cyclist's points may lie.
        pub cyclist_depth_m: f32 = 2.0,
        /// How far behind its nearest point a car's points may lie.
        pub car_depth_m: f32 = 4.5,
        /// How far behind its nearest point a truck's or bus's points may lie.
        pub truck_depth_m: f32 = 10.0,
        /// How far behind its nearest point any other object's points may lie.
        pub other_depth_m: f32 = 2.5,
        /// A person box covering this share of a bicycle box (intersection over the smaller)
        /// is its rider ...
        pub rider_ios: f32 = 0.3,
        /// ... when it is centred over the bicycle (a rider sits between the wheels) and its
        /// top stands above the bicycle box's by at least this share of the bicycle box's
        /// height (a rider's head is 0.4 m or more over a ~1.1 m bicycle; a lower "person" is
        /// a part of the bicycle or something parked beside it).
        pub rider_above_share: f32 = 0.35,
        /// A bicycle detection with no person box on it is a cyclist only when its points
        /// reach this high above the ground (a bicycle stands ~1.1 m, a rider's head ~1.6 m);
        /// else it is a bicycle.
        pub rider_min_height_m: f32 = 1.35,
        /// A person whose footprint is at least this long (metres) rides a bicycle ...
        pub cyclist_min_length_m: f32 = 1.1,
        /// ... and at most this long (a bicycle is 1.6-1.9 m; longer is two people, one
        /// behind the other) ...
        pub cyclist_max_length_m: f32 = 2.2,
        /// ... when the long side runs within acos(this) of the line of sight ...
        pub cyclist_radial_cos: f32 = 0.7,
        /// ... or the image box is at least this wide for its height (seen from the side).
        pub cyclist_min_aspect: f32 = 0.9,
        /// A footprint thinner than this is one face seen: if it runs across the line of sight
        /// it is the object's back or front, not its side (classes without a size prior).
        pub thin_face_m: f32 = 0.4,
        /// A seen side longer than the class's typical width by this much is its length; when
        /// neither is, the side nearer the line of sight is.
        pub length_margin_m: f32 = 0.4,
        /// A face runs across the line of sight when its direction's cosine with the ray is
        /// under this.
        pub across_ray_cos: f32 = 0.5,
        /// Complete partially seen objects to the class's typical size, away from the sensor.
        pub complete_boxes: bool = true,
        /// Typical car length ...
        pub car_length_m: f32 = 3.9,
        /// ... and width.
        pub car_width_m: f32 = 1.6,
        /// Typical pedestrian length (along the heading) ...
        pub pedestrian_length_m: f32 = 0.8,
        /// ... and width.
        pub pedestrian_width_m: f32 = 0.6,
        /// Typical cyclist length ...
        pub cyclist_length_m: f32 = 1.76,
        /// ... and width.
        pub cyclist_width_m: f32 = 0.6,
        /// Weigh each detection by the LiDAR's agreement with its class (gated runs): the
        /// object's score is the camera's moved in log-odds, up where its points and box agree
        /// with the class, down where they contradict it.
        pub verify: bool = true,
        /// When verifying, the detector reports down to this score, so that a detection the
        /// LiDAR supports can rise above the request's threshold.
        pub verify_floor: f32 = 0.05,
        /// Log-odds added to a detection the LiDAR supports ...
        pub support_logit: f32 = 1.0,
        /// ... and taken from one it contradicts.
        pub contradict_logit: f32 = 3.0,
        /// Typical car height (KITTI mean) ...
        pub car_height_m: f32 = 1.53,
        /// ... pedestrian height ...
        pub pedestrian_height_m: f32 = 1.76,
        /// ... and cyclist height, rider included.
        pub cyclist_height_m: f32 = 1.74,
        /// The image box's height at the points' depth (pixels x depth / focal length) below
        /// this share of the class's typical height contradicts it (a 20 px "car" at 8 m) ...
        pub min_box_height_ratio: f32 = 0.6,
        /// ... and above this share too (a "car" box over a building's points).
        pub max_box_height_ratio: f32 = 1.7,
        /// Points whose top stands less than this above the ground contradict a pedestrian or
        /// cyclist (a walking child's head is higher).
        pub person_min_height_m: f32 = 1.0,
        /// Points whose median reflectance is above this contradict a pedestrian or cyclist:
        /// skin and clothes reflect diffusely, while the retroreflectors of road posts, signs
        /// and plates return near full scale (KITTI reflectance runs 0-1; off: above 1; a scan
        /// with a return outside 0-1 is on another scale, and the cue is skipped).
        pub person_max_reflectance: f32 = 0.5,
        /// Points reaching higher than this above the ground contradict a car, pedestrian or
        /// cyclist (vans, trucks, poles, trees), as does a box reaching the image's top row
        /// where that row lies higher at the points' depth.
        pub road_user_max_height_m: f32 = 2.3,
        /// A box whose top is within this many pixels of the image's top row reaches it
        /// (detector boxes land a few pixels off an edge).
        pub top_edge_px: f32 = 4.0,
        /// The LiDAR supports a class when the box height at the points' depth and the points'
        /// top are both within this factor of the class's typical height.
        pub support_height_factor: f32 = 1.33,
        /// ... and, for a car, when the box is at least this share of the car's typical width
        /// at the points' depth (1.28 m: a car is narrowest from behind, 1.4 m or more, less a
        /// small box's ~10%); a narrower box is a part of a car, or not one, and is not lifted.
        pub support_min_car_width_ratio: f32 = 0.8,
        /// Keep a car, pedestrian or cyclist detection the gate refuses when it is a far road
        /// user the camera alone sees (gated runs): far by its box height, standing on the
        /// LiDAR's ground at that depth, not on a nearer return. It keeps the camera's score
        /// (off: one more small object found on fold b, one more false one on fold a; README).
        pub far_camera: bool = false,
        /// Nearer than this (the depth the box height gives for the class's typical height),
        /// a road user leaves a cluster: objects 25 px and taller have 13 returns or more.
        pub far_min_depth_m: f32 = 40.0,
        /// The depth by box height and the depth where the ray through the box's bottom meets
        /// the ground agree within this factor (class heights vary ~10%, a far box's height
        /// and bottom row ~10% each) ...
        pub far_depth_ratio: f32 = 1.25,
        /// ... and at most this share of the returns inside the box lie nearer than that depth
        /// (divided by the factor): more, and the box is on a nearer thing.
        pub far_occluded_share: f32 = 0.5,
        /// Move a side of a car's image box that a nearer cluster covers out to where its
        /// completed 3D box's projection ends, within the occluder: the detector boxes what it
        /// sees, a labeller the whole car.
        pub hidden_sides: bool = true,
        /// A cluster occludes an object when its nearest point is at least this much nearer
        /// than the object's ...
        pub occluder_margin_m: f32 = 1.0,
        /// ... and its image box reaches within this many pixels of the side (a LiDAR cluster's
        /// box is tight on its returns, 1-3 px apart across the image).
        pub occluder_tolerance_px: f32 = 4.0,
        /// An object is partly occluded (KITTI 1) when at least this share of the non-ground
        /// returns inside its image box lie `occluder_margin_m` or more nearer than its
        /// nearest point (below it, a few returns at a neighbour's edge: visible, 0) ...
        pub partly_occluded_share: f32 = 0.03,
        /// ... and largely occluded (KITTI 2) when at least this share does: most of what
        /// the box holds is in front of the object.
        pub largely_occluded_share: f32 = 0.5,
    }
}

impl FuseParams {
    /// Whether a detection's box passes the LiDAR gate: its IoU with some cluster's box, or
    /// its intersection over the smaller of the two, reaches the gate's.
    pub fn gates(&self, b: &Box2, clusters: &[Cluster]) -> bool {
        clusters
            .iter()
            .any(|c| b.iou(&c.image_box) >= self.gate_iou || b.ios(&c.image_box) >= self.gate_ios)
    }

    /// ... or, failing that, the box holds `gate_point_share` of some cluster's points.
    pub fn gates_by_points(&self, b: &Box2, seg: &Segmentation) -> bool {
        self.point_share_matches(b, seg).next().is_some()
    }

    /// The clusters with `gate_point_share` of their points inside `b` (none when it is 0).
    fn point_share_matches<'a>(
        &'a self,
        b: &'a Box2,
        seg: &'a Segmentation,
    ) -> impl Iterator<Item = usize> + 'a {
        let on = self.gate_point_share > 0.0;
        seg.clusters
            .iter()
            .enumerate()
            .filter(move |(_, c)| on && self.share_inside(c, b, seg) >= self.gate_point_share)
            .map(|(i, _)| i)
    }

    /// Does view point `vp` project into `b` (within `box_tolerance_px`)?
    fn in_box(&self, vp: &ViewPoint, b: &Box2) -> bool {
        b.contains(vp.u, vp.v, self.box_tolerance_px)
    }

    /// The share of cluster `c`'s points that project into `b`.
    fn share_inside(&self, c: &Cluster, b: &Box2, seg: &Segmentation) -> f32 {
        if c.image_box.intersection(b) <= 0.0 || c.view_points.is_empty() {
            return 0.0;
        }
        let inside = c
            .view_points
            .iter()
            .filter(|&&vi| self.in_box(seg.at(vi), b))
            .count();
        inside as f32 / c.view_points.len() as f32
    }

    /// Typical (length, width) of a class, for box completion; `None` where sizes vary too
    /// much to complete.
    fn prior(&self, class: Class) -> Option<(f32, f32)> {
        match class {
            Class::Car => Some((self.car_length_m, self.car_width_m)),
            Class::Pedestrian => Some((self.pedestrian_length_m, self.pedestrian_width_m)),
            Class::Cyclist => Some((self.cyclist_length_m, self.cyclist_width_m)),
            _ => None,
        }
    }

    /// Typical height of a class the LiDAR verifies; `None` for the others.
    pub fn typical_height(&self, class: Class) -> Option<f32> {
        match class {
            Class::Car => Some(self.car_height_m),
            Class::Pedestrian => Some(self.pedestrian_height_m),
            Class::Cyclist => Some(self.cyclist_height_m),
            _ => None,
        }
    }

    /// How far behind the nearest matched point another may lie and still be the same
    /// object.
    fn depth_tolerance(&self, class: Class) -> f32 {
        match class {
            Class::Pedestrian => self.pedestrian_depth_m,
            Class::Cyclist => self.cyclist_depth_m,
            Class::Car => self.car_depth_m,
            Class::Truck => self.truck_depth_m,
            _ => self.other_depth_m,
        }
    }
}

/// What fusion works on: the detections after NMS (image pixels) and the segmentation they
/// are matched to.
pub struct FuseInput<'a> {
    pub detections: &'a [RawDetection],
    pub seg: &'a Segmentation,
    pub calib: &'a Calib,
    /// Points in the input cloud (the length of the per-point labels).
    pub n_points: usize,
    /// Keep only detections that overlap a cluster, and (with `FuseParams::verify`) weigh
    /// their scores by the LiDAR's agreement.
    pub gate: bool,
    /// Objects from detections scoring below this after verification are dropped, their
    /// points left to other detections or obstacles.
    pub score_threshold: f32,
    /// Image size, pixels: a box touching the top or bottom edge is cut, and its height says
    /// nothing of the object's; a 3D box reaching past the sides is truncated.
    pub image: ImageSize,
    /// What is left of a partly claimed cluster stays an obstacle when it has this many
    /// points (segmentation's `min_points`).
    pub min_points: usize,
}

impl FuseInput<'_> {
    /// Does `b` touch the image's top or bottom edge (the object is cut there, and the box's
    /// height says nothing of its own)? Strict (1 px), unlike `top_edge_px`: a box stopping a
    /// few pixels short of an edge keeps the box-height cue, which refutes tall "cars".
    fn cut_vertically(&self, b: &Box2) -> bool {
        b.y1 <= 1.0 || b.y2 >= self.image.height as f32 - 1.0
    }

    /// How high above `ground_z` an object whose box `b` reaches the image's top row (within
    /// `tol` pixels) stands at least: the height of the box's top row at the depth of its
    /// points' mean `cam` (rectified camera frame), the object rising past what the camera
    /// sees. `None` when `b` stops below the top row.
    fn height_past_the_top(&self, b: &Box2, tol: f32, cam: [f32; 3], ground_z: f32) -> Option<f32> {
        if b.y1 > tol || cam[2] <= 0.0 {
            return None;
        }
        let p2 = &self.calib.p2;
        let (fy, cy, t1, t3) = (p2[(1, 1)], p2[(1, 2)], p2[(1, 3)], p2[(2, 3)]);
        // Row v at depth z: (fy y + cy z + t1) / (z + t3) = v.
        let (v, z) = (b.y1.max(0.0) as f64, cam[2] as f64);
        let y = (v * (z + t3) - cy * z - t1) / fy;
        Some(self.calib.cam_to_velo([cam[0], y as f32, cam[2]])[2] - ground_z)
    }
}

/// Output of fusion.
pub struct Fused {
    pub objects: Vec<Object>,
    pub labels: Vec<Class>,
}

/// Which points and clusters objects have taken so far.
struct Claims {
    /// Per view point.
    used: Vec<bool>,
    /// Per cluster: taken whole by an object.
    whole: Vec<bool>,
}

/// A detection as fusion weighs it: its class may differ from its COCO class's (a bicycle
/// joined with its rider is a cyclist).
#[derive(Debug, Clone)]
struct Candidate {
    bbox: Box2,
    score: f32,
    coco: CocoClass,
    class: Class,
    /// Passed on the LiDAR's ground, not a cluster (`far`): it has no points to claim.
    far: bool,
}

impl Candidate {
    fn of(d: &RawDetection) -> Candidate {
        Candidate {
            bbox: d.bbox,
            score: d.score,
            coco: d.coco,
            class: d.class(),
            far: false,
        }
    }

    /// The object's `class` name: the COCO name for other classes.
    fn name(&self) -> &'static str {
        if self.class == self.coco.class() {
            self.coco.wire_name()
        } else {
            self.class.name()
        }
    }

    /// A bicycle no person box was joined with.
    fn lone_bicycle(&self) -> bool {
        self.coco == CocoClass::BICYCLE && self.class != Class::Cyclist
    }
}

/// The clusters and points one detection takes.
struct Claim {
    members: Vec<u32>,
    /// The members taken whole.
    whole: Vec<u32>,
    points: Vec<ViewIdx>,
}

impl Claims {
    /// Marks the claim's points and whole clusters taken, and labels its points `class`.
    fn take(&mut self, claim: &Claim, class: Class, seg: &Segmentation, labels: &mut [Class]) {
        for &vi in &claim.points {
            self.used[vi.get()] = true;
            labels[seg.at(vi).idx.get()] = class;
        }
        for &i in &claim.whole {
            self.whole[i as usize] = true;
        }
    }
}

pub fn fuse(input: &FuseInput, p: &FuseParams) -> Fused {
    let dets = candidates(input, p);
    let seg = input.seg;
    let mut claims = Claims {
        used: vec![false; seg.view.len()],
        whole: vec![false; seg.clusters.len()],
    };
    let mut objects: Vec<Object> = Vec::new();
    let mut labels = seg.base_labels(input.n_points);
    let verify = input.gate && p.verify;
    for d in &dets {
        let claim = claim(d, seg, &claims, p);
        if claim.points.is_empty() {
            objects.extend(without_points(d, verify, input.score_threshold, p));
            continue;
        }
        let clusters = claim.members.iter().map(|&i| &seg.clusters[i as usize]);
        let geom = Geometry::of(&claim.points, seg, weighted_ground(clusters));
        let class = classify(d, &dets, &geom, p);
        let score = if verify {
            verified_score(d, class, &geom, input, p)
        } else {
            d.score
        };
        if score < input.score_threshold {
            continue;
        }
        claims.take(&claim, class, seg, &mut labels);
        objects.push(fused_object(d, class, score, claim, &geom, input, p));
    }
    if p.hidden_sides && p.complete_boxes {
        hidden::extend_hidden_sides(&mut objects, seg, input.calib, p);
    }
    objects.extend(leftover_obstacles(input, &claims, p));
    visibility::estimate(&mut objects, seg, input.calib, &input.image, p);
    for (k, o) in objects.iter_mut().enumerate() {
        o.id = k as u32;
    }
    Fused { objects, labels }
}

/// A detection left with no points of its own: every point under it went to objects ranked
/// above it. Verified, the LiDAR sees no object of its own there (a duplicate, or a part of
/// a neighbour), which contradicts it; else it keeps the camera's score.
fn without_points(d: &Candidate, verify: bool, threshold: f32, p: &FuseParams) -> Option<Object> {
    let unseen = verify && !d.far && p.typical_height(d.class).is_some();
    let score = if unseen {
        shift_logit(d.score, -p.contradict_logit)
    } else {
        d.score
    };
    (score >= threshold).then(|| camera_object(d, score))
}

/// The object a detection makes with the points it claimed.
fn fused_object(
    d: &Candidate,
    class: Class,
    score: f32,
    claim: Claim,
    geom: &Geometry,
    input: &FuseInput,
    p: &FuseParams,
) -> Object {
    let name = if class == d.class {
        d.name()
    } else {
        class.name()
    };
    Object {
        id: 0,
        class: name.to_string(),
        class_id: class,
        score: Some(score),
        camera_score: Some(d.score),
        source: Source::Fused,
        box_2d: d.bbox,
        num_points: claim.points.len() as u32,
        clusters: claim.members,
        box_3d: Some(geom.box3d(class, input.calib, p, p.complete_boxes)),
        distance_m: Some(geom.distance),
        truncation: None,
        occlusion: None,
    }
}

/// The detections fusion considers, best first: bicycles joined with their riders, and
/// (when gating) only those overlapping some cluster's box.
fn candidates(input: &FuseInput, p: &FuseParams) -> Vec<Candidate> {
    let mut dets: Vec<Candidate> = input.detections.iter().map(Candidate::of).collect();
    join_bicycles_and_riders(&mut dets, p);
    if input.gate {
        dets.retain_mut(|d| {
            let gated =
                p.gates(&d.bbox, &input.seg.clusters) || p.gates_by_points(&d.bbox, input.seg);
            d.far = !gated && p.far_camera && far::seen_by_camera_alone(d, input, p);
            gated || d.far
        });
    }
    dets.sort_by(|a, b| b.score.total_cmp(&a.score));
    dets
}

/// The clusters a detection explains and the free points it takes from them.
///
/// Whole candidates: clusters mostly inside the detection (over-segmented parts of it).
/// Partial candidates: clusters the detection lies mostly inside (two people in one cluster,
/// a person against a hedge); they give only their points inside the box. The candidate with
/// most free points inside the box sets the depth; the others join within the class's depth
/// tolerance behind it.
fn claim(d: &Candidate, seg: &Segmentation, claims: &Claims, p: &FuseParams) -> Claim {
    let clusters = &seg.clusters;
    let mut cands: Vec<(usize, bool)> = Vec::new();
    for (i, c) in clusters.iter().enumerate() {
        let b = &c.image_box;
        if claims.whole[i] || b.intersection(&d.bbox) <= 0.0 {
            continue;
        }
        if b.covered_by(&d.bbox) >= p.cover {
            cands.push((i, true));
        } else if d.bbox.covered_by(b) >= p.cover {
            cands.push((i, false));
        }
    }
    if cands.is_empty() && p.gate_point_share > 0.0 && !holds_claimed_points(d, seg, claims, p) {
        let matches = p.point_share_matches(&d.bbox, seg);
        cands.extend(matches.filter(|&i| !claims.whole[i]).map(|i| (i, false)));
    }
    let used = &claims.used;
    let free = |vi: &&ViewIdx| !used[vi.get()];
    let inside = |vi: &&ViewIdx| p.in_box(seg.at(**vi), &d.bbox);
    let free_inside = |i: usize| clusters[i].view_points.iter().filter(free).filter(inside);
    let mut out = Claim {
        members: Vec::new(),
        whole: Vec::new(),
        points: Vec::new(),
    };
    let Some((_, primary)) = cands
        .iter()
        .map(|&(i, _)| (free_inside(i).count(), i))
        .filter(|&(n, _)| n > 0)
        .max()
    else {
        return out;
    };
    let base = free_inside(primary)
        .map(|&vi| seg.at(vi).range)
        .fold(f32::INFINITY, f32::min);
    let tol = p.depth_tolerance(d.class);
    let near = |r: f32| r >= base - p.depth_slack_m && r <= base + tol;
    for &(i, is_whole) in &cands {
        let c = &clusters[i];
        let before = out.points.len();
        if is_whole && near(c.distance) {
            out.points.extend(c.view_points.iter().filter(free));
            out.whole.push(i as u32);
        } else if !is_whole || i == primary {
            out.points
                .extend(free_inside(i).copied().filter(|&vi| near(seg.at(vi).range)));
        }
        if out.points.len() > before {
            out.members.push(i as u32);
        }
    }
    out.members.sort_unstable();
    out
}

/// Does the detection's box hold a point a better-ranked object took (it is a duplicate or
/// a part of that object)? Objects take only clusters' points, so only those are looked at.
fn holds_claimed_points(
    d: &Candidate,
    seg: &Segmentation,
    claims: &Claims,
    p: &FuseParams,
) -> bool {
    seg.clusters.iter().flat_map(|c| &c.view_points).any(|&vi| {
        let vp = seg.at(vi);
        claims.used[vi.get()] && !vp.ground && p.in_box(vp, &d.bbox)
    })
}

/// The class the LiDAR agrees with: a person long on the ground is a cyclist, unless another
/// person detection touches this one (two people side by side are long too: 000142, two
/// people 35 m away at IoU 0.18, were a "cyclist"); a bicycle alone is a cyclist only when
/// its points stand as tall as a rider.
fn classify(d: &Candidate, dets: &[Candidate], geom: &Geometry, p: &FuseParams) -> Class {
    if d.lone_bicycle() {
        return if geom.height() >= p.rider_min_height_m {
            Class::Cyclist
        } else {
            d.class
        };
    }
    if d.class != Class::Pedestrian {
        return d.class;
    }
    let crowd = dets.iter().any(|o| {
        o.class == Class::Pedestrian && !std::ptr::eq(o, d) && o.bbox.intersection(&d.bbox) > 0.0
    });
    if !crowd && geom.looks_like_bicycle(&d.bbox, p) {
        Class::Cyclist
    } else {
        d.class
    }
}

/// The detection's score moved by the LiDAR's agreement with `class`: contradicted when the
/// image box at the points' depth is far too short or tall for the class, or the points stand
/// too low (a person) or too high (any road user); supported when box and points are both
/// near the class's typical height. Classes without a typical height keep the camera's score.
fn verified_score(
    d: &Candidate,
    class: Class,
    geom: &Geometry,
    input: &FuseInput,
    p: &FuseParams,
) -> f32 {
    let Some(typical) = p.typical_height(class) else {
        return d.score;
    };
    let cut = input.cut_vertically(&d.bbox);
    let mean_cam = input.calib.velo_to_cam(geom.mean());
    let depth = mean_cam[2];
    let focal = input.calib.p2[(1, 1)] as f32;
    let box_ratio = (!cut && depth > 0.0).then(|| d.bbox.height() * depth / focal / typical);
    let top = input
        .height_past_the_top(&d.bbox, p.top_edge_px, mean_cam, geom.ground_z)
        .map_or(geom.height(), |h| h.max(geom.height()));
    let person = matches!(class, Class::Pedestrian | Class::Cyclist);
    let contradicted = box_ratio
        .is_some_and(|r| r < p.min_box_height_ratio || r > p.max_box_height_ratio)
        || top > p.road_user_max_height_m
        || (person && top < p.person_min_height_m)
        || (person
            && input.seg.unit_reflectance
            && geom.median_reflectance > p.person_max_reflectance);
    let near = |r: f32| r * p.support_height_factor >= 1.0 && r <= p.support_height_factor;
    let wide_enough = class != Class::Car
        || d.bbox.width() * depth / input.calib.p2[(0, 0)] as f32
            >= p.support_min_car_width_ratio * p.car_width_m;
    let supported = box_ratio.is_some_and(near) && near(top / typical) && wide_enough;
    let shift = if contradicted {
        -p.contradict_logit
    } else if supported {
        p.support_logit
    } else {
        0.0
    };
    shift_logit(d.score, shift)
}

/// `score` moved by `shift` in log-odds.
fn shift_logit(score: f32, shift: f32) -> f32 {
    if shift == 0.0 {
        return score;
    }
    let s = score.clamp(1e-6, 1.0 - 1e-6);
    1.0 / (1.0 + (-((s / (1.0 - s)).ln() + shift)).exp())
}

/// A detection with no points of its own (it passed the gate, when on, by overlapping some
/// cluster, or as a far road user): no 3D geometry.
fn camera_object(d: &Candidate, score: f32) -> Object {
    Object {
        id: 0,
        class: d.name().to_string(),
        class_id: d.class,
        score: Some(score),
        camera_score: Some(d.score),
        source: Source::Camera,
        box_2d: d.bbox,
        clusters: vec![],
        num_points: 0,
        box_3d: None,
        distance_m: None,
        truncation: None,
        occlusion: None,
    }
}

/// What no detection explained stays an obstacle: whole clusters, and what is left of partly
/// claimed ones when it is still an object's worth of points.
fn leftover_obstacles<'a>(
    input: &'a FuseInput,
    claims: &'a Claims,
    p: &'a FuseParams,
) -> impl Iterator<Item = Object> + 'a {
    let seg = input.seg;
    seg.clusters.iter().enumerate().filter_map(move |(i, c)| {
        if claims.whole[i] {
            return None;
        }
        let rest: Vec<ViewIdx> = c
            .view_points
            .iter()
            .copied()
            .filter(|vi| !claims.used[vi.get()])
            .collect();
        let partly = rest.len() < c.view_points.len();
        if rest.is_empty() || (partly && rest.len() < input.min_points) {
            return None;
        }
        let geom = Geometry::of(&rest, seg, c.ground_z);
        let box_2d = if partly {
            rest.iter()
                .map(|&vi| seg.at(vi))
                .fold(Box2::empty(), |b, vp| b.add_pixel(vp.u, vp.v))
        } else {
            c.image_box
        };
        Some(Object {
            id: 0,
            class: Class::Obstacle.name().to_string(),
            class_id: Class::Obstacle,
            score: None,
            camera_score: None,
            source: Source::Lidar,
            box_2d,
            clusters: vec![i as u32],
            num_points: rest.len() as u32,
            box_3d: Some(geom.box3d(Class::Obstacle, input.calib, p, false)),
            distance_m: Some(geom.distance),
            truncation: None,
            occlusion: None,
        })
    })
}

fn weighted_ground<'a>(clusters: impl Iterator<Item = &'a Cluster>) -> f32 {
    let (mut s, mut n) = (0.0f32, 0usize);
    for c in clusters {
        s += c.ground_z * c.points.len() as f32;
        n += c.points.len();
    }
    s / n.max(1) as f32
}

/// A bicycle seen with a person on it is one cyclist: the union of both boxes, the better
/// score. (This COCO model rarely sees the bicycle of a small cyclist; the LiDAR rule in
/// `classify` covers that case.)
fn join_bicycles_and_riders(dets: &mut Vec<Candidate>, p: &FuseParams) {
    let rides = |person: &Box2, bike: &Box2| {
        let centre = 0.5 * (person.x1 + person.x2);
        person.ios(bike) >= p.rider_ios
            && (bike.x1..=bike.x2).contains(&centre)
            && bike.y1 - person.y1 >= p.rider_above_share * bike.height()
    };
    let mut i = 0;
    while i < dets.len() {
        if dets[i].lone_bicycle() {
            let bike = dets[i].bbox;
            let rider = (0..dets.len())
                .filter(|&j| dets[j].class == Class::Pedestrian)
                .filter(|&j| rides(&dets[j].bbox, &bike))
                .max_by(|&a, &b| dets[a].bbox.ios(&bike).total_cmp(&dets[b].bbox.ios(&bike)));
            if let Some(j) = rider {
                let r = dets.remove(j);
                if j < i {
                    i -= 1;
                }
                let d = &mut dets[i];
                d.bbox = d.bbox.union(&r.bbox);
                d.score = d.score.max(r.score);
                d.class = Class::Cyclist;
            }
        }
        i += 1;
    }
}

/// Headings tried over a quarter turn by the L-shape search (3 degrees apart) ...
const L_SHAPE_STEPS: usize = 30;
/// ... then in steps this many times finer either side of the best (0.5 degrees).
const L_SHAPE_REFINE: usize = 6;
/// Points nearer an edge than this count as on it (beam noise), in the closeness criterion.
const L_SHAPE_MIN_DIST_M: f32 = 0.01;

/// Zhang et al.'s closeness of points (in a rectangle's axes) to the rectangle: on each axis
/// the nearer of its two edges for the set as a whole, then per point the nearer of those
/// two edges; the sum of inverse distances.
fn closeness(pts: &[[f32; 2]]) -> f32 {
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for p in pts {
        lo = [lo[0].min(p[0]), lo[1].min(p[1])];
        hi = [hi[0].max(p[0]), hi[1].max(p[1])];
    }
    let (mut to_lo, mut to_hi) = ([0.0f32; 2], [0.0f32; 2]);
    for p in pts {
        for k in 0..2 {
            to_lo[k] += (p[k] - lo[k]).powi(2);
            to_hi[k] += (hi[k] - p[k]).powi(2);
        }
    }
    // Per axis: the edge the points lie along (its coordinate and which way is inside).
    let edge = |k: usize| {
        if to_lo[k] <= to_hi[k] {
            (lo[k], 1.0)
        } else {
            (hi[k], -1.0)
        }
    };
    let (e0, e1) = (edge(0), edge(1));
    pts.iter()
        .map(|p| {
            let d0 = (p[0] - e0.0) * e0.1;
            let d1 = (p[1] - e1.0) * e1.1;
            1.0 / d0.min(d1).max(L_SHAPE_MIN_DIST_M)
        })
        .sum()
}

/// The 3D extent of a set of clusters.
struct Geometry {
    xy: Vec<[f32; 2]>,
    z_max: f32,
    /// Sum of the points' heights (for their mean).
    z_sum: f32,
    ground_z: f32,
    distance: f32,
    /// The points' median reflectance.
    median_reflectance: f32,
}

impl Geometry {
    fn of(points: &[ViewIdx], seg: &Segmentation, ground_z: f32) -> Geometry {
        let mut g = Geometry {
            xy: Vec::with_capacity(points.len()),
            z_max: f32::NEG_INFINITY,
            z_sum: 0.0,
            ground_z,
            distance: f32::INFINITY,
            median_reflectance: 0.0,
        };
        let mut reflectance = Vec::with_capacity(points.len());
        for &vi in points {
            let vp = seg.at(vi);
            reflectance.push(vp.reflectance);
            g.xy.push([vp.x, vp.y]);
            g.z_max = g.z_max.max(vp.z);
            g.z_sum += vp.z;
            g.distance = g.distance.min(vp.range);
        }
        if !reflectance.is_empty() {
            let mid = reflectance.len() / 2;
            g.median_reflectance = *reflectance.select_nth_unstable_by(mid, f32::total_cmp).1;
        }
        g
    }

    /// Height of the highest point above the ground.
    fn height(&self) -> f32 {
        self.z_max - self.ground_z
    }

    /// The points' mean (Velodyne frame).
    fn mean(&self) -> [f32; 3] {
        let n = self.xy.len().max(1) as f32;
        let (sx, sy) = self
            .xy
            .iter()
            .fold((0.0, 0.0), |a, q| (a.0 + q[0], a.1 + q[1]));
        [sx / n, sy / n, self.z_sum / n]
    }

    /// The footprint's rectangle: (centre, (a, b) side lengths, angle of a). The heading is
    /// the L-shape search of Zhang et al. (2017), closeness criterion: a LiDAR sees the one
    /// or two faces that look at it, so the right rectangle is the one whose nearer edges the
    /// points hug, not the one of least area (partly seen cars come out a quarter turn off).
    fn rectangle(&self) -> ([f32; 2], [f32; 2], f32) {
        let step = (self.xy.len() / 256).max(1);
        let pts: Vec<[f32; 2]> = self.xy.iter().step_by(step).copied().collect();
        let mut along = vec![[0.0f32; 2]; pts.len()];
        let mut score_at = |th: f32| {
            let (s, c) = th.sin_cos();
            for (a, q) in along.iter_mut().zip(&pts) {
                *a = [c * q[0] + s * q[1], -s * q[0] + c * q[1]];
            }
            closeness(&along)
        };
        // Coarse steps over the quarter turn, then fine ones around the best.
        let coarse = std::f32::consts::FRAC_PI_2 / L_SHAPE_STEPS as f32;
        let mut best = (f32::NEG_INFINITY, 0.0f32);
        for k in 0..L_SHAPE_STEPS {
            let th = k as f32 * coarse;
            let score = score_at(th);
            if score > best.0 {
                best = (score, th);
            }
        }
        let fine = coarse / L_SHAPE_REFINE as f32;
        let around = best.1;
        for k in 1..L_SHAPE_REFINE {
            for th in [around - k as f32 * fine, around + k as f32 * fine] {
                let score = score_at(th);
                if score > best.0 {
                    best = (score, th);
                }
            }
        }
        let th = best.1;
        let (s, c) = th.sin_cos();
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for q in &self.xy {
            let a = c * q[0] + s * q[1];
            let b = -s * q[0] + c * q[1];
            lo = [lo[0].min(a), lo[1].min(b)];
            hi = [hi[0].max(a), hi[1].max(b)];
        }
        let (ca, cb) = ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0);
        let ext = [hi[0] - lo[0], hi[1] - lo[1]];
        ([c * ca - s * cb, s * ca + c * cb], ext, th)
    }

    /// A person's points long on the ground are a bicycle under them, if the long side runs
    /// along the line of sight (a cyclist seen from behind or ahead) or the image box is as wide
    /// as tall (seen from the side). Two people side by side are long across the line of sight
    /// with a narrow box.
    fn looks_like_bicycle(&self, b: &Box2, p: &FuseParams) -> bool {
        let (center, ext, th) = self.rectangle();
        let (long, axis) = if ext[0] >= ext[1] {
            (ext[0], th)
        } else {
            (ext[1], th + std::f32::consts::FRAC_PI_2)
        };
        if long < p.cyclist_min_length_m || long > p.cyclist_max_length_m {
            return false;
        }
        let ray = center[1].atan2(center[0]);
        let radial = (axis - ray).cos().abs() > p.cyclist_radial_cos;
        let aspect = b.width() / b.height().max(1.0);
        radial || aspect >= p.cyclist_min_aspect
    }

    fn box3d(&self, class: Class, calib: &Calib, p: &FuseParams, complete: bool) -> Box3d {
        let (mut center, ext, th) = self.rectangle();
        let (s, c) = th.sin_cos();
        let axes = [[c, s], [-s, c]];
        let (len_axis, guessed) = length_axis(center, ext, axes, p.prior(class), p);
        let wid_axis = 1 - len_axis;
        let mut size = [ext[len_axis], ext[wid_axis]];
        if let (true, Some((pl, pw))) = (complete, p.prior(class)) {
            for (k, (axis, want)) in [(axes[len_axis], pl), (axes[wid_axis], pw)]
                .into_iter()
                .enumerate()
            {
                if size[k] < want {
                    // Grow away from the sensor: the near face is the one that was seen.
                    let away = if axis[0] * center[0] + axis[1] * center[1] >= 0.0 {
                        1.0
                    } else {
                        -1.0
                    };
                    let shift = (want - size[k]) / 2.0 * away;
                    center = [center[0] + axis[0] * shift, center[1] + axis[1] * shift];
                    size[k] = want;
                }
            }
        }
        let la = axes[len_axis];
        let h = (self.z_max - self.ground_z).max(0.1);
        Box3d {
            center: [center[0], center[1], self.ground_z + h / 2.0],
            size: [size[0], size[1], h],
            yaw: la[1].atan2(la[0]),
            location_cam: calib.velo_to_cam([center[0], center[1], self.ground_z]),
            rotation_y: rotation_y(calib, la),
            heading_ambiguous: guessed,
        }
    }
}

/// Which of the footprint rectangle's two axes is the object's length, and whether that was
/// guessed. The longer side when it is longer than the class's width can be. Else no seen side
/// shows the length (a car seen from behind, its side foreshortened): the one nearer the line
/// of sight is it, since the face across the line of sight is the back or front. Without a
/// prior, the longer one unless it is a thin face across the line of sight.
fn length_axis(
    center: [f32; 2],
    ext: [f32; 2],
    axes: [[f32; 2]; 2],
    prior: Option<(f32, f32)>,
    p: &FuseParams,
) -> (usize, bool) {
    let (long, short) = if ext[0] >= ext[1] { (0, 1) } else { (1, 0) };
    let r = (center[0].hypot(center[1])).max(1e-3);
    let ray = [center[0] / r, center[1] / r];
    let along_ray = |k: usize| (axes[k][0] * ray[0] + axes[k][1] * ray[1]).abs();
    let nearer_ray = if along_ray(0) >= along_ray(1) { 0 } else { 1 };
    let guessed = matches!(prior, Some((_, width)) if ext[long] < width + p.length_margin_m);
    let axis = match prior {
        _ if guessed => nearer_ray,
        Some(_) => long,
        None if ext[short] < p.thin_face_m && along_ray(long) < p.across_ray_cos => short,
        None => long,
    };
    (axis, guessed)
}

/// KITTI's rotation_y of a length axis (Velodyne x, y): about the camera's y (down) axis, 0
/// along the camera's x (right). The axis has no front or back from the LiDAR alone, so it is
/// kept in (-pi/2, pi/2].
fn rotation_y(calib: &Calib, axis: [f32; 2]) -> f32 {
    let d = calib.velo_dir_to_cam([axis[0], axis[1], 0.0]);
    let ry = -d[2].atan2(d[0]);
    if ry > std::f32::consts::FRAC_PI_2 {
        ry - std::f32::consts::PI
    } else if ry <= -std::f32::consts::FRAC_PI_2 {
        ry + std::f32::consts::PI
    } else {
        ry
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::synthetic::{camera, flat, scan, SceneBox};
    use crate::segment::{segment, Params};

    /// One box of the scene, ray-cast; the detections `dets` gives for its cluster's image
    /// box; the fused objects.
    fn fuse_one(b: SceneBox, dets: impl FnOnce(Box2) -> Vec<RawDetection>) -> Vec<Object> {
        fuse_scene(b, false, 0.3, dets)
    }

    /// `fuse_one`, gated (and so verified) or not, at a score threshold.
    fn fuse_scene(
        b: SceneBox,
        gate: bool,
        score_threshold: f32,
        dets: impl FnOnce(Box2) -> Vec<RawDetection>,
    ) -> Vec<Object> {
        let p = FuseParams {
            verify: true,
            ..FuseParams::default()
        };
        fuse_scene_with(b, &[], gate, score_threshold, &p, dets)
    }

    /// `fuse_scene` on a scan whose every return has this reflectance, but for the first
    /// return in view, which has `first` when given.
    fn fuse_scene_reflecting(
        b: SceneBox,
        reflectance: f32,
        first: Option<f32>,
        dets: impl FnOnce(Box2) -> Vec<RawDetection>,
    ) -> Vec<Object> {
        let p = FuseParams {
            verify: true,
            ..FuseParams::default()
        };
        let mut pts = scan(flat, &[b], 2000);
        pts.iter_mut().for_each(|q| q[3] = reflectance);
        if let Some(r) = first {
            // A return on the road 10 m or more ahead is in view (the image shows the road from
            // 6.5 m on).
            let ahead = pts
                .iter_mut()
                .find(|q| q[0] > 10.0 && q[1].abs() < 1.0)
                .unwrap();
            ahead[3] = r;
        }
        fuse_points(&pts, true, 0.05, &p, dets)
    }

    /// `fuse_scene` with parameters, and `background` boxes in the scan that segmentation
    /// removes (too tall to be a cluster).
    fn fuse_scene_with(
        b: SceneBox,
        background: &[SceneBox],
        gate: bool,
        score_threshold: f32,
        p: &FuseParams,
        dets: impl FnOnce(Box2) -> Vec<RawDetection>,
    ) -> Vec<Object> {
        let mut boxes = vec![b];
        boxes.extend_from_slice(background);
        fuse_points(&scan(flat, &boxes, 2000), gate, score_threshold, p, dets)
    }

    /// Fusion of `dets` on the one cluster segmentation keeps from the scan `pts`.
    fn fuse_points(
        pts: &[[f32; 4]],
        gate: bool,
        score_threshold: f32,
        p: &FuseParams,
        dets: impl FnOnce(Box2) -> Vec<RawDetection>,
    ) -> Vec<Object> {
        let calib = camera();
        let seg = segment(pts, &calib, 1242, 375, &Params::default());
        assert_eq!(seg.clusters.len(), 1, "one cluster for the box");
        let detections = dets(seg.clusters[0].image_box);
        let input = FuseInput {
            detections: &detections,
            seg: &seg,
            calib: &calib,
            n_points: pts.len(),
            gate,
            score_threshold,
            image: ImageSize {
                width: 1242,
                height: 375,
            },
            min_points: 5,
        };
        fuse(&input, p).objects
    }

    /// A box seen side-on 10 m ahead (1.7 m long across the line of sight, 0.5 m deep), `h`
    /// tall; a bicycle detection on its cluster's image box, and a person box from `top`
    /// bicycle heights above that box's top down to its middle.
    fn fuse_bicycle(h: f32, rider_top: Option<f32>) -> Vec<Object> {
        let b = SceneBox {
            cx: 10.0,
            cy: 1.0,
            l: 0.5,
            w: 1.7,
            h,
            bottom: -1.73,
        };
        fuse_one(b, |bbox| {
            let mut detections = vec![RawDetection {
                bbox,
                score: 0.8,
                coco: CocoClass::BICYCLE,
            }];
            if let Some(top) = rider_top {
                let mid = (bbox.y1 + bbox.y2) / 2.0;
                let y1 = bbox.y1 - top * bbox.height();
                detections.push(RawDetection {
                    bbox: Box2::new(bbox.x1 + 10.0, y1, bbox.x2 - 10.0, mid),
                    score: 0.7,
                    coco: CocoClass::PERSON,
                });
            }
            detections
        })
    }

    #[test]
    fn a_parked_bicycle_is_a_bicycle_not_a_cyclist() {
        let objects = fuse_bicycle(1.05, None);
        assert_eq!(objects.len(), 1, "{objects:?}");
        let o = &objects[0];
        assert_eq!(o.class_id, Class::Other);
        assert_eq!(o.class, "bicycle");
        assert_ne!(o.class_id.kitti_type(), Some("Cyclist"));
        assert!(o.num_points > 20, "the bicycle's points are its own");
    }

    #[test]
    fn a_bicycle_as_tall_as_a_rider_or_under_a_person_box_is_a_cyclist() {
        // A rider's head 0.6 m over a 1.05 m bicycle: 0.57 of its box's height above it.
        for (h, rider_top) in [(1.75, None), (1.05, Some(0.57)), (1.75, Some(0.57))] {
            let objects = fuse_bicycle(h, rider_top);
            assert_eq!(
                objects.len(),
                1,
                "{h} m, rider box {rider_top:?}: {objects:?}"
            );
            assert_eq!(objects[0].class_id, Class::Cyclist, "{h} m, {rider_top:?}");
            assert_eq!(objects[0].class, "cyclist");
        }
    }

    #[test]
    fn a_rider_sits_over_the_bicycle_a_passer_by_does_not() {
        // 000011: a bicycle at 16 m, a pedestrian walking past it (the labels: a pedestrian)
        // whose box covers a third of the bicycle's from the side.
        let det = |b: [f32; 4], score: f32, coco: CocoClass| {
            Candidate::of(&RawDetection {
                bbox: Box2::new(b[0], b[1], b[2], b[3]),
                score,
                coco,
            })
        };
        let bike = [265.0, 209.0, 283.0, 248.0];
        let beside = det([240.0, 192.0, 271.0, 260.0], 0.78, CocoClass::PERSON);
        let mut dets = vec![beside.clone(), det(bike, 0.16, CocoClass::BICYCLE)];
        join_bicycles_and_riders(&mut dets, &FuseParams::default());
        assert_eq!(dets.len(), 2, "{dets:?}");
        assert!(dets.iter().all(|d| d.class != Class::Cyclist), "{dets:?}");
        // The same person centred over the bicycle, head 17 px (0.44 of it) above: a rider.
        let over = det([259.0, 192.0, 290.0, 260.0], 0.78, CocoClass::PERSON);
        let mut dets = vec![over, det(bike, 0.16, CocoClass::BICYCLE)];
        join_bicycles_and_riders(&mut dets, &FuseParams::default());
        assert_eq!(dets.len(), 1, "{dets:?}");
        assert_eq!(dets[0].class, Class::Cyclist);
        assert_eq!(dets[0].bbox, Box2::new(259.0, 192.0, 290.0, 260.0));
        assert_eq!(dets[0].score, 0.78);
    }

    #[test]
    fn a_person_box_no_higher_than_the_bicycle_is_no_rider() {
        // 000015: a parked bicycle with a 33 px "person" at its bars, 13 px above its box.
        for top in [0.0, 0.1] {
            let objects = fuse_bicycle(1.05, Some(top));
            assert!(
                objects
                    .iter()
                    .all(|o| o.class_id != Class::Cyclist && o.class != "cyclist"),
                "{top}: {objects:?}"
            );
            assert!(objects.iter().any(|o| o.class == "bicycle"), "{objects:?}");
        }
    }

    /// A person detection on a rider-tall box `l` long along the line of sight, 2 m to the
    /// left at 12 m, so that the LiDAR sees its side: the class fusion gives it.
    fn person_on_footprint(l: f32) -> Class {
        let b = SceneBox {
            cx: 12.0,
            cy: 2.0,
            l,
            w: 0.6,
            h: 1.75,
            bottom: -1.73,
        };
        let objects = fuse_one(b, |bbox| one(CocoClass::PERSON, bbox, 0.8));
        assert_eq!(objects.len(), 1, "{l} m: {objects:?}");
        objects[0].class_id
    }

    #[test]
    fn a_person_on_a_bicycle_long_footprint_is_a_cyclist_two_people_long_are_not() {
        assert_eq!(person_on_footprint(1.7), Class::Cyclist);
        // 2.5 m is longer than any bicycle: two people one behind the other (000011).
        assert_eq!(person_on_footprint(2.5), Class::Pedestrian);
        assert_eq!(person_on_footprint(0.6), Class::Pedestrian);
    }

    /// The image box of a scene box's near face, by hand: `camera()` is a pinhole at the
    /// LiDAR with fx = fy = 700 and centre (621, 187), u = 621 - 700 y / x, v = 187 - 700 z / x.
    fn face_box(b: SceneBox) -> Box2 {
        let x = b.cx - b.l / 2.0;
        let u = |y: f32| 621.0 - 700.0 * y / x;
        let v = |z: f32| 187.0 - 700.0 * z / x;
        Box2::new(
            u(b.cy + b.w / 2.0),
            v(b.bottom + b.h),
            u(b.cy - b.w / 2.0),
            v(b.bottom),
        )
    }

    fn person_at(cx: f32, h: f32) -> SceneBox {
        SceneBox {
            cx,
            cy: 0.5,
            l: 0.6,
            w: 0.6,
            h,
            bottom: -1.73,
        }
    }

    fn one(coco: CocoClass, bbox: Box2, score: f32) -> Vec<RawDetection> {
        vec![RawDetection { bbox, score, coco }]
    }

    /// Log-odds by hand: logit(0.2) = ln 0.25.
    fn sigmoid(x: f32) -> f32 {
        1.0 / (1.0 + (-x).exp())
    }

    #[test]
    fn the_lidar_lifts_a_low_scoring_person_it_supports() {
        // 1.75 m tall at 11.7 m: its full box is 1.75 m at the points' depth, its top point
        // within a beam gap (9 cm) of 1.75 m; both near the typical 1.76 m.
        let b = person_at(12.0, 1.75);
        let objects = fuse_scene(b, true, 0.3, |_| one(CocoClass::PERSON, face_box(b), 0.2));
        assert_eq!(objects.len(), 1, "{objects:?}");
        let o = &objects[0];
        assert_eq!(o.class_id, Class::Pedestrian);
        assert_eq!(o.camera_score, Some(0.2));
        let want = sigmoid(0.25f32.ln() + 1.0);
        assert!(
            (o.score.unwrap() - want).abs() < 1e-4,
            "{:?} vs {want}",
            o.score
        );
        // Ungated, the camera's 0.2 stays under the threshold: the points are an obstacle.
        let objects = fuse_scene(b, false, 0.3, |_| one(CocoClass::PERSON, face_box(b), 0.2));
        assert_eq!(objects.len(), 1, "{objects:?}");
        assert_eq!(objects[0].class_id, Class::Obstacle);
    }

    #[test]
    fn a_car_box_over_part_of_a_low_strip_takes_its_share_of_the_points() {
        // A strip 6 m wide and 0.8 m tall at 20 m (what a far car merged with its neighbour
        // returns: a few rings), and a car box over its left 2.25 m, three strip heights tall:
        // IoU 0.21 and intersection over the smaller box 0.38 refuse it by boxes, but 3/8 of
        // the strip's points lie inside it, over `gate_point_share` 0.3.
        let b = SceneBox {
            cx: 20.0,
            cy: 0.0,
            l: 0.5,
            w: 6.0,
            h: 0.8,
            bottom: -1.73,
        };
        let strip = face_box(b);
        let car = Box2::new(
            strip.x1,
            strip.y2 - 3.0 * strip.height(),
            strip.x1 + 3.0 / 8.0 * strip.width(),
            strip.y2,
        );
        assert!(car.iou(&strip) < 0.25 && car.ios(&strip) < 0.4);
        let run = |share: f32, dets: Vec<RawDetection>| {
            let p = FuseParams {
                verify: true,
                gate_point_share: share,
                ..FuseParams::default()
            };
            fuse_scene_with(b, &[], true, 0.3, &p, |_| dets.clone())
        };
        let cars = |objects: &[Object]| -> Vec<Object> {
            objects
                .iter()
                .filter(|o| o.class_id == Class::Car)
                .cloned()
                .collect()
        };
        let objects = run(0.3, one(CocoClass::CAR, car, 0.6));
        let found = cars(&objects);
        assert_eq!(found.len(), 1, "{objects:?}");
        assert_eq!(found[0].source, Source::Fused);
        // Only the points inside its box: the rest of the strip stays an obstacle.
        let total: u32 = objects.iter().map(|o| o.num_points).sum();
        let share = found[0].num_points as f32 / total as f32;
        assert!((0.3..0.45).contains(&share), "{share} of {total}");
        // Off, the gate refuses it.
        assert!(cars(&run(0.0, one(CocoClass::CAR, car, 0.6))).is_empty());
        // Under a better-ranked car box that took the whole strip, it is a duplicate: no
        // points of its own, contradicted below the threshold.
        let mut both = one(CocoClass::CAR, strip, 0.9);
        both.extend(one(CocoClass::CAR, car, 0.6));
        let found = cars(&run(0.3, both));
        assert_eq!(found.len(), 1, "{found:?}");
        assert_eq!(found[0].camera_score, Some(0.9));
    }

    #[test]
    fn a_second_detection_on_points_already_taken_is_demoted() {
        // Two person boxes on one person: the better takes every point; the other, 4 px off,
        // has none of its own and loses the contradiction's 3 in log-odds.
        let b = person_at(12.0, 1.75);
        let dets = |_| {
            let f = face_box(b);
            let mut d = one(CocoClass::PERSON, f, 0.9);
            d.extend(one(
                CocoClass::PERSON,
                Box2::new(f.x1 + 4.0, f.y1, f.x2 + 4.0, f.y2),
                0.6,
            ));
            d
        };
        let objects = fuse_scene(b, true, 0.05, dets);
        assert_eq!(objects.len(), 2, "{objects:?}");
        let second = &objects[1];
        assert_eq!(second.source, Source::Camera);
        assert_eq!(second.camera_score, Some(0.6));
        let want = sigmoid(1.5f32.ln() - 3.0);
        assert!((second.score.unwrap() - want).abs() < 1e-4, "{second:?}");
        // At 0.3 it goes; ungated (no verification) it keeps the camera's 0.6.
        assert_eq!(fuse_scene(b, true, 0.3, dets).len(), 1);
        let ungated = fuse_scene(b, false, 0.3, dets);
        assert_eq!(ungated.len(), 2);
        assert_eq!(ungated[1].score, Some(0.6));
    }

    #[test]
    fn a_person_on_points_too_low_for_one_is_demoted() {
        // A 0.7 m bollard at 9.85 m taken for a person at 0.6.
        let b = person_at(10.0, 0.7);
        let det = |_| one(CocoClass::PERSON, face_box(b), 0.6);
        let want = sigmoid((0.6f32 / 0.4).ln() - 3.0);
        let objects = fuse_scene(b, true, 0.05, det);
        assert_eq!(objects.len(), 1, "{objects:?}");
        assert_eq!(objects[0].class_id, Class::Pedestrian);
        assert!((objects[0].score.unwrap() - want).abs() < 1e-4);
        // At 0.3 the demoted detection goes and its points stay an obstacle.
        let objects = fuse_scene(b, true, 0.3, det);
        assert_eq!(objects.len(), 1, "{objects:?}");
        assert_eq!(objects[0].class_id, Class::Obstacle);
        assert!(objects[0].num_points > 20);
    }

    #[test]
    fn a_person_on_points_returning_at_full_scale_is_demoted() {
        // The supported 1.75 m person of the test above, at the camera's 0.6: diffuse returns
        // (0.3) lift it by 1 in log-odds; retroreflective ones (0.95, a road post's
        // reflectors) contradict it by 3.
        let b = person_at(12.0, 1.75);
        let det = |_| one(CocoClass::PERSON, face_box(b), 0.6);
        for (reflectance, shift) in [(0.3, 1.0), (0.95, -3.0)] {
            let objects = fuse_scene_reflecting(b, reflectance, None, det);
            assert_eq!(objects.len(), 1, "{objects:?}");
            assert_eq!(objects[0].class_id, Class::Pedestrian);
            let want = sigmoid(1.5f32.ln() + shift);
            let got = objects[0].score.unwrap();
            assert!((got - want).abs() < 1e-4, "{reflectance}: {got} vs {want}");
        }
        // In a scan on a 0-255 scale (one return at 200) the same 0.95 says nothing: lifted.
        let objects = fuse_scene_reflecting(b, 0.95, Some(200.0), det);
        let want = sigmoid(1.5f32.ln() + 1.0);
        assert!(
            (objects[0].score.unwrap() - want).abs() < 1e-4,
            "{objects:?}"
        );
    }

    #[test]
    fn a_car_box_too_short_for_its_depth_is_demoted() {
        // A 20 px "car" on a car's points 9.8 m away: 20 x 9.8 / 700 = 0.28 m, a fifth of the
        // typical 1.53 m.
        let b = SceneBox {
            cx: 12.0,
            cy: 0.0,
            l: 4.0,
            w: 1.7,
            h: 1.5,
            bottom: -1.73,
        };
        let full = face_box(b);
        let small = Box2::new(full.x1 + 5.0, full.y2 - 25.0, full.x2 - 5.0, full.y2 - 5.0);
        let objects = fuse_scene(b, true, 0.05, |_| one(CocoClass::CAR, small, 0.9));
        let car = objects.iter().find(|o| o.class_id == Class::Car).unwrap();
        let want = sigmoid(9f32.ln() - 3.0);
        assert!((car.score.unwrap() - want).abs() < 1e-4, "{:?}", car.score);
        assert_eq!(car.camera_score, Some(0.9));
    }

    #[test]
    fn a_car_box_rising_past_the_image_top_this_near_is_no_car() {
        // A truck's rear 3 m ahead whose points the LiDAR sees up to 2.1 m: the test camera
        // (f 700 px, centre row 187, at the sensor 1.73 m up) shows 1.73 + 3 x 187 / 700 =
        // 2.53 m at the top row there, so a box reaching that row is on something taller than
        // any road user (2.3 m). The same box stopping below the row keeps the camera's score
        // (cut at the bottom, its height says nothing).
        let b = SceneBox {
            cx: 5.0,
            cy: 0.0,
            l: 4.0,
            w: 2.0,
            h: 2.1,
            bottom: -1.73,
        };
        let face = face_box(b);
        let score = |top: f32| {
            let bbox = Box2::new(face.x1, top, face.x2, 375.0);
            let objects = fuse_scene(b, true, 0.05, |_| one(CocoClass::CAR, bbox, 0.9));
            let car = objects.iter().find(|o| o.class_id == Class::Car).unwrap();
            car.score.unwrap()
        };
        assert!(face.y1 > 50.0, "{face:?}");
        assert_eq!(score(face.y1), 0.9);
        let want = sigmoid(9f32.ln() - 3.0);
        assert!((score(0.0) - want).abs() < 1e-4, "{}", score(0.0));
    }

    #[test]
    fn only_a_box_as_wide_as_a_car_is_lifted_as_one() {
        // A typical car (1.53 m tall, 1.6 m wide) straight ahead, its back 10 m away: a car
        // box on its whole back is supported; one on its middle metre (0.6 of a car's width at
        // that depth) is a part of a car, and keeps the camera's score.
        let b = SceneBox {
            cx: 12.0,
            cy: 0.0,
            l: 4.0,
            w: 1.6,
            h: 1.53,
            bottom: -1.73,
        };
        let back = face_box(b);
        let middle = Box2::new(621.0 - 35.0, back.y1, 621.0 + 35.0, back.y2);
        let score = |bbox: Box2| {
            let objects = fuse_scene(b, true, 0.05, |_| one(CocoClass::CAR, bbox, 0.2));
            let car = objects.iter().find(|o| o.class_id == Class::Car).unwrap();
            assert_eq!(car.camera_score, Some(0.2));
            car.score.unwrap()
        };
        let lifted = sigmoid(0.25f32.ln() + 1.0);
        assert!((score(back) - lifted).abs() < 1e-4, "{}", score(back));
        assert_eq!(score(middle), 0.2);
    }

    /// A car box as the camera would see a 1.53 m car (the typical height) whose bottom is
    /// `foot_m` ahead on the flat ground 1.73 m under `camera()`, were it `depth_m` away by its
    /// height: top at 187 + 700 (1.73 - 1.53) / depth, bottom at 187 + 700 1.73 / foot.
    fn far_car_box(depth_m: f32, foot_m: f32) -> Box2 {
        let bottom = 187.0 + 700.0 * 1.73 / foot_m;
        Box2::new(800.0, bottom - 700.0 * 1.53 / depth_m, 840.0, bottom)
    }

    /// Gated, a person at 12 m (its cluster), the `background` boxes, and a car detection at
    /// 0.6 in `car_box`, clear of the cluster: the car objects that come out.
    fn far_cars(car_box: Box2, background: &[SceneBox], far_camera: bool) -> Vec<Object> {
        let p = FuseParams {
            far_camera,
            ..FuseParams::default()
        };
        let b = person_at(12.0, 1.75);
        let objects = fuse_scene_with(b, background, true, 0.3, &p, |_| {
            let mut d = one(CocoClass::PERSON, face_box(b), 0.9);
            d.extend(one(CocoClass::CAR, car_box, 0.6));
            d
        });
        assert!(objects.iter().any(|o| o.class_id == Class::Pedestrian));
        objects
            .into_iter()
            .filter(|o| o.class_id == Class::Car)
            .collect()
    }

    #[test]
    fn a_far_car_on_the_ground_passes_without_a_cluster() {
        // 60 m by its height and by its foot: the rays in its box reach the ground and the
        // buildings at 75 m, nothing nearer.
        let cars = far_cars(far_car_box(60.0, 60.0), &[], true);
        assert_eq!(cars.len(), 1, "{cars:?}");
        assert_eq!(cars[0].source, Source::Camera);
        assert_eq!(cars[0].score, Some(0.6));
        assert_eq!(cars[0].num_points, 0);
        // Off, the gate refuses it.
        assert!(far_cars(far_car_box(60.0, 60.0), &[], false).is_empty());
    }

    #[test]
    fn a_far_car_box_off_the_ground_or_near_is_refused() {
        // Its bottom row meets the ground at 30 m: half the depth its height says.
        assert!(far_cars(far_car_box(60.0, 30.0), &[], true).is_empty());
        // Its bottom is above the horizon: no ground under it.
        let floating = Box2::new(800.0, 160.0, 840.0, 178.0);
        assert!(far_cars(floating, &[], true).is_empty());
        // 30 m by height and foot: a car that near leaves a cluster, and there is none.
        assert!(far_cars(far_car_box(30.0, 30.0), &[], true).is_empty());
        // Behind a sign 15 m away, 1.4-2.6 m above the road (background: it floats), over the
        // box's columns u 800-840 (y -3.8 to -4.7 m) and its rows above v 202: most of the
        // returns in the box are the sign's.
        let sign = SceneBox {
            cx: 15.0,
            cy: -4.27,
            l: 0.3,
            w: 1.6,
            h: 1.2,
            bottom: -0.33,
        };
        assert!(far_cars(far_car_box(60.0, 60.0), &[sign], true).is_empty());
        // The same sign beside the box's columns leaves the car.
        let aside = SceneBox { cy: -2.0, ..sign };
        assert_eq!(far_cars(far_car_box(60.0, 60.0), &[aside], true).len(), 1);
    }

    /// A car (4.0 x 1.7 x 1.5 m, its length along x) at (cx, cy); a car detection on its
    /// cluster's image box; the fused object's 3D box.
    fn fuse_car(cx: f32, cy: f32) -> Box3d {
        let b = SceneBox {
            cx,
            cy,
            l: 4.0,
            w: 1.7,
            h: 1.5,
            bottom: -1.73,
        };
        let objects = fuse_one(b, |bbox| {
            vec![RawDetection {
                bbox,
                score: 0.9,
                coco: CocoClass::CAR,
            }]
        });
        assert_eq!(objects.len(), 1, "{objects:?}");
        assert_eq!(objects[0].class_id, Class::Car);
        objects[0].box_3d.clone().unwrap()
    }

    /// Degrees between a yaw and the x axis, front and back alike.
    fn off_x_deg(yaw: f32) -> f32 {
        let d = yaw.rem_euclid(std::f32::consts::PI);
        d.min(std::f32::consts::PI - d).to_degrees()
    }

    #[test]
    fn an_l_shaped_car_gets_its_heading() {
        // Ahead and to the left: its back and its right side are seen, an L.
        let b = fuse_car(12.0, 5.0);
        assert!(off_x_deg(b.yaw) < 5.0, "yaw {:.1} deg", b.yaw.to_degrees());
        assert!(!b.heading_ambiguous);
        assert!((b.size[0] - 4.0).abs() < 0.5, "length {:?}", b.size);
        // KITTI's rotation_y of a car along the Velodyne x axis (the camera's z) is -pi/2.
        let ry = b.rotation_y.rem_euclid(std::f32::consts::PI);
        assert!(
            (ry - std::f32::consts::FRAC_PI_2).abs() < 5f32.to_radians(),
            "ry {ry}"
        );
    }

    #[test]
    fn a_car_seen_from_behind_is_long_along_the_line_of_sight() {
        // Straight ahead: only its back (1.7 m across the line of sight) is seen.
        let b = fuse_car(15.0, 0.0);
        assert!(off_x_deg(b.yaw) < 5.0, "yaw {:.1} deg", b.yaw.to_degrees());
        assert!(b.heading_ambiguous, "the length was guessed");
        assert!(
            (b.size[0] - 3.9).abs() < 0.2,
            "completed to the car's length: {:?}",
            b.size
        );
    }
}
