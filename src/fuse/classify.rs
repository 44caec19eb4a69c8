//! Class rules: where the LiDAR or a second detection corrects the COCO class. A bicycle
//! detection joins the person riding it (union box); a bicycle alone is a cyclist only when a
//! rider's head and shoulders stand over it in the points; a "person" whose points are a
//! bicycle's length across the line of sight is a cyclist seen side-on; a "car" longer and
//! taller than any car is a truck.

use super::shape::Geometry;
use super::{Candidate, FuseParams};
use crate::api::{Box2, Class, ClassEvidence};

/// A bicycle seen with a person on it is one cyclist: the union of both boxes, the better
/// score. (This COCO model rarely sees the bicycle of a small cyclist; the LiDAR rule in
/// `classify` covers that case.)
pub(super) fn join_bicycles_and_riders(dets: &mut Vec<Candidate>, p: &FuseParams) {
    let rides = |person: &Box2, bike: &Box2| {
        let centre = 0.5 * (person.x1 + person.x2);
        person.ios(bike) >= p.rider_ios
            && (bike.x1..=bike.x2).contains(&centre)
            && bike.y1 - person.y1 >= p.rider_above_share * bike.height()
    };
    let mut i = 0;
    while i < dets.len() {
        if dets[i].lone_bicycle() && dets[i].score >= p.rider_min_bicycle_score {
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

/// The class the LiDAR agrees with, and what decided it. The image decides where it can (a
/// bicycle box with its rider, joined before); the LiDAR only where it is decisive:
/// - a person whose footprint is a bicycle's length across the line of sight (seen side-on),
///   as tall as a rider, is a cyclist, unless another person detection touches this one (two
///   people side by side are as long). Along the line of sight it says nothing: a walker's
///   far, sparse returns spread 1-2 m along the ray as a bicycle's do;
/// - a car whose points are longer and taller than any car is a truck (a tanker is one
///   `car` box to this detector);
/// - a bicycle alone is a cyclist when a rider's head and shoulders stand over it: points as
///   high as a rider, no wider than one (a wall or a sign behind a parked bicycle is as high,
///   and wide).
pub(super) fn classify(
    d: &Candidate,
    dets: &[Candidate],
    geom: &Geometry,
    p: &FuseParams,
) -> (Class, ClassEvidence) {
    let joined = d.evidence();
    if d.lone_bicycle() {
        return if rider_over_bicycle(geom, p) {
            (Class::Cyclist, ClassEvidence::RiderPoints)
        } else {
            (d.class, joined)
        };
    }
    if d.class == Class::Car && p.car_size_check && too_big_for_a_car(geom, p) {
        return (Class::Truck, ClassEvidence::Size);
    }
    if d.class != Class::Pedestrian {
        return (d.class, joined);
    }
    let crowd = dets.iter().any(|o| {
        o.class == Class::Pedestrian && !std::ptr::eq(o, d) && o.bbox.intersection(&d.bbox) > 0.0
    });
    if !crowd && side_on_bicycle(geom, p) {
        (Class::Cyclist, ClassEvidence::Footprint)
    } else {
        (d.class, joined)
    }
}

/// The footprint's long side: its length and its direction (radians, Velodyne frame).
fn long_side(geom: &Geometry) -> ([f32; 2], f32, f32) {
    let (center, ext, th) = geom.rectangle();
    if ext[0] >= ext[1] {
        (center, ext[0], th)
    } else {
        (center, ext[1], th + std::f32::consts::FRAC_PI_2)
    }
}

/// Points longer than any car and taller than one: a truck, a bus, a tanker. Length alone
/// is no proof: a car and what stands behind it along the line of sight (a hedge, the next
/// parked car) make a footprint as long, at a car's height. Widths are not read: a partly
/// seen corner makes a footprint as wide as long.
fn too_big_for_a_car(geom: &Geometry, p: &FuseParams) -> bool {
    let (_, ext, _) = geom.rectangle();
    ext[0].max(ext[1]) > p.car_max_length_m && geom.height() >= p.truck_min_height_m
}

/// A person's points a bicycle's length long across the line of sight, as tall as a rider.
fn side_on_bicycle(geom: &Geometry, p: &FuseParams) -> bool {
    let (center, long, axis) = long_side(geom);
    let ray = center[1].atan2(center[0]);
    (p.cyclist_min_length_m..=p.cyclist_max_length_m).contains(&long)
        && (axis - ray).cos().abs() < p.cyclist_across_cos
        && geom.height() >= p.rider_min_height_m
}

/// Points over a bicycle as high as a rider's head, and no wider along the bicycle than a
/// rider's shoulders.
fn rider_over_bicycle(geom: &Geometry, p: &FuseParams) -> bool {
    let (_, _, axis) = long_side(geom);
    let (s, c) = axis.sin_cos();
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for (q, z) in geom.xy.iter().zip(&geom.z) {
        if z - geom.ground_z >= p.rider_min_height_m {
            let t = c * q[0] + s * q[1];
            lo = lo.min(t);
            hi = hi.max(t);
        }
    }
    hi >= lo && hi - lo <= p.rider_max_spread_m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::Object;
    use crate::class::CocoClass;
    use crate::detect::RawDetection;
    use crate::fuse::fixtures::{fuse_one, fuse_points, one};
    use crate::segment::synthetic::{flat, scan, SceneBox};

    /// A bicycle seen side-on 10 m ahead (1.7 m long across the line of sight, 0.5 m deep),
    /// `h` tall, with `more` boxes in the same cluster; a bicycle detection on the cluster's
    /// image box, and a person box from `top` bicycle heights above that box's top down to its
    /// middle.
    fn fuse_bicycle_with(h: f32, more: &[SceneBox], rider_top: Option<f32>) -> Vec<Object> {
        let b = SceneBox {
            cx: 10.0,
            cy: 1.0,
            l: 0.5,
            w: 1.7,
            h,
            bottom: -1.73,
        };
        let mut boxes = vec![b];
        boxes.extend_from_slice(more);
        let p = FuseParams {
            verify: true,
            ..FuseParams::default()
        };
        fuse_points(&scan(flat, &boxes, 2000), false, 0.3, &p, |bbox| {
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

    fn fuse_bicycle(h: f32, rider_top: Option<f32>) -> Vec<Object> {
        fuse_bicycle_with(h, &[], rider_top)
    }

    /// A rider's body over the bicycle's middle: 0.5 m wide, from 1.0 m to 1.75 m.
    const RIDER: SceneBox = SceneBox {
        cx: 10.0,
        cy: 1.0,
        l: 0.4,
        w: 0.5,
        h: 0.75,
        bottom: -0.73,
    };

    /// A shop sign 0.5 m behind the bicycle, as wide, from 1.3 m to 1.9 m.
    const SIGN: SceneBox = SceneBox {
        cx: 10.55,
        cy: 1.0,
        l: 0.1,
        w: 1.7,
        h: 0.6,
        bottom: -0.43,
    };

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
    fn a_bicycle_with_a_rider_in_the_points_or_under_a_person_box_is_a_cyclist() {
        // A rider's head 0.6 m over a 1.05 m bicycle: 0.57 of its box's height above it.
        for (more, rider_top, evidence) in [
            (&[RIDER][..], None, ClassEvidence::RiderPoints),
            (&[][..], Some(0.57), ClassEvidence::RiderBox),
            (&[RIDER][..], Some(0.57), ClassEvidence::RiderBox),
        ] {
            let objects = fuse_bicycle_with(1.05, more, rider_top);
            let what = format!("rider points {}, rider box {rider_top:?}", more.len());
            assert_eq!(objects.len(), 1, "{what}: {objects:?}");
            assert_eq!(objects[0].class_id, Class::Cyclist, "{what}");
            assert_eq!(objects[0].class, "cyclist");
            assert_eq!(objects[0].class_evidence, evidence, "{what}");
        }
    }

    #[test]
    fn a_parked_bicycle_under_a_sign_is_a_bicycle() {
        // The sign stands as high as a rider's head, but across the whole bicycle.
        let objects = fuse_bicycle_with(1.05, &[SIGN], None);
        assert!(!objects.is_empty());
        assert!(
            objects.iter().all(|o| o.class_id != Class::Cyclist),
            "{objects:?}"
        );
        assert!(objects.iter().any(|o| o.class == "bicycle"), "{objects:?}");
        // A bicycle block as tall as a rider all along (no head over the middle) is no rider.
        let block = fuse_bicycle(1.75, None);
        assert!(
            block.iter().all(|o| o.class_id != Class::Cyclist),
            "{block:?}"
        );
    }

    #[test]
    fn a_bicycle_along_the_line_of_sight_under_a_person_box_is_a_cyclist() {
        // A cyclist seen from behind 10 m ahead: 1.7 m along the ray, 0.6 m wide, 1.6 m
        // tall, a footprint a walker's spread returns also have; the image decides.
        let b = SceneBox {
            cx: 10.0,
            cy: 0.5,
            l: 1.7,
            w: 0.6,
            h: 1.6,
            bottom: -1.73,
        };
        let objects = fuse_one(b, |bbox| {
            let y1 = bbox.y1 - 0.57 * bbox.height();
            vec![
                RawDetection {
                    bbox,
                    score: 0.6,
                    coco: CocoClass::BICYCLE,
                },
                RawDetection {
                    bbox: Box2::new(bbox.x1, y1, bbox.x2, (bbox.y1 + bbox.y2) / 2.0),
                    score: 0.8,
                    coco: CocoClass::PERSON,
                },
            ]
        });
        assert_eq!(objects.len(), 1, "{objects:?}");
        assert_eq!(objects[0].class_id, Class::Cyclist);
        assert_eq!(objects[0].class_evidence, ClassEvidence::RiderBox);
    }

    /// A candidate from a detector box (x1, y1, x2, y2).
    fn det(b: [f32; 4], score: f32, coco: CocoClass) -> Candidate {
        Candidate::of(&RawDetection {
            bbox: Box2::new(b[0], b[1], b[2], b[3]),
            score,
            coco,
        })
    }

    #[test]
    fn a_rider_sits_over_the_bicycle_a_passer_by_does_not() {
        // 000011: a bicycle at 16 m, a pedestrian walking past it (the labels: a pedestrian)
        // whose box covers a third of the bicycle's from the side.
        let bike = [265.0, 209.0, 283.0, 248.0];
        let beside = det([240.0, 192.0, 271.0, 260.0], 0.78, CocoClass::PERSON);
        let mut dets = vec![beside.clone(), det(bike, 0.16, CocoClass::BICYCLE)];
        join_bicycles_and_riders(&mut dets, &FuseParams::default());
        assert_eq!(dets.len(), 2, "{dets:?}");
        assert!(dets.iter().all(|d| d.class != Class::Cyclist), "{dets:?}");
        // The same person centred over the bicycle, head 17 px (0.44 of it) above: a rider,
        // once the bicycle box scores as a detection would (this one's 0.16 does not).
        let over = det([259.0, 192.0, 290.0, 260.0], 0.78, CocoClass::PERSON);
        let mut dets = vec![over.clone(), det(bike, 0.16, CocoClass::BICYCLE)];
        join_bicycles_and_riders(&mut dets, &FuseParams::default());
        assert_eq!(dets.len(), 2, "{dets:?}");
        assert!(dets.iter().all(|d| d.class != Class::Cyclist), "{dets:?}");
        let mut dets = vec![over, det(bike, 0.45, CocoClass::BICYCLE)];
        join_bicycles_and_riders(&mut dets, &FuseParams::default());
        assert_eq!(dets.len(), 1, "{dets:?}");
        assert_eq!(dets[0].class, Class::Cyclist);
        assert_eq!(dets[0].bbox, Box2::new(259.0, 192.0, 290.0, 260.0));
        assert_eq!(dets[0].score, 0.78);
    }

    #[test]
    fn a_bicycle_the_detector_barely_sees_makes_no_rider() {
        // 000015 with the regions scaled to 0.91: a 0.74 "person" behind a parked bicycle
        // stands over a 0.09 bicycle box as a rider would. The class would rest on that box.
        let person = det([926.9, 179.3, 971.5, 255.6], 0.74, CocoClass::PERSON);
        let bike = [924.6, 205.5, 969.2, 264.4];
        let p = FuseParams::default();
        for (score, joined) in [(0.09, false), (0.29, false), (0.3, true), (0.6, true)] {
            let mut dets = vec![person.clone(), det(bike, score, CocoClass::BICYCLE)];
            join_bicycles_and_riders(&mut dets, &p);
            assert_eq!(dets.len() == 1, joined, "{score}: {dets:?}");
            assert_eq!(dets.iter().any(|d| d.class == Class::Cyclist), joined);
        }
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

    /// A person detection on a rider-tall footprint `along` x `across` the line of sight,
    /// 12 m ahead and `cy` to the left: the class fusion gives it, and why.
    fn person_on_footprint(along: f32, across: f32, cy: f32) -> (Class, ClassEvidence) {
        let b = SceneBox {
            cx: 12.0,
            cy,
            l: along,
            w: across,
            h: 1.75,
            bottom: -1.73,
        };
        let objects = fuse_one(b, |bbox| one(CocoClass::PERSON, bbox, 0.8));
        assert_eq!(objects.len(), 1, "{along} x {across} m: {objects:?}");
        (objects[0].class_id, objects[0].class_evidence)
    }

    #[test]
    fn a_person_a_bicycle_long_across_the_line_of_sight_is_a_cyclist() {
        let cyclist = (Class::Cyclist, ClassEvidence::Footprint);
        let walker = (Class::Pedestrian, ClassEvidence::Camera);
        assert_eq!(person_on_footprint(0.5, 1.7, 0.0), cyclist);
        // 2.5 m is longer than any bicycle: two people side by side.
        assert_eq!(person_on_footprint(0.5, 2.5, 0.0), walker);
        assert_eq!(person_on_footprint(0.6, 0.6, 0.0), walker);
    }

    #[test]
    fn a_walker_whose_returns_spread_along_the_line_of_sight_stays_a_pedestrian() {
        // Far, sparse returns of a walker (or a group walking ahead) 1.5-1.7 m along the ray.
        let walker = (Class::Pedestrian, ClassEvidence::Camera);
        for along in [1.5, 1.7] {
            assert_eq!(person_on_footprint(along, 0.6, 2.0), walker, "{along} m");
            assert_eq!(person_on_footprint(along, 0.6, 0.0), walker, "{along} m");
        }
    }

    #[test]
    fn a_car_box_on_a_footprint_no_car_has_is_a_truck() {
        // A tanker 6.8 m long and 2.4 m wide, 2.1 m tall, 5 m to the right: its side is seen.
        let side_on = |l: f32, w: f32, h: f32| {
            let b = SceneBox {
                cx: 9.0,
                cy: -5.0,
                l,
                w,
                h,
                bottom: -1.73,
            };
            let objects = fuse_one(b, |bbox| one(CocoClass::CAR, bbox, 0.6));
            assert_eq!(objects.len(), 1, "{l} x {w}: {objects:?}");
            (objects[0].class_id, objects[0].class_evidence)
        };
        assert_eq!(side_on(6.8, 2.4, 2.1), (Class::Truck, ClassEvidence::Size));
        // A long van (5.9 x 2.0 m, 2.0 m tall) stays a car, as does a car; and so do points as
        // long as a tanker at a car's height (a car and the next one behind it).
        assert_eq!(side_on(5.9, 2.0, 2.0), (Class::Car, ClassEvidence::Camera));
        assert_eq!(side_on(4.2, 1.8, 1.5), (Class::Car, ClassEvidence::Camera));
        assert_eq!(side_on(7.4, 1.8, 1.5), (Class::Car, ClassEvidence::Camera));
    }
}
