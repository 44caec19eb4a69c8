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

use crate::api::{label, Box3d, Detection, Object, Source};
use crate::detect::{area, intersection, iou};
use crate::frame::Calib;
use crate::segment::{Cluster, Segmentation};

#[derive(Debug, Clone, PartialEq)]
pub struct FuseParams {
    pub gate_iou: f32,
    pub gate_ios: f32,
    /// A cluster is a candidate for a detection when this share of its box is inside it.
    pub cover: f32,
    /// A person whose footprint is at least this long (metres) rides a bicycle.
    pub cyclist_min_length_m: f32,
    /// Complete partially seen objects to the class's typical size, away from the sensor.
    pub complete_boxes: bool,
}

impl Default for FuseParams {
    fn default() -> Self {
        FuseParams {
            gate_iou: 0.5,
            gate_ios: 0.5,
            cover: 0.5,
            cyclist_min_length_m: 1.1,
            complete_boxes: true,
        }
    }
}

/// Typical (length, width) of a class in metres (KITTI means), for depth tolerance and box
/// completion; `None` where sizes vary too much to complete.
fn prior(class_id: u8) -> Option<(f32, f32)> {
    match class_id {
        label::CAR => Some((3.9, 1.6)),
        label::PEDESTRIAN => Some((0.8, 0.6)),
        label::CYCLIST => Some((1.76, 0.6)),
        _ => None,
    }
}

/// How far behind the nearest matched cluster another cluster may lie and still be the same
/// object.
fn depth_tolerance(class_id: u8) -> f32 {
    match class_id {
        label::PEDESTRIAN => 1.0,
        label::CYCLIST => 2.0,
        label::CAR => 4.5,
        label::TRUCK => 10.0,
        _ => 2.5,
    }
}

/// A detection as fusion sees it.
#[derive(Debug, Clone)]
struct Det {
    class: String,
    class_id: u8,
    score: f32,
    b: [f32; 4],
}

fn det_class_id(name: &str) -> u8 {
    label::TABLE
        .iter()
        .find(|(_, n)| *n == name)
        .map(|(v, _)| *v)
        .unwrap_or(label::OTHER)
}

fn ios(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let m = area(a).min(area(b));
    if m <= 0.0 {
        0.0
    } else {
        intersection(a, b) / m
    }
}

/// Output of fusion.
pub struct Fused {
    pub objects: Vec<Object>,
    pub labels: Vec<u8>,
}

/// `boxes[i]` is the tight image box of `seg.clusters[i]`.
#[allow(clippy::too_many_arguments)]
pub fn fuse(
    detections: &[Detection],
    seg: &Segmentation,
    boxes: &[[f32; 4]],
    calib: &Calib,
    n_points: usize,
    gate: bool,
    min_points: usize,
    p: &FuseParams,
) -> Fused {
    let mut dets: Vec<Det> = detections
        .iter()
        .map(|d| Det {
            class: d.class.clone(),
            class_id: det_class_id(&d.class),
            score: d.score,
            b: d.box_2d,
        })
        .collect();
    join_bicycles_and_riders(&mut dets);
    if gate {
        dets.retain(|d| {
            boxes
                .iter()
                .any(|c| iou(&d.b, c) >= p.gate_iou || ios(&d.b, c) >= p.gate_ios)
        });
    }
    dets.sort_by(|a, b| b.score.total_cmp(&a.score));

    let clusters = &seg.clusters;
    // Per view point: already given to an object?
    let mut used = vec![false; seg.view.len()];
    let mut whole = vec![false; clusters.len()];
    let mut objects: Vec<Object> = Vec::new();
    let mut labels = seg.base_labels(n_points);

    for d in &dets {
        // Whole candidates: clusters mostly inside the detection (over-segmented parts of it).
        // Partial candidates: clusters the detection lies mostly inside (two people in one
        // cluster, a person against a hedge); they give only their points inside the box.
        let mut cands: Vec<(usize, bool)> = Vec::new();
        for (i, b) in boxes.iter().enumerate() {
            if whole[i] {
                continue;
            }
            let inter = intersection(b, &d.b);
            if inter <= 0.0 {
                continue;
            }
            if inter / area(b).max(1e-6) >= p.cover {
                cands.push((i, true));
            } else if inter / area(&d.b).max(1e-6) >= p.cover {
                cands.push((i, false));
            }
        }
        let inside = |vi: u32| {
            let vp = &seg.view[vi as usize];
            vp.u >= d.b[0] - 1.0
                && vp.u <= d.b[2] + 1.0
                && vp.v >= d.b[1] - 1.0
                && vp.v <= d.b[3] + 1.0
        };
        // The candidate with most free points inside the box sets the depth.
        let count_inside = |i: usize| {
            clusters[i]
                .view_points
                .iter()
                .filter(|&&vi| !used[vi as usize] && inside(vi))
                .count()
        };
        let primary = cands
            .iter()
            .map(|&(i, _)| (count_inside(i), i))
            .filter(|&(n, _)| n > 0)
            .max();
        let mut members: Vec<u32> = Vec::new();
        let mut points: Vec<u32> = Vec::new();
        if let Some((_, primary)) = primary {
            let base = clusters[primary]
                .view_points
                .iter()
                .filter(|&&vi| !used[vi as usize] && inside(vi))
                .map(|&vi| seg.view[vi as usize].range)
                .fold(f32::INFINITY, f32::min);
            let tol = depth_tolerance(d.class_id);
            let near = |r: f32| r >= base - 0.5 && r <= base + tol;
            for &(i, is_whole) in &cands {
                let c = &clusters[i];
                let before = points.len();
                if is_whole && near(c.distance) {
                    points.extend(
                        c.view_points
                            .iter()
                            .copied()
                            .filter(|&vi| !used[vi as usize]),
                    );
                    whole[i] = true;
                } else if !is_whole || i == primary {
                    points.extend(c.view_points.iter().copied().filter(|&vi| {
                        !used[vi as usize] && inside(vi) && near(seg.view[vi as usize].range)
                    }));
                }
                if points.len() > before {
                    members.push(i as u32);
                }
            }
        }
        members.sort_unstable();
        if points.is_empty() {
            // Nothing in the LiDAR behind it: a camera-only object, which passed the gate
            // (when on) by overlapping some cluster.
            objects.push(Object {
                id: 0,
                class: d.class.clone(),
                class_id: d.class_id,
                score: Some(d.score),
                source: Source::Camera,
                box_2d: d.b,
                clusters: vec![],
                num_points: 0,
                box_3d: None,
                distance_m: None,
            });
            continue;
        }
        for &vi in &points {
            used[vi as usize] = true;
        }
        let mut class_id = d.class_id;
        let mut class = d.class.clone();
        let ground_z = weighted_ground(members.iter().map(|&i| &clusters[i as usize]));
        let geom = Geometry::of(&points, seg, ground_z);
        // Two people side by side are long too: not when another person detection touches
        // this one at all (000142: two people 35 m away, boxes at IoU 0.18, were a "cyclist").
        let crowd = dets.iter().any(|o| {
            o.class_id == label::PEDESTRIAN && !std::ptr::eq(o, d) && intersection(&o.b, &d.b) > 0.0
        });
        if class_id == label::PEDESTRIAN
            && !crowd
            && geom.looks_like_bicycle(&d.b, p.cyclist_min_length_m)
        {
            class_id = label::CYCLIST;
            class = "cyclist".into();
        }
        let box_3d = geom.box3d(class_id, calib, p.complete_boxes);
        for &vi in &points {
            labels[seg.view[vi as usize].idx as usize] = class_id;
        }
        objects.push(Object {
            id: 0,
            class,
            class_id,
            score: Some(d.score),
            source: Source::Fused,
            box_2d: d.b,
            clusters: members,
            num_points: points.len() as u32,
            box_3d: Some(box_3d),
            distance_m: Some(geom.distance),
        });
    }

    // What no detection explained stays an obstacle: whole clusters, and what is left of
    // partly used ones when it is still an object's worth of points.
    for (i, c) in clusters.iter().enumerate() {
        if whole[i] {
            continue;
        }
        let rest: Vec<u32> = c
            .view_points
            .iter()
            .copied()
            .filter(|&vi| !used[vi as usize])
            .collect();
        if rest.len() < c.view_points.len() && rest.len() < min_points {
            continue;
        }
        if rest.is_empty() {
            continue;
        }
        let geom = Geometry::of(&rest, seg, c.ground_z);
        let box_2d = if rest.len() == c.view_points.len() {
            boxes[i]
        } else {
            image_box(&rest, seg)
        };
        objects.push(Object {
            id: 0,
            class: "obstacle".into(),
            class_id: label::OBSTACLE,
            score: None,
            source: Source::Lidar,
            box_2d,
            clusters: vec![i as u32],
            num_points: rest.len() as u32,
            box_3d: Some(geom.box3d(label::OBSTACLE, calib, false)),
            distance_m: Some(geom.distance),
        });
    }
    for (k, o) in objects.iter_mut().enumerate() {
        o.id = k as u32;
    }
    Fused { objects, labels }
}

fn weighted_ground<'a>(clusters: impl Iterator<Item = &'a Cluster>) -> f32 {
    let (mut s, mut n) = (0.0f32, 0usize);
    for c in clusters {
        s += c.ground_z * c.points.len() as f32;
        n += c.points.len();
    }
    s / n.max(1) as f32
}

fn image_box(points: &[u32], seg: &Segmentation) -> [f32; 4] {
    points.iter().fold(
        [
            f32::INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
        ],
        |b, &vi| {
            let vp = &seg.view[vi as usize];
            [
                b[0].min(vp.u),
                b[1].min(vp.v),
                b[2].max(vp.u + 1.0),
                b[3].max(vp.v + 1.0),
            ]
        },
    )
}

/// A bicycle seen with a person on it is one cyclist: the union of both boxes, the better
/// score. (This COCO model rarely sees the bicycle of a small cyclist; the LiDAR rule below
/// covers that case.)
fn join_bicycles_and_riders(dets: &mut Vec<Det>) {
    let mut i = 0;
    while i < dets.len() {
        if dets[i].class_id == label::CYCLIST {
            let bike = dets[i].b;
            let rider = (0..dets.len())
                .filter(|&j| dets[j].class_id == label::PEDESTRIAN)
                .filter(|&j| ios(&dets[j].b, &bike) >= 0.3)
                .max_by(|&a, &b| ios(&dets[a].b, &bike).total_cmp(&ios(&dets[b].b, &bike)));
            if let Some(j) = rider {
                let r = dets.remove(j);
                if j < i {
                    i -= 1;
                }
                let d = &mut dets[i];
                d.b = [
                    d.b[0].min(r.b[0]),
                    d.b[1].min(r.b[1]),
                    d.b[2].max(r.b[2]),
                    d.b[3].max(r.b[3]),
                ];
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
    fn of(points: &[u32], seg: &Segmentation, ground_z: f32) -> Geometry {
        let mut g = Geometry {
            xy: Vec::with_capacity(points.len()),
            z_max: f32::NEG_INFINITY,
            ground_z,
            distance: f32::INFINITY,
        };
        for &vi in points {
            let vp = &seg.view[vi as usize];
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
    fn looks_like_bicycle(&self, b: &[f32; 4], min_length: f32) -> bool {
        let (center, ext, th) = self.rectangle();
        let (long, axis) = if ext[0] >= ext[1] {
            (ext[0], th)
        } else {
            (ext[1], th + std::f32::consts::FRAC_PI_2)
        };
        if long < min_length {
            return false;
        }
        let ray = center[1].atan2(center[0]);
        let radial = (axis - ray).cos().abs() > 0.7;
        let aspect = (b[2] - b[0]) / (b[3] - b[1]).max(1.0);
        radial || aspect >= 0.9
    }

    fn box3d(&self, class_id: u8, calib: &Calib, complete: bool) -> Box3d {
        let (mut center, ext, th) = self.rectangle();
        let (s, c) = th.sin_cos();
        let axis_a = [c, s];
        let axis_b = [-s, c];
        // Which side is the object's length? The longer one, except for a thin "I" (only one
        // face seen): a face across the line of sight is the object's back or front.
        let (long, short) = if ext[0] >= ext[1] { (0, 1) } else { (1, 0) };
        let axes = [axis_a, axis_b];
        let mut len_axis = long;
        if ext[short] < 0.4 {
            let r = (center[0].hypot(center[1])).max(1e-3);
            let ray = [center[0] / r, center[1] / r];
            let face = axes[long];
            if (face[0] * ray[0] + face[1] * ray[1]).abs() < 0.5 {
                len_axis = short;
            }
        }
        let wid_axis = 1 - len_axis;
        let mut size = [ext[len_axis], ext[wid_axis]];
        if let (true, Some((pl, pw))) = (complete, prior(class_id)) {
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
