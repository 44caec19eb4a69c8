//! The 3D shape of what a detection claimed: the footprint's rectangle (an L-shape fit), which
//! side is the length, the heading, and the 3D box completed to the class's size away from the
//! sensor.

use super::lshape::{self, Rectangle};
use super::{facing, FuseParams};
use crate::api::{Box3d, Class, FacingEvidence};
use crate::frame::Calib;
use crate::segment::{Segmentation, ViewIdx};

/// The 3D extent of a set of clusters.
pub(super) struct Geometry {
    pub xy: Vec<[f32; 2]>,
    /// The points' heights, in the order of `xy`.
    pub z: Vec<f32>,
    pub z_max: f32,
    /// Sum of the points' heights (for their mean).
    pub z_sum: f32,
    pub ground_z: f32,
    pub distance: f32,
    /// The points' median reflectance.
    pub median_reflectance: f32,
    /// `rectangle()`, searched once: the class rules and the 3D box both read it.
    rect: std::cell::OnceCell<Rectangle>,
}

impl Geometry {
    pub fn of(points: &[ViewIdx], seg: &Segmentation, ground_z: f32) -> Geometry {
        let mut g = Geometry {
            xy: Vec::with_capacity(points.len()),
            z: Vec::with_capacity(points.len()),
            z_max: f32::NEG_INFINITY,
            z_sum: 0.0,
            ground_z,
            distance: f32::INFINITY,
            median_reflectance: 0.0,
            rect: std::cell::OnceCell::new(),
        };
        let mut reflectance = Vec::with_capacity(points.len());
        for &vi in points {
            let vp = seg.at(vi);
            reflectance.push(vp.reflectance);
            g.xy.push([vp.x, vp.y]);
            g.z.push(vp.z);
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

    /// The same points and ground with `more` returns (Velodyne x, y, z, reflectance) added,
    /// for the 3D box only: the distance and the reflectance stay those of the seen points.
    pub fn with_points(&self, more: &[[f32; 4]]) -> Geometry {
        let mut g = Geometry {
            xy: self.xy.clone(),
            z: self.z.clone(),
            z_max: self.z_max,
            z_sum: self.z_sum,
            ground_z: self.ground_z,
            distance: self.distance,
            median_reflectance: self.median_reflectance,
            rect: std::cell::OnceCell::new(),
        };
        for q in more {
            g.xy.push([q[0], q[1]]);
            g.z.push(q[2]);
            g.z_max = g.z_max.max(q[2]);
            g.z_sum += q[2];
        }
        g
    }

    /// Height of the highest point above the ground.
    pub fn height(&self) -> f32 {
        self.z_max - self.ground_z
    }

    /// The points' mean (Velodyne frame).
    pub fn mean(&self) -> [f32; 3] {
        let n = self.xy.len().max(1) as f32;
        let (sx, sy) = self
            .xy
            .iter()
            .fold((0.0, 0.0), |a, q| (a.0 + q[0], a.1 + q[1]));
        [sx / n, sy / n, self.z_sum / n]
    }

    /// How wide the points spread across the line of sight from the sensor to their mean
    /// (metres): a car shows at least its width from any side, a person half a metre.
    pub fn across_ray(&self) -> f32 {
        let [mx, my, _] = self.mean();
        let n = (mx * mx + my * my).sqrt();
        if n <= 0.0 {
            return 0.0;
        }
        let (ax, ay) = (-my / n, mx / n);
        let (lo, hi) = self
            .xy
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), q| {
                let t = ax * q[0] + ay * q[1];
                (lo.min(t), hi.max(t))
            });
        (hi - lo).max(0.0)
    }

    /// The footprint's rectangle: (centre, (a, b) side lengths, angle of a). The heading is
    /// the L-shape search of Zhang et al. (2017), closeness criterion: a LiDAR sees the one
    /// or two faces that look at it, so the right rectangle is the one whose nearer edges the
    /// points hug, not the one of least area (partly seen cars come out a quarter turn off).
    pub fn rectangle(&self) -> Rectangle {
        *self.rect.get_or_init(|| lshape::fit(&self.xy))
    }

    /// Does the footprint end at `end` (its middle; `across` the end's direction, `span` its
    /// length) lie at the image's left or right edge, or out of view?
    fn cut_by_view(
        &self,
        end: [f32; 2],
        across: [f32; 2],
        span: f32,
        rows: &[[f32; 4]; 3],
        width: u32,
        p: &FuseParams,
    ) -> bool {
        let z = (self.ground_z + self.z_max) / 2.0;
        [-0.5f32, 0.5].into_iter().any(|side| {
            let q = [
                end[0] + across[0] * span * side,
                end[1] + across[1] * span * side,
                z,
            ];
            match crate::project::project(rows, q) {
                Some((u, _, _)) => u <= p.side_edge_px || u >= width as f32 - p.side_edge_px,
                None => true,
            }
        })
    }

    /// The 3D box, completed to `class`'s size when `complete`: away from the sensor (the
    /// near face is the one seen), or across the image's side edge where the view cut the
    /// footprint (`width`: the image's, pixels).
    pub fn box3d(
        &self,
        class: Class,
        calib: &Calib,
        width: u32,
        p: &FuseParams,
        complete: bool,
    ) -> Box3d {
        let (mut center, ext, th) = self.rectangle();
        let (s, c) = th.sin_cos();
        let axes = [[c, s], [-s, c]];
        let (len_axis, guessed) = length_axis(center, ext, axes, p.prior(class), p);
        let wid_axis = 1 - len_axis;
        let mut size = [ext[len_axis], ext[wid_axis]];
        // The box completed away from the sensor, whose near end is the one seen: what the
        // facing cues read, wherever the box itself is completed.
        let mut seen_near = center;
        if let (true, Some((pl, pw))) = (complete, p.prior(class)) {
            let rows = calib.image_rows();
            for (k, (axis, want)) in [(axes[len_axis], pl), (axes[wid_axis], pw)]
                .into_iter()
                .enumerate()
            {
                if size[k] < want {
                    let other = axes[if k == 0 { wid_axis } else { len_axis }];
                    let ends = [1.0f32, -1.0].map(|dir| {
                        let reach = dir * size[k] / 2.0;
                        let end = [center[0] + axis[0] * reach, center[1] + axis[1] * reach];
                        self.cut_by_view(end, other, size[1 - k], &rows, width, p)
                    });
                    let away = if axis[0] * center[0] + axis[1] * center[1] >= 0.0 {
                        1.0
                    } else {
                        -1.0
                    };
                    let grow = match ends {
                        [true, false] => 1.0,
                        [false, true] => -1.0,
                        _ => away,
                    };
                    let half = (want - size[k]) / 2.0;
                    let at = |c: [f32; 2], dir: f32| {
                        [c[0] + axis[0] * half * dir, c[1] + axis[1] * half * dir]
                    };
                    center = at(center, grow);
                    seen_near = at(seen_near, away);
                    size[k] = want;
                }
            }
        }
        let (sign, evidence) = facing::facing(self, class, seen_near, axes[len_axis], size[0], p);
        let la = [axes[len_axis][0] * sign, axes[len_axis][1] * sign];
        let h = (self.z_max - self.ground_z).max(0.1);
        Box3d {
            center: [center[0], center[1], self.ground_z + h / 2.0],
            size: [size[0], size[1], h],
            yaw: la[1].atan2(la[0]),
            location_cam: calib.velo_to_cam([center[0], center[1], self.ground_z]),
            rotation_y: rotation_y(calib, la),
            heading_ambiguous: guessed,
            facing_known: evidence != FacingEvidence::Prior,
            facing_evidence: evidence,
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

/// KITTI's rotation_y of a facing direction (Velodyne x, y): about the camera's y (down)
/// axis, 0 along the camera's x (right), in (-pi, pi].
fn rotation_y(calib: &Calib, facing: [f32; 2]) -> f32 {
    let d = calib.velo_dir_to_cam([facing[0], facing[1], 0.0]);
    -d[2].atan2(d[0])
}

#[cfg(test)]
mod tests {
    use crate::api::{Box3d, Class};
    use crate::class::CocoClass;
    use crate::detect::RawDetection;
    use crate::fuse::fixtures::fuse_one;
    use crate::segment::synthetic::SceneBox;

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
    fn a_car_the_view_cuts_is_completed_out_of_view() {
        // Beside the sensor on the left (x 1.0-5.0 m, near side 2.35 m left): the camera's
        // left edge (41.6 deg off its axis) cuts its side at x 2.65 m; what is missing lies out
        // of view, behind that edge, not ahead of its front (5.0 m), where the view shows road.
        let b = fuse_car(3.0, 3.2);
        assert!(off_x_deg(b.yaw) < 5.0, "yaw {:.1} deg", b.yaw.to_degrees());
        let front = b.center[0] + b.size[0] / 2.0;
        assert!((front - 5.0).abs() < 0.2, "front {front}: {b:?}");
        assert!((b.center[0] - 3.0).abs() < 0.3, "centre {:?}", b.center);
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
