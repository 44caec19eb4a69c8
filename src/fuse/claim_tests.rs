//! Who owns which points: whole and partial claims, chained and narrow cars, shared people.

use super::super::fixtures::{face_box, fuse_segmented, one};
use super::super::FuseParams;
use crate::api::{Box2, Class, Object};
use crate::class::CocoClass;
use crate::segment::synthetic::{flat, scan, SceneBox};
use crate::segment::Segmentation;

/// The scene's boxes ray-cast and segmented; one detection of `coco` on the box `bbox`
/// gives for the segmentation; the one object of `class` fused.
fn one_of(
    boxes: &[SceneBox],
    p: &FuseParams,
    coco: CocoClass,
    class: Class,
    bbox: impl FnOnce(&Segmentation) -> Box2,
) -> Object {
    let objects = fuse_segmented(&scan(flat, boxes, 2000), false, 0.3, p, |seg| {
        one(coco, bbox(seg), 0.8)
    });
    let found: Vec<Object> = objects
        .into_iter()
        .filter(|o| o.class_id == class)
        .collect();
    assert_eq!(found.len(), 1, "{found:?}");
    found.into_iter().next().unwrap()
}

/// One `truck` detection over the image boxes of every cluster; the fused truck.
fn truck_of(boxes: &[SceneBox], p: &FuseParams) -> Object {
    one_of(boxes, p, CocoClass::TRUCK, Class::Truck, |seg| {
        assert!(!seg.clusters.is_empty());
        let b = seg
            .clusters
            .iter()
            .map(|c| c.image_box)
            .reduce(|a, b| a.union(&b))
            .unwrap();
        Box2::new(b.x1 - 2.0, b.y1 - 2.0, b.x2 + 2.0, b.y2 + 2.0)
    })
}

/// A box truck 11.3-16.7 m ahead in the lane to the left, and a car 1.8 m behind it, seen
/// past its side, inside the truck's image box and within `truck_depth_m`: the truck holds
/// its own points only; without the chain (0) the car joins it and the box spans both. A
/// cab and its trailer 0.8 m apart are one truck.
#[test]
fn the_car_queued_behind_a_truck_is_not_its_trailer() {
    let truck = SceneBox {
        cx: 14.0,
        cy: 3.5,
        l: 5.4,
        w: 2.4,
        h: 2.2,
        bottom: -1.73,
    };
    let car = SceneBox {
        cx: 20.5,
        cy: 8.0,
        l: 4.0,
        w: 1.8,
        h: 1.5,
        bottom: -1.73,
    };
    let length = |o: &Object| o.box_3d.as_ref().unwrap().size[0];
    let width = |o: &Object| o.box_3d.as_ref().unwrap().size[1];
    let chained = truck_of(&[truck, car], &FuseParams::default());
    let open = FuseParams {
        chain_gap_m: 0.0,
        ..FuseParams::default()
    };
    let unchained = truck_of(&[truck, car], &open);
    // The two boxes are two clusters; chained, the truck holds its own only.
    assert_eq!(chained.clusters.len(), 1, "{chained:?}");
    assert!(
        length(&chained) < 6.0 && width(&chained) < 3.0,
        "{chained:?}"
    );
    assert_eq!(unchained.clusters.len(), 2, "{unchained:?}");
    assert!(width(&unchained) > 5.0, "{unchained:?}");
    let cab = SceneBox {
        cx: 11.75,
        l: 2.5,
        h: 2.8,
        ..truck
    };
    let trailer = SceneBox {
        cx: 17.4,
        l: 7.2,
        h: 2.8,
        ..truck
    };
    let semi = truck_of(&[cab, trailer], &FuseParams::default());
    assert!(length(&semi) > 9.0, "{semi:?}");
}

/// One `car` detection over the nearest cluster's image box grown to cover `share` of the
/// others' widths from their right-hand side; the fused car.
fn car_of(boxes: &[SceneBox], share: f32, p: &FuseParams) -> Object {
    one_of(boxes, p, CocoClass::CAR, Class::Car, |seg| {
        assert_eq!(seg.clusters.len(), boxes.len());
        let own = seg.clusters[0].image_box;
        seg.clusters[1..].iter().fold(own, |b, c| {
            let x1 = c.image_box.x2 - share * c.image_box.width();
            b.union(&Box2::new(
                x1,
                c.image_box.y1,
                c.image_box.x2,
                c.image_box.y2,
            ))
        })
    })
}

/// A dark car 43-47 m ahead (a quarter of its returns come back) and a person 40 m
/// ahead walking past its left end: the person has more points in the car's box, but
/// the car's own cluster fits the box. Best fit, the car keeps its points and depth and
/// the person stays apart; by points, the car takes the person's points and depth.
#[test]
fn a_far_car_keeps_its_depth_behind_a_person_in_front_of_it() {
    let car = SceneBox {
        cx: 45.0,
        cy: 0.0,
        l: 4.0,
        w: 1.8,
        h: 1.5,
        bottom: -1.73,
    };
    let person = SceneBox {
        cx: 40.0,
        cy: 0.7,
        l: 0.4,
        w: 0.6,
        h: 1.7,
        bottom: -1.73,
    };
    let mut k = 0;
    let pts: Vec<[f32; 4]> = scan(flat, &[car, person], 2000)
        .into_iter()
        .filter(|q| {
            let on_car = q[0] > 42.9 && q[1].abs() < 1.0 && q[2] > -1.7;
            k += usize::from(on_car);
            !on_car || k % 4 == 0
        })
        .collect();
    let fused = |best_fit: bool| {
        let p = FuseParams {
            verify: true,
            primary_best_fit: best_fit,
            ..FuseParams::default()
        };
        // The detector boxes the whole car, the part behind the person too.
        let objects = fuse_segmented(&pts, true, 0.05, &p, |_| {
            one(CocoClass::CAR, face_box(car), 0.6)
        });
        let cars: Vec<Object> = objects
            .into_iter()
            .filter(|o| o.class_id == Class::Car)
            .collect();
        assert_eq!(cars.len(), 1, "{cars:?}");
        cars.into_iter().next().unwrap()
    };
    let fit = fused(true);
    assert!(fit.distance_m.unwrap() > 42.5, "{fit:?}");
    let dense = fused(false);
    assert!(dense.distance_m.unwrap() < 41.0, "{dense:?}");
    assert!(dense.num_points > fit.num_points, "{dense:?}");
}

/// A car 8-12 m ahead in the lane to the right, and a car parked 1.4 m beside it, 8.8-12.8
/// m away, whose cluster the detection's box covers 0.6 of: within the depth and the
/// chain gap, it joined and made a car 3.9 m wide; now the car holds its own points
/// only (off: it joins). A car the segmentation cut in two along its length (0.8 m
/// apart) is still one car.
#[test]
fn a_car_parked_alongside_is_no_part_of_the_car() {
    let car = SceneBox {
        cx: 10.0,
        cy: -3.0,
        l: 4.0,
        w: 1.8,
        h: 1.5,
        bottom: -1.73,
    };
    let beside = SceneBox {
        cx: 10.8,
        cy: -6.2,
        ..car
    };
    let width = |o: &Object| o.box_3d.as_ref().unwrap().size[1];
    let on = FuseParams {
        join_max_car_width_m: 2.5,
        ..FuseParams::default()
    };
    let kept = car_of(&[car, beside], 0.6, &on);
    assert_eq!(kept.clusters.len(), 1, "{kept:?}");
    assert!(width(&kept) < 2.5, "{kept:?}");
    let off = FuseParams {
        join_max_car_width_m: 0.0,
        ..FuseParams::default()
    };
    let joined = car_of(&[car, beside], 0.6, &off);
    assert_eq!(joined.clusters.len(), 2, "{joined:?}");
    assert!(width(&joined) > 3.0, "{joined:?}");
    let rear = SceneBox {
        cx: 9.0,
        l: 2.0,
        ..car
    };
    let front = SceneBox {
        cx: 11.8,
        l: 2.0,
        ..car
    };
    let split = car_of(&[rear, front], 1.0, &on);
    assert_eq!(split.clusters.len(), 2, "{split:?}");
    assert!(width(&split) < 2.5, "{split:?}");
}

/// Two people walking 20 m ahead, the second half a metre behind the first and partly
/// hidden by him: one cluster (the link distance there is 0.69 m) whose image box the
/// first person's box covers more than half of. Shared, each pedestrian holds its own
/// points; taken whole (off), the first holds both and the second none.
#[test]
fn two_people_in_one_cluster_are_two_pedestrians() {
    let walker = |cx: f32, cy: f32, w: f32| SceneBox {
        cx,
        cy,
        l: 0.4,
        w,
        h: 1.7,
        bottom: -1.73,
    };
    let (first, second) = (walker(20.0, 0.2, 0.6), walker(20.5, -0.3, 0.5));
    let pts = scan(flat, &[first, second], 2000);
    let people = |share: bool| {
        let p = FuseParams {
            share_people_clusters: share,
            ..FuseParams::default()
        };
        let objects = fuse_segmented(&pts, false, 0.3, &p, |seg| {
            assert_eq!(seg.clusters.len(), 1, "one cluster for both");
            let cluster = seg.clusters[0].image_box;
            assert!(
                cluster.covered_by(&face_box(first)) > p.cover,
                "{cluster:?}"
            );
            let mut dets = one(CocoClass::PERSON, face_box(first), 0.8);
            dets.extend(one(CocoClass::PERSON, face_box(second), 0.7));
            dets
        });
        let mut found: Vec<Object> = objects
            .into_iter()
            .filter(|o| o.class_id == Class::Pedestrian)
            .collect();
        found.sort_by(|a, b| b.camera_score.partial_cmp(&a.camera_score).unwrap());
        assert_eq!(found.len(), 2, "{found:?}");
        found
    };
    let y = |o: &Object| o.box_3d.as_ref().map(|b| b.center[1]);
    let shared = people(true);
    for (o, want) in shared.iter().zip([first.cy, second.cy]) {
        assert!(o.num_points >= 5, "{o:?}");
        assert!((y(o).unwrap() - want).abs() < 0.2, "{o:?}");
    }
    let whole = people(false);
    assert!(whole[0].num_points > shared[0].num_points, "{whole:?}");
    assert_eq!(whole[1].num_points, 0, "{whole:?}");
}

/// One person with a second box on it (a duplicate NMS left, its centre inside the first
/// box): no second person, and the first takes the whole cluster as without the rule.
#[test]
fn a_duplicate_box_does_not_split_a_person() {
    let person = SceneBox {
        cx: 20.0,
        cy: 0.0,
        l: 0.4,
        w: 0.6,
        h: 1.75,
        bottom: -1.73,
    };
    let pts = scan(flat, &[person], 2000);
    let fused = |share: bool| {
        let p = FuseParams {
            share_people_clusters: share,
            ..FuseParams::default()
        };
        fuse_segmented(&pts, false, 0.3, &p, |_| {
            let b = face_box(person);
            let shift = b.width() / 4.0;
            let mut dets = one(CocoClass::PERSON, b, 0.8);
            let dup = Box2::new(b.x1 + shift, b.y1, b.x2 + shift, b.y2);
            dets.extend(one(CocoClass::PERSON, dup, 0.7));
            dets
        })
    };
    let (on, off) = (fused(true), fused(false));
    let points = |objects: &[Object]| objects.iter().map(|o| o.num_points).collect::<Vec<_>>();
    assert_eq!(points(&on), points(&off));
    assert!(on[0].num_points >= 20 && on[1].num_points == 0, "{on:?}");
}
