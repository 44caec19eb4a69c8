//! Image boxes of partly hidden cars. A detector boxes what it sees, so the side of a parked
//! car that a nearer car hides ends where the nearer car begins; KITTI labels (and a labeller)
//! box the whole car. Where a nearer cluster covers a side of an object's box, that side is an
//! occlusion edge, and the object's completed 3D box, projected, says how far the object goes
//! on behind the occluder.

use super::{Found, FuseParams};
use crate::class::Class;
use crate::frame::Calib;
use crate::geom::Box2;
use crate::project::image_box_of;
use crate::segment::Segmentation;

/// Moves each side of a fused car's image box that a nearer cluster hides out to where the
/// projection of its 3D box ends, no further than the occluder reaches.
pub(super) fn extend_hidden_sides(
    objects: &mut [Found],
    seg: &Segmentation,
    calib: &Calib,
    p: &FuseParams,
) {
    let rows = calib.image_rows();
    for o in objects.iter_mut() {
        let (Some(b3), Some(distance)) = (&o.box_3d, o.distance_m) else {
            continue;
        };
        // A car's body fills its box; a person's limbs, not the footprint, set the image box.
        // A guessed heading puts the completed length on a guessed side.
        if o.class_id != Class::Car || b3.heading_ambiguous {
            continue;
        }
        let Some(whole) = image_box_of(&rows, b3) else {
            continue;
        };
        let b = o.box_2d;
        let nearer = seg.clusters_by_id().filter(|(i, c)| {
            !o.clusters.contains(i)
                && c.distance + p.occluder_margin_m <= distance
                && c.image_box.y1 < b.y2
                && c.image_box.y2 > b.y1
        });
        let tol = p.occluder_tolerance_px;
        let (mut x1, mut x2) = (b.x1, b.x2);
        for (_, c) in nearer {
            let ob = &c.image_box;
            if ob.x1 - tol <= b.x1 && b.x1 <= ob.x2 + tol {
                x1 = x1.min(whole.x1.max(ob.x1));
            }
            if ob.x1 - tol <= b.x2 && b.x2 <= ob.x2 + tol {
                x2 = x2.max(whole.x2.min(ob.x2));
            }
        }
        o.box_2d = Box2::new(x1, b.y1, x2, b.y2);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::ImageSize;
    use crate::class::CocoClass;
    use crate::detect::RawDetection;
    use crate::fuse::fixtures::fused;
    use crate::fuse::{fuse, FuseInput};
    use crate::segment::synthetic::{camera, flat, scan, SceneBox, CAR};
    use crate::segment::{segment, Params};

    /// A 0.5 m post at 7 m, covering bearings 17-22 deg right: in front of the right part of
    /// the car's back (13.8-20.3 deg).
    const POST: SceneBox = SceneBox {
        cx: 7.0,
        cy: -2.5,
        l: 0.5,
        w: 0.5,
        h: 1.8,
        bottom: -1.73,
    };

    /// `car` and `others`, ray-cast; a car detection on the image box of the car's visible
    /// returns (what a detector boxes); that box and the fused car's.
    fn fused_car(car: SceneBox, others: &[SceneBox]) -> (Box2, Box2) {
        let calib = camera();
        let mut boxes = vec![car];
        boxes.extend_from_slice(others);
        let pts = scan(flat, &boxes, 2000);
        let seg = segment(&pts, &calib, 1242, 375, &Params::default());
        assert_eq!(seg.clusters.len(), boxes.len(), "a cluster per box");
        let far = seg
            .clusters
            .iter()
            .max_by(|a, b| a.distance.total_cmp(&b.distance))
            .unwrap();
        let seen = far.image_box;
        let detections = [RawDetection {
            bbox: seen,
            score: 0.9,
            coco: CocoClass::CAR,
        }];
        let input = FuseInput {
            detections: &detections,
            seg: &seg,
            calib: &calib,
            scan: &pts,
            gate: true,
            score_threshold: 0.3,
            image: ImageSize {
                width: 1242,
                height: 375,
            },
            min_points: 5,
        };
        let objects = fuse(&input, &FuseParams::default()).objects;
        let car: Vec<_> = objects
            .iter()
            .filter(|o| o.class_id == Class::Car)
            .collect();
        assert_eq!(car.len(), 1, "{objects:?}");
        (seen, car[0].box_2d)
    }

    #[test]
    fn a_car_half_hidden_by_a_nearer_post_gets_its_whole_width() {
        let truth = CAR.image_box();
        // Unhidden, the detector's box is the car's own: nothing moves.
        let (seen, fused) = fused_car(CAR, &[]);
        assert!(seen.iou(&truth) > 0.8, "{seen:?} vs {truth:?}");
        assert_eq!(fused, seen);
        // The post hides the right part of the car's back, and the detector's box ends at it.
        let (seen, fused) = fused_car(CAR, &[POST]);
        let hidden = truth.x2 - seen.x2;
        assert!(hidden > 30.0, "the post hides {hidden} px: {seen:?}");
        // The right side goes out to the car's end behind the post, within a tenth of what
        // was hidden; the seen left side, top and bottom stay.
        assert!(
            (fused.x2 - truth.x2).abs() < 0.1 * hidden,
            "{fused:?} vs {truth:?}"
        );
        assert_eq!((fused.x1, fused.y1, fused.y2), (seen.x1, seen.y1, seen.y2));
        assert!(fused.iou(&truth) > 0.85, "{fused:?} vs {truth:?}");
    }

    #[test]
    fn a_side_moves_only_for_a_car_whose_heading_was_seen() {
        // The post alone: its cluster; a car's box cut where the post begins.
        let calib = camera();
        let seg = segment(
            &scan(flat, &[POST], 2000),
            &calib,
            1242,
            375,
            &Params::default(),
        );
        assert_eq!(seg.clusters.len(), 1);
        let truth = CAR.image_box();
        let cut = Box2 {
            x2: seg.clusters[0].image_box.x1,
            ..truth
        };
        let moved = |class: Class, heading_ambiguous: bool| {
            let mut o = [fused(&CAR, class, cut)];
            o[0].box_3d.as_mut().unwrap().heading_ambiguous = heading_ambiguous;
            extend_hidden_sides(&mut o, &seg, &calib, &FuseParams::default());
            o[0].box_2d
        };
        let seen = moved(Class::Car, false);
        assert!((seen.x2 - truth.x2).abs() < 0.5, "{seen:?} vs {truth:?}");
        assert_eq!((seen.x1, seen.y1, seen.y2), (cut.x1, cut.y1, cut.y2));
        assert_eq!(moved(Class::Car, true), cut, "a guessed heading");
        assert_eq!(moved(Class::Pedestrian, false), cut, "not a car");
    }
}
