//! Class rules: where the LiDAR or a second detection corrects the COCO class. A bicycle
//! detection joins the person riding it (union box); a bicycle alone is a cyclist only when its
//! points stand as tall as a rider; a "person" whose points are long on the ground is a
//! cyclist.

use super::shape::Geometry;
use super::{Candidate, FuseParams};
use crate::api::{Box2, Class};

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

/// The class the LiDAR agrees with: a person long on the ground is a cyclist, unless another
/// person detection touches this one (two people side by side are long too: 000142, two
/// people 35 m away at IoU 0.18, were a "cyclist"); a bicycle alone is a cyclist only when
/// its points stand as tall as a rider.
pub(super) fn classify(
    d: &Candidate,
    dets: &[Candidate],
    geom: &Geometry,
    p: &FuseParams,
) -> Class {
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
    if !crowd && looks_like_bicycle(geom, &d.bbox, p) {
        Class::Cyclist
    } else {
        d.class
    }
}

/// A person's points long on the ground are a bicycle under them, if the long side runs
/// along the line of sight (a cyclist seen from behind or ahead) or the image box is as wide
/// as tall (seen from the side). Two people side by side are long across the line of sight
/// with a narrow box.
fn looks_like_bicycle(geom: &Geometry, b: &Box2, p: &FuseParams) -> bool {
    let (center, ext, th) = geom.rectangle();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::Object;
    use crate::class::CocoClass;
    use crate::detect::RawDetection;
    use crate::fuse::fixtures::{fuse_one, one};
    use crate::segment::synthetic::SceneBox;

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
}
