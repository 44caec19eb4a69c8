//! The LiDAR gate: which detections fusion considers at all. A detection passes when some
//! cluster's image box matches its own (IoU or intersection over the smaller), or, failing
//! that, when it holds a share of some cluster's points (a far car merged with a neighbour is
//! a strip that only partly overlaps its box); a far road user too thinly seen to cluster may
//! pass on the LiDAR's ground instead (`far`).

use super::{far, Candidate, FuseInput, FuseParams};
use crate::geom::Box2;
use crate::segment::{Cluster, ClusterId, Segmentation, ViewPoint};

/// Whether a candidate passes the gate; marks it `far` when it passes as a far road user.
pub(super) fn passes(d: &mut Candidate, input: &FuseInput, p: &FuseParams) -> bool {
    let gated = p.gates(&d.bbox, &input.seg.clusters) || p.gates_by_points(&d.bbox, input.seg);
    d.far = !gated && p.far_camera && far::seen_by_camera_alone(d, input, p);
    gated || d.far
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
    pub(super) fn point_share_matches<'a>(
        &'a self,
        b: &'a Box2,
        seg: &'a Segmentation,
    ) -> impl Iterator<Item = ClusterId> + 'a {
        let on = self.gate_point_share > 0.0;
        seg.clusters_by_id()
            .filter(move |(_, c)| on && self.share_inside(c, b, seg) >= self.gate_point_share)
            .map(|(i, _)| i)
    }

    /// Does view point `vp` project into `b` (within `box_tolerance_px`)?
    pub(super) fn in_box(&self, vp: &ViewPoint, b: &Box2) -> bool {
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
}

#[cfg(test)]
mod tests {
    use crate::api::{Box2, Class, Object, Source};
    use crate::class::CocoClass;
    use crate::detect::RawDetection;
    use crate::fuse::fixtures::{face_box, fuse_scene_with, one};
    use crate::fuse::FuseParams;
    use crate::segment::synthetic::SceneBox;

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
}
