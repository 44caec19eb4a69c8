//! The detection stage on canned detections: where boxes land in the image.

use super::*;
use crate::api::Box2;
use crate::pipeline::Config;

/// A KITTI-sized black frame without points.
fn blank_frame() -> Frame {
    Frame {
        points: crate::frame::PointCloud::from_points(vec![]),
        image: image::RgbImage::new(1242, 375),
        calib: crate::segment::synthetic::camera(),
    }
}

/// A car box the canned detector returns, in tensor pixels.
fn car(x1: f32, y1: f32, x2: f32, y2: f32) -> RawDetection {
    RawDetection {
        bbox: Box2::new(x1, y1, x2, y2),
        score: 0.9,
        coco: crate::class::CocoClass::CAR,
    }
}

/// Where a 2x region holds a 0.5x region's detection whole, the finer look stands; the
/// coarse region's detection elsewhere is kept.
#[test]
fn a_coarser_regions_detection_inside_a_finer_region_is_dropped() {
    let frame = blank_frame();
    let fine = PlannedRegion::new(320, 128, 480, 256, 2.0, 32);
    let coarse = PlannedRegion::new(0, 0, 1242, 375, 0.5, 32);
    // The same two boxes, in tensor pixels, from each region.
    let two = vec![car(200.0, 80.0, 220.0, 100.0), car(10.0, 10.0, 30.0, 30.0)];
    let mut p = Pipeline::new(Box::new(crate::detect::Canned(two)), Config::default());
    let mut t = Timings::default();
    let opts = Options::default();
    let dets = p
        .detect(&frame, &[coarse, fine], &opts, Deadline::NONE, &mut t)
        .unwrap()
        .detections;
    let mut boxes: Vec<[f32; 4]> = dets.iter().map(|d| d.bbox.to_array()).collect();
    boxes.sort_by(|a, b| a[0].total_cmp(&b[0]));
    // By hand: image = tensor / scale + origin. Coarse: (200, 80, 220, 100) -> (400, 160,
    // 440, 200), inside the fine crop (320-480 x 128-256): dropped; (10, 10, 30, 30) ->
    // (20, 20, 60, 60), outside it: kept. Fine: (420, 168, 430, 178), (325, 133, 335, 143).
    assert_eq!(
        boxes,
        [
            [20.0, 20.0, 60.0, 60.0],
            [325.0, 133.0, 335.0, 143.0],
            [420.0, 168.0, 430.0, 178.0]
        ]
    );
}

/// Two 128 px tall regions share one run: a box is read back into the region under its
/// centre, at that region's origin and scale; a box over the gutter is no one's.
#[test]
fn packed_regions_read_their_boxes_back_into_the_image() {
    let frame = blank_frame();
    let far = PlannedRegion::new(544, 160, 608, 224, 2.0, 32);
    let near = PlannedRegion::new(96, 200, 416, 328, 1.0, 32);
    // Tensors 128 x 128 and 320 x 128: far at columns 0-127, the gutter 128-159, near at
    // 160-479, so the run is 480 x 128.
    let found = vec![
        car(40.0, 60.0, 80.0, 90.0),
        car(200.0, 20.0, 300.0, 100.0),
        car(130.0, 40.0, 150.0, 60.0),
    ];
    let mut p = Pipeline::new(Box::new(crate::detect::Canned(found)), Config::default());
    let mut detect = |pack_runs: bool| {
        let mut c = Config::default();
        c.detect.pack_runs = pack_runs;
        p.set_config(c).unwrap();
        let mut t = Timings::default();
        p.detect(
            &frame,
            &[far, near],
            &Options::default(),
            Deadline::NONE,
            &mut t,
        )
        .unwrap()
    };
    let got = detect(true);
    let run = TensorShape {
        width: 480,
        height: 128,
    };
    assert_eq!(got.runs, vec![(0, run), (0, run)]);
    let mut boxes: Vec<[f32; 4]> = got.detections.iter().map(|d| d.bbox.to_array()).collect();
    boxes.sort_by(|a, b| a[0].total_cmp(&b[0]));
    // By hand: far (2x, origin 544, 160): (40, 60, 80, 90) -> (564, 190, 584, 205); near
    // (1x, origin 96, 200), its tensor from column 160: (200, 20, 300, 100) -> (40, 20,
    // 140, 100) -> (136, 220, 236, 300). The third is centred in the gutter.
    assert_eq!(
        boxes,
        [[136.0, 220.0, 236.0, 300.0], [564.0, 190.0, 584.0, 205.0]]
    );
    // Unpacked, every region is a run of its own.
    let alone = detect(false);
    let runs: Vec<usize> = alone.runs.iter().map(|r| r.0).collect();
    assert_eq!(runs[..2], [0, 1]);
}

/// A near car 8 m ahead that a fine region's bottom edge (y = 256) cut, and the coarse look's
/// box of the whole car (the raw drive's frame 0, by hand): the part is dropped. It stays when
/// the detector is much surer of the part than of the whole (a car of its own half behind it),
/// when the other box does not reach past the region's crop, or holds under `cover` of it.
#[test]
fn a_part_another_look_saw_whole_is_dropped() {
    let fine = PlannedRegion::new(0, 128, 768, 256, 1.0, 32);
    let coarse = PlannedRegion::new(512, 0, 1088, 375, 0.5, 32);
    let regions = [coarse, fine];
    let det = |b: [f32; 4], score: f32| RawDetection {
        score,
        ..car(b[0], b[1], b[2], b[3])
    };
    let part = det([549.0, 192.0, 699.0, 255.0], 0.39);
    let cut = |d: &RawDetection, region: usize, score: f32| {
        Some(Cut {
            bbox: d.bbox,
            score,
            region,
        })
    };
    let cut_by = [None, cut(&part, 1, 0.79)];
    let kept = |whole: RawDetection, cut_by: &[Option<Cut>]| {
        drop_completed_cuts(vec![whole, part], cut_by, &regions, (0.8, 0.9)).len()
    };
    let whole = det([553.0, 191.0, 704.0, 325.0], 0.84);
    assert_eq!(kept(whole, &cut_by), 1);
    // The part scored 0.90 before the cut rule, the whole 0.617 (0.69x): a car of its own.
    assert_eq!(
        kept(
            det([553.0, 191.0, 704.0, 325.0], 0.617),
            &[None, cut(&part, 1, 0.9)]
        ),
        2
    );
    // Inside the fine crop the fine region saw it already: no whole view of more.
    assert_eq!(kept(det([540.0, 190.0, 710.0, 250.0], 0.84), &cut_by), 2);
    // A car beside holds 39% of the part.
    assert_eq!(kept(det([640.0, 191.0, 900.0, 325.0], 0.84), &cut_by), 2);
    // Not cut: nothing to drop.
    assert_eq!(kept(whole, &[None, None]), 2);
    // Two parts of one car, cut by two regions (the fine one's bottom edge, another's top
    // edge at y = 200), each holding the other and reaching past the other's crop, scored
    // as if uncut (`cut_score_factor` 1): neither drops the other.
    let low = PlannedRegion::new(512, 200, 1088, 375, 0.5, 32);
    let other = det([550.0, 200.0, 700.0, 257.0], 0.8);
    let part_as_is = det([549.0, 192.0, 699.0, 255.0], 0.79);
    let both = drop_completed_cuts(
        vec![other, part_as_is],
        &[cut(&other, 2, 0.8), cut(&part_as_is, 1, 0.79)],
        &[coarse, fine, low],
        (0.8, 0.9),
    );
    assert_eq!(both.len(), 2);
}
