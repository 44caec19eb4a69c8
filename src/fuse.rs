//! Fusion: detections x clusters -> objects, and a label for every point.
//!
//! - Gating (R-YOLO default): a detection survives when its IoU with some cluster's box, or
//!   its intersection over the smaller of the two boxes, is at least 0.5. The projected box of
//!   a cluster is shorter than the object, so "inside the ROI" would throw true detections away.
//! - Matching, best detection first: the clusters whose box lies mostly inside the detection
//!   are candidates; the one overlapping it most sets the depth, and the other candidates within
//!   the class's length of that depth join it. One detection over several over-segmented
//!   clusters becomes one object (the paper's Fig. 5 -> Fig. 6).
//! - The LiDAR corrects the camera where the COCO model is weak: a bicycle detection joins the
//!   person riding it (union box), and a "person" whose cluster is long on the ground is a
//!   cyclist.
//! - Clusters no detection explains are reported as `obstacle`s: never dropped.

use crate::api::{Box2, Box3d, Class, Object, Source};
use crate::detect::RawDetection;
use crate::frame::Calib;
use crate::segment::{Cluster, Segmentation, ViewIdx};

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
        /// is its rider.
        pub rider_ios: f32 = 0.3,
        /// A person whose footprint is at least this long (metres) rides a bicycle ...
        pub cyclist_min_length_m: f32 = 1.1,
        /// ... when the long side runs within acos(this) of the line of sight ...
        pub cyclist_radial_cos: f32 = 0.7,
        /// ... or the image box is at least this wide for its height (seen from the side).
        pub cyclist_min_aspect: f32 = 0.9,
        /// A footprint thinner than this is one face seen: if it runs across the line of sight
        /// it is the object's back or front, not its side.
        pub thin_face_m: f32 = 0.4,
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
    }
}

impl FuseParams {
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
    /// Keep only detections that overlap a cluster.
    pub gate: bool,
    /// What is left of a partly claimed cluster stays an obstacle when it has this many
    /// points (segmentation's `min_points`).
    pub min_points: usize,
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

/// The clusters and points one detection takes.
struct Claim {
    members: Vec<u32>,
    points: Vec<ViewIdx>,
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
    for d in &dets {
        let claim = claim(d, seg, &mut claims, p);
        if claim.points.is_empty() {
            objects.push(camera_object(d));
            continue;
        }
        for &vi in &claim.points {
            claims.used[vi.get()] = true;
        }
        let clusters = claim.members.iter().map(|&i| &seg.clusters[i as usize]);
        let geom = Geometry::of(&claim.points, seg, weighted_ground(clusters));
        let class = classify(d, &dets, &geom, p);
        for &vi in &claim.points {
            labels[seg.at(vi).idx.get()] = class;
        }
        let name = if class == d.class() {
            d.coco.wire_name()
        } else {
            class.name()
        };
        objects.push(Object {
            id: 0,
            class: name.to_string(),
            class_id: class,
            score: Some(d.score),
            source: Source::Fused,
            box_2d: d.bbox,
            clusters: claim.members,
            num_points: claim.points.len() as u32,
            box_3d: Some(geom.box3d(class, input.calib, p, p.complete_boxes)),
            distance_m: Some(geom.distance),
        });
    }
    objects.extend(leftover_obstacles(input, &claims, p));
    for (k, o) in objects.iter_mut().enumerate() {
        o.id = k as u32;
    }
    Fused { objects, labels }
}

/// The detections fusion considers, best first: bicycles joined with their riders, and
/// (when gating) only those overlapping some cluster's box.
fn candidates(input: &FuseInput, p: &FuseParams) -> Vec<RawDetection> {
    let mut dets = input.detections.to_vec();
    join_bicycles_and_riders(&mut dets, p.rider_ios);
    if input.gate {
        let clusters = &input.seg.clusters;
        dets.retain(|d| {
            clusters.iter().any(|c| {
                d.bbox.iou(&c.image_box) >= p.gate_iou || d.bbox.ios(&c.image_box) >= p.gate_ios
            })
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
fn claim(d: &RawDetection, seg: &Segmentation, claims: &mut Claims, p: &FuseParams) -> Claim {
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
    let used = &claims.used;
    let free = |vi: &&ViewIdx| !used[vi.get()];
    let inside = |vi: &&ViewIdx| {
        let vp = seg.at(**vi);
        d.bbox.contains(vp.u, vp.v, p.box_tolerance_px)
    };
    let free_inside = |i: usize| clusters[i].view_points.iter().filter(free).filter(inside);
    let mut out = Claim {
        members: Vec::new(),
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
    let tol = p.depth_tolerance(d.class());
    let near = |r: f32| r >= base - p.depth_slack_m && r <= base + tol;
    for &(i, is_whole) in &cands {
        let c = &clusters[i];
        let before = out.points.len();
        if is_whole && near(c.distance) {
            out.points.extend(c.view_points.iter().filter(free));
            claims.whole[i] = true;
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

/// The class the LiDAR agrees with: a person long on the ground is a cyclist, unless another
/// person detection touches this one (two people side by side are long too: 000142, two
/// people 35 m away at IoU 0.18, were a "cyclist").
fn classify(d: &RawDetection, dets: &[RawDetection], geom: &Geometry, p: &FuseParams) -> Class {
    if d.class() != Class::Pedestrian {
        return d.class();
    }
    let crowd = dets.iter().any(|o| {
        o.class() == Class::Pedestrian && !std::ptr::eq(o, d) && o.bbox.intersection(&d.bbox) > 0.0
    });
    if !crowd && geom.looks_like_bicycle(&d.bbox, p) {
        Class::Cyclist
    } else {
        d.class()
    }
}

/// A detection with nothing in the LiDAR behind it (it passed the gate, when on, by
/// overlapping some cluster): no 3D geometry.
fn camera_object(d: &RawDetection) -> Object {
    Object {
        id: 0,
        class: d.coco.wire_name().to_string(),
        class_id: d.class(),
        score: Some(d.score),
        source: Source::Camera,
        box_2d: d.bbox,
        clusters: vec![],
        num_points: 0,
        box_3d: None,
        distance_m: None,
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
            source: Source::Lidar,
            box_2d,
            clusters: vec![i as u32],
            num_points: rest.len() as u32,
            box_3d: Some(geom.box3d(Class::Obstacle, input.calib, p, false)),
            distance_m: Some(geom.distance),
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
fn join_bicycles_and_riders(dets: &mut Vec<RawDetection>, rider_ios: f32) {
    let mut i = 0;
    while i < dets.len() {
        if dets[i].class() == Class::Cyclist {
            let bike = dets[i].bbox;
            let rider = (0..dets.len())
                .filter(|&j| dets[j].class() == Class::Pedestrian)
                .filter(|&j| dets[j].bbox.ios(&bike) >= rider_ios)
                .max_by(|&a, &b| dets[a].bbox.ios(&bike).total_cmp(&dets[b].bbox.ios(&bike)));
            if let Some(j) = rider {
                let r = dets.remove(j);
                if j < i {
                    i -= 1;
                }
                let d = &mut dets[i];
                d.bbox = d.bbox.union(&r.bbox);
                d.score = d.score.max(r.score);
            }
        }
        i += 1;
    }
}

/// The 3D extent of a set of clusters.
struct Geometry {
    xy: Vec<[f32; 2]>,
    z_max: f32,
    ground_z: f32,
    distance: f32,
}

impl Geometry {
    fn of(points: &[ViewIdx], seg: &Segmentation, ground_z: f32) -> Geometry {
        let mut g = Geometry {
            xy: Vec::with_capacity(points.len()),
            z_max: f32::NEG_INFINITY,
            ground_z,
            distance: f32::INFINITY,
        };
        for &vi in points {
            let vp = seg.at(vi);
            g.xy.push([vp.x, vp.y]);
            g.z_max = g.z_max.max(vp.z);
            g.distance = g.distance.min(vp.range);
        }
        g
    }

    /// Minimum-area rectangle of the footprint: (centre, (a, b) side lengths, angle of a).
    fn rectangle(&self) -> ([f32; 2], [f32; 2], f32) {
        let step = (self.xy.len() / 256).max(1);
        let mut best = (f32::INFINITY, [0.0f32; 2], [0.0f32; 2], 0.0f32);
        for k in 0..30 {
            let th = (k as f32 * 3.0).to_radians();
            let (s, c) = th.sin_cos();
            let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
            for q in self.xy.iter().step_by(step) {
                let a = c * q[0] + s * q[1];
                let b = -s * q[0] + c * q[1];
                lo = [lo[0].min(a), lo[1].min(b)];
                hi = [hi[0].max(a), hi[1].max(b)];
            }
            let ext = [hi[0] - lo[0], hi[1] - lo[1]];
            let a = ext[0] * ext[1] + 1e-3 * (ext[0] + ext[1]);
            if a < best.0 {
                let (ca, cb) = ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0);
                best = (a, [c * ca - s * cb, s * ca + c * cb], ext, th);
            }
        }
        (best.1, best.2, best.3)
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
        if long < p.cyclist_min_length_m {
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
        let axis_a = [c, s];
        let axis_b = [-s, c];
        // Which side is the object's length? The longer one, except for a thin "I" (only one
        // face seen): a face across the line of sight is the object's back or front.
        let (long, short) = if ext[0] >= ext[1] { (0, 1) } else { (1, 0) };
        let axes = [axis_a, axis_b];
        let mut len_axis = long;
        if ext[short] < p.thin_face_m {
            let r = (center[0].hypot(center[1])).max(1e-3);
            let ray = [center[0] / r, center[1] / r];
            let face = axes[long];
            if (face[0] * ray[0] + face[1] * ray[1]).abs() < p.across_ray_cos {
                len_axis = short;
            }
        }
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
        let yaw = la[1].atan2(la[0]);
        let h = (self.z_max - self.ground_z).max(0.1);
        let center3 = [center[0], center[1], self.ground_z + h / 2.0];
        let location_cam = calib.velo_to_cam([center[0], center[1], self.ground_z]);
        // KITTI rotation_y is about the camera's y (down) axis, 0 along the camera's x (right).
        let d = calib.velo_dir_to_cam([la[0], la[1], 0.0]);
        let mut ry = -d[2].atan2(d[0]);
        // The length axis has no front/back from the LiDAR alone; keep ry in (-pi/2, pi/2].
        if ry > std::f32::consts::FRAC_PI_2 {
            ry -= std::f32::consts::PI;
        } else if ry <= -std::f32::consts::FRAC_PI_2 {
            ry += std::f32::consts::PI;
        }
        Box3d {
            center: center3,
            size: [size[0], size[1], h],
            yaw,
            location_cam,
            rotation_y: ry,
        }
    }
}
