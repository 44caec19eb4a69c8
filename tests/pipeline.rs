//! The pipeline on real KITTI frames with the real model.

mod common;

use ryolo::api::{Box2, Class, DetectResult, Look, Mode, Options, Source};
use ryolo::error::Error;
use ryolo::frame::{KittiPaths, LabelObject, Limits};
use ryolo::pipeline::Pipeline;

fn found(objects: &[ryolo::api::Object], class: Class, b: &Box2, min_iou: f32) -> bool {
    objects
        .iter()
        .any(|o| o.class_id == class && common::iou(&o.box_2d, b) >= min_iou)
}

/// The frame's result at the default options.
fn detect(p: &mut Pipeline, paths: &KittiPaths) -> DetectResult {
    let frame = paths.load(&Limits::default()).unwrap();
    p.run(&frame, &Options::default()).unwrap().result
}

/// The frame's result under the default configuration changed by `set`.
fn detect_with(
    a: &common::Assets,
    paths: &KittiPaths,
    set: impl FnOnce(&mut ryolo::pipeline::Config),
) -> DetectResult {
    let mut c = ryolo::pipeline::Config::default();
    set(&mut c);
    let mut p = Pipeline::load(&a.yolox(), c).unwrap();
    detect(&mut p, paths)
}

/// Does a region hold half of `b`?
fn in_a_region(r: &DetectResult, b: &Box2) -> bool {
    r.regions.iter().any(|g| b.covered_by(&g.box_2d) >= 0.5)
}

/// Every region of `before` is in `after` unchanged (which runs they share may change).
fn regions_kept(before: &DetectResult, after: &DetectResult, id: &str) {
    let crop = |g: &ryolo::api::Region| (g.box_2d, g.scale, g.input, g.look);
    for g in &before.regions {
        assert!(
            after.regions.iter().any(|o| crop(o) == crop(g)),
            "{id}: {g:?} changed"
        );
    }
}

/// The frame's labelled objects of one KITTI type.
fn labelled(paths: &KittiPaths, kind: &str) -> Vec<LabelObject> {
    let all = paths.labels().unwrap();
    all.into_iter().filter(|g| g.kind == kind).collect()
}

#[test]
fn frame_000008_finds_most_of_its_cars() {
    let Some(a) = common::assets() else { return };
    let mut p = a.pipeline();
    let paths = a.paths("000008");
    let frame = paths.load(&Limits::default()).unwrap();
    let out = p.run(&frame, &Options::default()).unwrap();
    let r = &out.result;
    let cars = labelled(&paths, "Car");
    assert_eq!(cars.len(), 6);
    let hits = cars
        .iter()
        .filter(|g| found(&r.objects, Class::Car, &g.bbox, 0.5))
        .count();
    assert!(
        hits >= 5,
        "found {hits} of 6 cars: {:#?}",
        r.objects
            .iter()
            .filter(|o| o.score.is_some())
            .collect::<Vec<_>>()
    );
    // The result is complete and consistent.
    assert_eq!(r.mode, Mode::Ryolo);
    assert_eq!(r.segmentation.rings, 64);
    assert_eq!(r.segmentation.points, frame.points.len() as u32);
    // At most `max_regions` (2) crops made for the ROIs, and as many coarse looks at near ones.
    for look in [Look::Rois, Look::Coarse] {
        assert!(r.regions.iter().filter(|g| g.look == look).count() <= 2);
    }
    assert!(r.regions.iter().any(|g| g.look == Look::Rois));
    for reg in &r.regions {
        assert_eq!(reg.input[0] % 32, 0);
        assert_eq!(reg.input[1] % 32, 0);
    }
    assert!(r.timings_ms.total > 0.0 && r.timings_ms.inference > 0.0);
    assert_eq!(r.model.sha256.len(), 64);
    // Fused cars carry 3D boxes in front of the sensor, at a distance that matches the label.
    for g in &cars {
        if let Some(o) = r
            .objects
            .iter()
            .find(|o| o.class_id == Class::Car && common::iou(&o.box_2d, &g.bbox) >= 0.5)
        {
            assert_eq!(o.source, Source::Fused);
            let b = o.box_3d.as_ref().unwrap();
            assert!(b.center[0] > 0.0);
            let d = (b.location_cam[2] - g.location[2]).abs();
            assert!(
                d < 3.0,
                "car at z={} placed at {}",
                g.location[2],
                b.location_cam[2]
            );
        }
    }
    // Every cluster is reported: fused into an object or as an obstacle.
    let mut covered = vec![false; r.rois.len()];
    for o in &r.objects {
        for &c in &o.clusters {
            covered[c as usize] = true;
        }
    }
    assert!(covered.iter().all(|c| *c), "a cluster was dropped");
    // JSON round trip of the public type.
    let back: ryolo::api::DetectResult =
        serde_json::from_str(&serde_json::to_string(r).unwrap()).unwrap();
    assert_eq!(&back, r);
}

#[test]
fn parked_cars_partly_hidden_by_nearer_ones_are_boxed_whole() {
    // 000142: two rows of parked cars, five of them partly hidden by the car in front
    // (label_2 occluded 1), which a labeller boxes whole and the detector does not.
    let Some(a) = common::assets() else { return };
    let paths = a.paths("000142");
    let frame = paths.load(&Limits::default()).unwrap();
    let hidden: Vec<_> = labelled(&paths, "Car")
        .into_iter()
        .filter(|g| g.occluded == 1)
        .collect();
    assert_eq!(hidden.len(), 5);
    let matched = |hidden_sides: bool| {
        let mut config = ryolo::pipeline::Config::default();
        config.fuse.hidden_sides = hidden_sides;
        let mut p = ryolo::pipeline::Pipeline::load(&a.yolox(), config).unwrap();
        let r = p.run(&frame, &Options::default()).unwrap().result;
        // KITTI's match for a car: IoU 0.7.
        hidden
            .iter()
            .filter(|g| found(&r.objects, Class::Car, &g.bbox, 0.7))
            .count()
    };
    let (with, without) = (matched(true), matched(false));
    assert_eq!(with, 5, "hidden sides moved out: {with} of 5 matched");
    assert!(without <= 3, "the detector's own boxes: {without} of 5");
}

#[test]
fn parked_cars_are_flagged_occluded_and_truncated_as_labelled() {
    // 000142 (fold b, where the thresholds were not chosen): a car cut by the image's left
    // edge, two rows of parked cars hiding one another, one car in full view.
    let Some(a) = common::assets() else { return };
    let mut p = a.pipeline();
    let paths = a.paths("000142");
    let r = detect(&mut p, &paths);
    let (mut matched, mut occluded) = (0, 0);
    for g in &labelled(&paths, "Car") {
        let Some(o) = r
            .objects
            .iter()
            .filter(|o| o.class_id == Class::Car && o.source == Source::Fused)
            .find(|o| common::iou(&o.box_2d, &g.bbox) >= 0.5)
        else {
            continue;
        };
        matched += 1;
        let est = o.occlusion.expect("a fused car has an occlusion estimate");
        // KITTI: 0 fully visible, 1 partly, 2 largely occluded.
        assert_eq!(
            est == ryolo::api::Occlusion::Visible,
            g.occluded == 0,
            "{:?}: label occluded {}, estimated {est:?}",
            g.bbox,
            g.occluded
        );
        occluded += (g.occluded > 0) as usize;
        let t = o
            .truncation
            .expect("a fused car's box is in front of the camera");
        assert_eq!(
            t > 0.05,
            g.truncated > 0.0,
            "{:?}: label {} vs {t}",
            g.bbox,
            g.truncated
        );
    }
    assert!(
        matched >= 8 && occluded >= 5,
        "{matched} cars matched, {occluded} occluded"
    );
    // The label writer carries the estimates.
    let written = ryolo::frame::parse_labels(&ryolo::label::kitti_lines(&r)).unwrap();
    let flagged: Vec<_> = r
        .objects
        .iter()
        .filter(|o| o.class_id.kitti_type().is_some())
        .collect();
    assert_eq!(written.len(), flagged.len());
    for (w, o) in written.iter().zip(&flagged) {
        assert_eq!(w.occluded, o.occlusion.map_or(3, |v| v.kitti() as i32));
        assert!((w.truncated - o.truncation.unwrap_or(0.0)).abs() < 0.006);
    }
}

#[test]
fn a_car_the_detector_also_calls_a_truck_is_one_car() {
    // 000006 (fold b): the detector splits cars between COCO `car` and `truck` boxes; the car
    // at 38 m (34 px) gets car 0.29 and truck 0.15, each under the operating threshold alone.
    let Some(a) = common::assets() else { return };
    let mut p = a.pipeline();
    let paths = a.paths("000006");
    let r = detect(&mut p, &paths);
    let cars = labelled(&paths, "Car");
    assert_eq!(cars.len(), 4);
    for g in &cars {
        let on: Vec<_> = r
            .objects
            .iter()
            .filter(|o| o.score.is_some() && common::iou(&o.box_2d, &g.bbox) >= 0.7)
            .map(|o| (o.class_id, o.score))
            .collect();
        assert!(
            !on.iter().any(|(c, _)| *c == Class::Truck),
            "{:?}: one vehicle, one box: {on:?}",
            g.bbox
        );
    }
    let far = cars
        .iter()
        .find(|g| (30.0..40.0).contains(&g.bbox.height()))
        .unwrap();
    assert!(
        found(&r.objects, Class::Car, &far.bbox, 0.7),
        "{:?} not found at {}: {:?}",
        far.bbox,
        Options::default().score_threshold,
        r.detections
    );
}

#[test]
fn parked_bicycles_are_not_cyclists() {
    // 000015 (fold b) labels no cyclist; two bicycles parked by the kerb 7 m away get person
    // boxes at their bars (a 33 px "person" 13 px above one bicycle's box, a person-like shape
    // behind the other), no higher than a bicycle stands.
    let Some(a) = common::assets() else { return };
    let mut p = a.pipeline();
    let paths = a.paths("000015");
    assert!(labelled(&paths, "Cyclist").is_empty());
    let r = detect(&mut p, &paths);
    let cyclists: Vec<_> = r
        .objects
        .iter()
        .filter(|o| o.class_id == Class::Cyclist)
        .map(|o| (o.box_2d, o.score))
        .collect();
    assert!(cyclists.is_empty(), "{cyclists:?}");
    assert!(
        r.objects.iter().any(|o| o.class == "bicycle"),
        "{:?}",
        r.detections
    );
}

#[test]
fn a_far_walker_under_a_car_box_is_a_pedestrian() {
    // 000142 (fold b): a pedestrian 52 m ahead, 25 px tall; the detector also puts a car box on
    // her returns, which spread 0.5 m across the line of sight, no car's width from any side.
    let Some(a) = common::assets() else { return };
    let mut p = a.pipeline();
    let paths = a.paths("000142");
    let far: Vec<_> = labelled(&paths, "Pedestrian")
        .into_iter()
        .filter(|g| g.location[2] > 50.0)
        .collect();
    assert_eq!(far.len(), 1, "{far:?}");
    let g = &far[0];
    let r = detect(&mut p, &paths);
    assert!(
        found(&r.objects, Class::Pedestrian, &g.bbox, 0.5),
        "{:?}",
        r.objects
    );
    assert!(
        !found(&r.objects, Class::Car, &g.bbox, 0.3),
        "{:?}",
        r.objects
    );
}

#[test]
fn cars_the_image_side_cuts_face_as_labelled() {
    // 000011 (fold a) and 000142 (fold b): cars parked beside the sensor, half or more of them
    // out of the camera's view (labelled truncation 0.5-0.98). What the camera sees is a sliver
    // of bonnet or side; the scan holds the rest, and with it the car's axis and front.
    let Some(a) = common::assets() else { return };
    let mut p = a.pipeline();
    let mut checked = 0;
    for id in ["000011", "000142"] {
        let paths = a.paths(id);
        let r = detect(&mut p, &paths);
        for g in labelled(&paths, "Car")
            .iter()
            .filter(|g| g.truncated >= 0.5)
        {
            let car = r
                .objects
                .iter()
                .filter(|o| o.class_id == Class::Car && o.num_points >= 50)
                .max_by(|x, y| {
                    common::iou(&x.box_2d, &g.bbox).total_cmp(&common::iou(&y.box_2d, &g.bbox))
                })
                .filter(|o| common::iou(&o.box_2d, &g.bbox) >= 0.5)
                .unwrap_or_else(|| panic!("{id}: the cut car {g:?} is found"));
            let b = car.box_3d.as_ref().unwrap();
            let off = (b.rotation_y - g.rotation_y + std::f32::consts::PI)
                .rem_euclid(std::f32::consts::TAU)
                - std::f32::consts::PI;
            assert!(
                off.abs().to_degrees() < 30.0,
                "{id}: rotation_y {} against the label's {} ({b:?})",
                b.rotation_y,
                g.rotation_y
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 3, "the cut cars of the two frames");
}

/// 000017's car 46 m ahead (26 px tall, 9 returns): its cluster's region starts inside the
/// car, so the first pass sees only its right part (IoU under KITTI's 0.7). The second look at
/// what the region cut completes it; without it (`detect.second_look_runs` 0) the box stays cut.
#[test]
fn a_car_a_regions_edge_cuts_is_completed_by_a_second_look() {
    let Some(a) = common::assets() else { return };
    let paths = a.paths("000017");
    let car = labelled(&paths, "Car")
        .into_iter()
        .find(|g| g.bbox.height() < 30.0 && g.location[2] > 40.0)
        .expect("the far car's label");
    let best = |runs: u32| {
        let mut c = ryolo::pipeline::Config::default();
        c.detect.second_look_runs = runs;
        let mut p = Pipeline::load(&a.yolox(), c).unwrap();
        let r = detect(&mut p, &paths);
        let iou = r
            .objects
            .iter()
            .filter(|o| o.class_id == Class::Car)
            .map(|o| common::iou(&o.box_2d, &car.bbox))
            .fold(0.0f32, f32::max);
        let looks = r.regions.iter().filter(|g| g.look == Look::Second).count();
        (iou, looks)
    };
    let (with, looks) = best(1);
    assert!(with >= 0.7 && looks == 1, "IoU {with}, {looks} looks");
    let (without, looks) = best(0);
    assert!(
        without < 0.7 && looks == 0,
        "IoU {without} without the look"
    );
}

#[test]
fn far_vans_and_trucks_the_tall_level_left_out_are_found() {
    // 000001's truck 69 m ahead and 000021's van 21 m off are taller than any car; on both
    // frames the budget step leaves out every such cluster at once, and with them these two.
    let Some(a) = common::assets() else { return };
    for (id, kind) in [("000001", "Truck"), ("000021", "Van")] {
        let paths = a.paths(id);
        let labels = labelled(&paths, kind);
        let [vehicle] = labels.as_slice() else {
            panic!("{id}: one {kind} label")
        };
        let run = |runs: usize| detect_with(&a, &paths, |c| c.regions.refill_runs = runs);
        let on = run(1);
        assert!(
            found(&on.objects, Class::Truck, &vehicle.bbox, 0.5),
            "{id}: no truck over the {kind}"
        );
        let off = run(0);
        assert!(
            !in_a_region(&off, &vehicle.bbox),
            "{id}: the {kind} was in a region without the refill"
        );
        // The regions planned before are all still there, and one more.
        assert_eq!(on.regions.len(), off.regions.len() + 1, "{id}");
        regions_kept(&off, &on, id);
    }
}

#[test]
fn a_far_car_too_sparse_for_a_cluster_is_found_in_the_far_band() {
    // 000001's car 58 m off to the left: 5 of its 9 returns pass for ground and 4 are too few
    // for a cluster, so no ROI asks for it; the far band holds it at 2x.
    let Some(a) = common::assets() else { return };
    let paths = a.paths("000001");
    let labels = labelled(&paths, "Car");
    let [car] = labels.as_slice() else {
        panic!("000001: one Car label")
    };
    let run = |budget: f32| detect_with(&a, &paths, |c| c.regions.far_band_pixel_budget = budget);
    let off = run(0.0);
    assert!(
        !in_a_region(&off, &car.bbox),
        "the car was in a region without the band"
    );
    assert!(!found(&off.objects, Class::Car, &car.bbox, 0.5));
    let on = run(0.1);
    let band: Vec<_> = on.regions.iter().filter(|g| g.look == Look::Band).collect();
    assert!(
        band.iter()
            .any(|g| g.scale == 2.0 && car.bbox.covered_by(&g.box_2d) >= 0.999),
        "{band:?}"
    );
    assert!(
        found(&on.objects, Class::Car, &car.bbox, 0.7),
        "{:?}",
        on.objects
    );
    regions_kept(&off, &on, "000001");
}

#[test]
fn a_frame_the_pixel_cap_shrank_gets_no_far_band_look() {
    // 000014: 121 clusters of roadside vegetation at road-user height; `max_share` shrinks its
    // fine looks below 1x, and the far band then gets no look of its own unless asked.
    let Some(a) = common::assets() else { return };
    let paths = a.paths("000014");
    let run = |when_capped: bool| {
        detect_with(&a, &paths, |c| c.regions.far_band_when_capped = when_capped)
    };
    let off = run(false);
    let fine: Vec<_> = off
        .regions
        .iter()
        .filter(|g| g.look == Look::Rois)
        .collect();
    assert!(fine.iter().all(|g| g.scale < 1.0), "{fine:?}");
    assert!(
        off.regions.iter().all(|g| g.look != Look::Band),
        "{:?}",
        off.regions
    );
    let on = run(true);
    assert!(
        on.regions.iter().any(|g| g.look == Look::Band),
        "{:?}",
        on.regions
    );
    regions_kept(&off, &on, "000014");
}

#[test]
fn roadside_posts_with_reflectors_are_not_people() {
    // 000012 and 000027 (fold b) label no pedestrian or cyclist; the detector takes roadside
    // posts for people there (person-sized, person-tall points), but their reflectors return
    // near full scale, as no skin or cloth does.
    let Some(a) = common::assets() else { return };
    let mut p = a.pipeline();
    for id in ["000012", "000027"] {
        let paths = a.paths(id);
        let labels = paths.labels().unwrap();
        assert!(!labels
            .iter()
            .any(|g| g.kind == "Pedestrian" || g.kind == "Cyclist"));
        let r = detect(&mut p, &paths);
        let people: Vec<_> = r
            .objects
            .iter()
            .filter(|o| matches!(o.class_id, Class::Pedestrian | Class::Cyclist))
            .map(|o| (o.box_2d, o.score))
            .collect();
        assert!(people.is_empty(), "{id}: {people:?}");
    }
}

#[test]
fn frame_000142_finds_pedestrians_and_labels_points() {
    let Some(a) = common::assets() else { return };
    let mut p = a.pipeline();
    let paths = a.paths("000142");
    let frame = paths.load(&Limits::default()).unwrap();
    let opts = Options {
        point_labels: true,
        ..Options::default()
    };
    let out = p.run(&frame, &opts).unwrap();
    // The wire's point labels, each a valid class value.
    let labels: Vec<Class> = (out.result.point_labels.as_ref().unwrap().iter())
        .map(|&v| Class::from_id(v).unwrap())
        .collect();
    assert_eq!(labels.len(), frame.points.len());
    let gt = paths.labels().unwrap();
    let peds: Vec<_> = gt.iter().filter(|g| g.kind == "Pedestrian").collect();
    let ped_hits = peds
        .iter()
        .filter(|g| {
            out.result.objects.iter().any(|o| {
                (o.class_id == Class::Pedestrian || o.class_id == Class::Cyclist)
                    && common::iou(&o.box_2d, &g.bbox) >= 0.5
            })
        })
        .count();
    assert!(
        ped_hits >= 2,
        "found {ped_hits} of {} pedestrians",
        peds.len()
    );

    // Points inside labelled car boxes mostly carry `car`; ground points are never inside the
    // upper part of a box; few points outside all boxes carry an object class.
    let (mut inside, mut inside_ok, mut ground_in_box, mut outside, mut outside_obj) =
        (0, 0, 0, 0, 0);
    for (i, pt) in frame.points.points.iter().enumerate() {
        if labels[i] == Class::None {
            continue;
        }
        let c = frame.calib.velo_to_cam([pt[0], pt[1], pt[2]]);
        let car_box = gt
            .iter()
            .filter(|g| g.kind == "Car")
            .find(|g| g.contains_cam(c, 0.0));
        if let Some(g) = car_box {
            // Above the bottom 0.3 m of the box: the object, not the road under it.
            if c[1] < g.location[1] - 0.3 {
                inside += 1;
                inside_ok += (labels[i] == Class::Car) as usize;
                ground_in_box += (labels[i] == Class::Ground) as usize;
            }
        } else if !gt
            .iter()
            .any(|g| g.kind != "DontCare" && g.contains_cam(c, 0.5))
        {
            outside += 1;
            outside_obj += labels[i].is_object() as usize;
        }
    }
    assert!(inside > 1000, "{inside}");
    assert!(
        inside_ok as f32 > 0.7 * inside as f32,
        "{inside_ok}/{inside} car points labelled car"
    );
    // Measured 11.5%: under parked cars the lowest return of a cell is often the bumper's foot,
    // so the ground estimate there sits ~0.15 m high (see the README's known limits).
    assert!(
        (ground_in_box as f32) < 0.15 * inside as f32,
        "{ground_in_box}/{inside} car points labelled ground"
    );
    assert!(
        (outside_obj as f32) < 0.03 * outside as f32,
        "{outside_obj}/{outside} outside points labelled as objects"
    );
}

#[test]
fn all_modes_share_one_path_and_ryolo_computes_less() {
    let Some(a) = common::assets() else { return };
    let mut p = a.pipeline();
    let frame = a.paths("000001").load(&Limits::default()).unwrap();
    let mut pixels = Vec::new();
    for mode in Mode::ALL {
        let r = p
            .run(
                &frame,
                &Options {
                    mode,
                    ..Options::default()
                },
            )
            .unwrap()
            .result;
        assert_eq!(r.mode, mode);
        pixels.push(r.detector_pixels());
        let looks: Vec<Look> = r.regions.iter().map(|g| g.look).collect();
        match mode {
            Mode::Ryolo => assert!(!looks.is_empty() && !looks.contains(&Look::Whole)),
            Mode::Full => assert_eq!(looks, [Look::Letterbox]),
            Mode::FullNative => assert_eq!(looks, [Look::Whole]),
        }
        if mode == Mode::FullNative {
            assert!(r.objects.iter().any(|o| o.source == Source::Fused));
        }
    }
    // Letterboxed full image: exactly the model's 416x416; native: padded to the stride.
    assert_eq!(pixels[1], 416 * 416);
    assert_eq!(pixels[2], 1248 * 384);
    assert!(
        pixels[0] < pixels[2],
        "ryolo {} px vs native {} px",
        pixels[0],
        pixels[2]
    );
}

/// Over every labelled frame, R-YOLO's regions hold well under half the pixels of the native
/// full image (0.41 measured; 0.53 before clutter was left out by priority), while the
/// labelled cars and pedestrians stay found about as often as by the native baseline.
#[test]
fn ryolo_regions_cost_under_half_the_native_pixels_on_every_frame_together() {
    let Some(a) = common::assets() else { return };
    let mut p = a.pipeline();
    let (mut ryolo_px, mut native_px) = (0u64, 0u64);
    let (mut found_ryolo, mut found_native, mut n_gt) = (0, 0, 0);
    for id in ryolo::frame::kitti_frame_ids(&a.kitti).unwrap() {
        let paths = a.paths(&id);
        let frame = paths.load(&Limits::default()).unwrap();
        let gt = paths.labels().unwrap();
        let mut run = |mode| {
            let opts = Options {
                mode,
                ..Options::default()
            };
            p.run(&frame, &opts).unwrap().result
        };
        let (r, n) = (run(Mode::Ryolo), run(Mode::FullNative));
        ryolo_px += r.detector_pixels();
        native_px += n.detector_pixels();
        for g in gt
            .iter()
            .filter(|g| g.occluded <= 1 && g.bbox.height() >= 25.0)
        {
            let class = match Class::from_kitti_type(&g.kind) {
                Some(c @ (Class::Car | Class::Pedestrian)) => c,
                _ => continue,
            };
            n_gt += 1;
            found_ryolo += found(&r.objects, class, &g.bbox, 0.5) as usize;
            found_native += found(&n.objects, class, &g.bbox, 0.5) as usize;
        }
    }
    let ratio = ryolo_px as f64 / native_px as f64;
    eprintln!("pixels {ratio:.3} of native; found {found_ryolo} (ryolo) / {found_native} (native) of {n_gt}");
    assert!(ratio < 0.45, "ryolo uses {ratio:.3} of the native pixels");
    assert!(n_gt >= 20, "{n_gt} labelled objects");
    assert!(
        found_ryolo + 2 >= found_native,
        "ryolo found {found_ryolo}, native {found_native} of {n_gt}"
    );
}

#[test]
fn bad_inputs_get_errors_naming_the_field() {
    let Some(a) = common::assets() else { return };
    let mut p = a.pipeline();
    let (pts, img, calib) = a.bytes("000008");
    let opts = Options::default();
    let check = |r: Result<ryolo::pipeline::Output, Error>, field: &str, what: &str| {
        let e = r.err().unwrap_or_else(|| panic!("{field}: accepted"));
        let s = e.to_string();
        assert!(
            s.starts_with(field) && s.contains(what),
            "{field}/{what}: got {s}"
        );
        assert!(e.is_client_error(), "{s}");
    };
    check(
        p.run_bytes(&pts[..pts.len() - 3], &img, &calib, &opts),
        "points",
        "multiple of 16",
    );
    check(p.run_bytes(&[], &img, &calib, &opts), "points", "empty");
    let mut nan = pts.clone();
    nan[4..8].copy_from_slice(&f32::NAN.to_le_bytes());
    check(
        p.run_bytes(&nan, &img, &calib, &opts),
        "points",
        "non-finite y",
    );
    check(
        p.run_bytes(&pts, b"GIF89a not really", &calib, &opts),
        "image",
        "PNG or JPEG",
    );
    check(p.run_bytes(&pts, &img[..100], &calib, &opts), "image", "");
    check(
        p.run_bytes(&pts, &img, &calib.replace("P2:", "PX:"), &opts),
        "calib.P2",
        "missing",
    );
    check(
        p.run_bytes(&pts, &img, "R0_rect: 1 0 0 0 1 0 0 0 1", &opts),
        "calib.P2",
        "missing",
    );
    // Another camera's calibration: principal point outside this image.
    let other = calib.replace("6.095593000000e+02", "4.095593000000e+03");
    check(
        p.run_bytes(&pts, &img, &other, &opts),
        "calib.P2",
        "principal point",
    );
    let bad_opts = Options {
        score_threshold: 7.0,
        ..Options::default()
    };
    check(
        p.run_bytes(&pts, &img, &calib, &bad_opts),
        "options.score_threshold",
        "0..1",
    );
    // Limits are explicit.
    let mut tight = ryolo::pipeline::Pipeline::load(
        &a.yolox(),
        ryolo::pipeline::Config {
            limits: Limits {
                max_points: 1000,
                max_image_pixels: 1000,
                ..Limits::default()
            },
            ..Default::default()
        },
    )
    .unwrap();
    let e = tight.run_bytes(&pts, &img, &calib, &opts).err().unwrap();
    assert!(matches!(e, Error::TooLarge { limit: 1000, .. }), "{e}");
    // And a good request still works afterwards.
    let ok = p.run_bytes(&pts, &img, &calib, &opts).unwrap();
    assert!(ok.result.timings_ms.decode > 0.0);
}

#[test]
fn setup_errors_are_clear() {
    let Some(a) = common::assets() else { return };
    let mut cfg = a.yolox();
    cfg.model = "/nonexistent/model.onnx".into();
    let e = ryolo::detect::yolox::Yolox::load(&cfg)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("cannot read model /nonexistent/model.onnx"),
        "{e}"
    );
    // A file that is not an ONNX model.
    let junk = std::env::temp_dir().join(format!("ryolo-junk-{}.onnx", std::process::id()));
    std::fs::write(&junk, b"\x0a\x05hello this is not a model").unwrap();
    cfg.model = junk.clone();
    let e = ryolo::detect::yolox::Yolox::load(&cfg)
        .err()
        .unwrap()
        .to_string();
    std::fs::remove_file(&junk).ok();
    assert!(
        e.contains("not a YOLOX ONNX export") || e.contains("model"),
        "{e}"
    );
}

/// Every numeric parameter at -1, 0 and 1e30: refused naming it (by `Config::set`, or by
/// `set_config`'s check for a config built in code), or the frame runs to an answer; never a
/// panic or a hang (the ground's slope and gaps once panicked at -1, `max_range_m` 1e30 built
/// a grid of 1e29 cells, `regions.upscale` 1e30 overflowed a crop's size).
#[test]
fn every_parameter_at_its_extremes_is_refused_or_runs() {
    let Some(a) = common::assets() else { return };
    let frame = a.paths("000008").load(&Limits::default()).unwrap();
    let mut p = a.pipeline();
    let (mut refused, mut ran) = (0, 0);
    for param in ryolo::pipeline::Config::params() {
        if param.default == "true" || param.default == "false" {
            continue;
        }
        for v in ["-1", "0", "1e30"] {
            let mut c = ryolo::pipeline::Config::default();
            if let Err(e) = c.set(&param.key, v) {
                assert!(e.to_string().contains(&param.key), "{}={v}: {e}", param.key);
                refused += 1;
                continue;
            }
            p.set_config(c).unwrap();
            let t = std::time::Instant::now();
            let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                p.run(&frame, &Options::default()).map(|_| ())
            }));
            assert!(run.is_ok(), "{}={v} panicked", param.key);
            assert!(
                t.elapsed().as_secs() < 20,
                "{}={v} ran for {:?}",
                param.key,
                t.elapsed()
            );
            ran += 1;
        }
    }
    assert!(refused > 0 && ran > 0, "refused {refused}, ran {ran}");
    // A config built in code is checked too, naming the parameter.
    let mut c = ryolo::pipeline::Config::default();
    c.segment.ground_max_gap_m = -1.0;
    let e = p.set_config(c).unwrap_err().to_string();
    assert!(e.contains("segment.ground_max_gap_m"), "{e}");
}
