//! Hand-made sequences, each pinning one rule of the count.

use super::*;
use crate::track::geometry::Box3;

fn car(frame: u32, id: i64, kind: &str, x: f64, score: Option<f64>) -> Labelled {
    Labelled {
        frame,
        id,
        kind: kind.into(),
        truncated: 0,
        occluded: 0,
        alpha: 0.0,
        box2: [100.0 * x, 100.0, 100.0 * x + 80.0, 160.0],
        box3: Box3 {
            x,
            y: 1.6,
            z: 20.0,
            h: 1.5,
            w: 1.6,
            l: 4.0,
            ry: 0.0,
        },
        score,
    }
}

fn run(labels: &[Labelled], results: &[Labelled], rules: &Rules) -> Totals {
    let seq = SequenceData::new("0000", 0, labels, results, TrackClass::Car, rules);
    pass(&[seq], f64::NEG_INFINITY, rules).0
}

#[test]
fn an_id_switch_a_fragmentation_and_a_miss_are_counted_by_hand() {
    let rules = Rules::default();
    // One car over 5 frames; the tracker follows it as 7, loses it in frame 2, and picks it
    // up again as 8: no switch (the frame before is untracked), one fragmentation, one miss.
    let labels: Vec<_> = (0..5).map(|f| car(f, 1, "Car", 0.0, None)).collect();
    let ids = [Some(7), Some(7), None, Some(8), Some(8)];
    let results: Vec<_> = ids
        .iter()
        .enumerate()
        .filter_map(|(f, id)| id.map(|id| car(f as u32, id, "Car", 0.0, Some(1.0))))
        .collect();
    let t = run(&labels, &results, &rules);
    assert_eq!((t.tp, t.fp, t.fn_, t.ids, t.frag), (4, 0, 1, 0, 1));
    assert!((t.mota() - (1.0 - 1.0 / 5.0)).abs() < 1e-12);
    // Picked up as 8 with no gap: one switch, one fragmentation.
    let results: Vec<_> = [7, 7, 7, 8, 8]
        .iter()
        .enumerate()
        .map(|(f, &id)| car(f as u32, id, "Car", 0.0, Some(1.0)))
        .collect();
    let t = run(&labels, &results, &rules);
    assert_eq!((t.tp, t.fp, t.fn_, t.ids, t.frag), (5, 0, 0, 1, 1));
    assert!((t.mota() - 0.8).abs() < 1e-12);
}

#[test]
fn dontcare_vans_small_boxes_and_truncated_cars_count_for_nothing() {
    let rules = Rules {
        space: Space::Box2d,
        min_overlap: 0.5,
        ..Rules::default()
    };
    let mut truncated = car(0, 2, "Car", 5.0, None);
    truncated.truncated = 1;
    let mut dontcare = car(0, -1, "DontCare", 10.0, None);
    dontcare.box2 = [990.0, 90.0, 1100.0, 170.0];
    let labels = vec![
        car(0, 1, "Car", 0.0, None),
        truncated,
        car(0, 3, "Van", 15.0, None),
        dontcare,
    ];
    let mut small = car(0, 14, "Car", 20.0, Some(1.0));
    small.box2 = [2000.0, 100.0, 2030.0, 120.0];
    let results = vec![
        car(0, 10, "Car", 0.0, Some(1.0)),  // on the car: TP
        car(0, 11, "Car", 5.0, Some(1.0)),  // on the truncated car: TP, not counted in n_gt
        car(0, 12, "Car", 10.0, Some(1.0)), // inside the DontCare area: nothing
        car(0, 13, "Car", 15.0, Some(1.0)), // on the van: nothing
        small,                              // 20 px tall, on nothing: nothing
        car(0, 15, "Car", 30.0, Some(1.0)), // on nothing: FP
    ];
    let t = run(&labels, &results, &rules);
    // The van pairs with 13 (a pair whose ground truth is ignored), like the truncated car.
    assert_eq!((t.tp, t.fp, t.fn_, t.n_gt), (3, 1, 0, 1));
}

#[test]
fn the_recall_sweep_follows_the_scores_of_whole_tracks() {
    // 40 cars, one frame each; track k scores k. Each paired score is one recall step of
    // 1/40: the k-th threshold (k = 0, 1, ...) is the score 39 - k at the target recall k/40;
    // the first (target 0) is dropped, so 39 thresholds remain.
    let rules = Rules::default();
    let labels: Vec<_> = (0..40)
        .map(|k| car(k, k as i64, "Car", 0.0, None))
        .collect();
    let results: Vec<_> = (0..40)
        .map(|k| car(k, 100 + k as i64, "Car", 0.0, Some(k as f64)))
        .collect();
    let seq = SequenceData::new("0000", 0, &labels, &results, TrackClass::Car, &rules);
    let (all, scores) = pass(std::slice::from_ref(&seq), f64::NEG_INFINITY, &rules);
    assert_eq!((all.tp, all.fp), (40, 0));
    let th = thresholds(&scores, 40, 40);
    assert_eq!(th.len(), 39);
    assert_eq!(th[0].0, 38.0);
    assert!((th[0].1 - 0.025).abs() < 1e-12);
    assert_eq!(th[38].0, 0.0);
    // A threshold drops whole tracks: at 38 two of the 40 cars are kept.
    let (at38, _) = pass(std::slice::from_ref(&seq), 38.0, &rules);
    assert_eq!((at38.tp, at38.fn_), (2, 38));
    let r = evaluate(&[seq], TrackClass::Car, &rules);
    // Error-free at each of its 39 points (sMOTA 1), averaged over 40.
    assert!((r.samota - 39.0 / 40.0).abs() < 1e-9, "{}", r.samota);
    assert!((r.mota - 1.0).abs() < 1e-12);
}

/// A DontCare area has no 3D box, so in 3D it absorbs a tracker box by the image boxes as in
/// 2D: more than half the tracker's image box inside it, whatever the pairing threshold.
#[test]
fn a_dontcare_area_absorbs_by_the_image_box_in_3d_and_at_any_threshold() {
    let mut dontcare = car(0, -1, "DontCare", 10.0, None);
    dontcare.box3 = Box3::DONTCARE;
    // The tracker's boxes are 80 px wide; the area's left edge at 1000 px.
    dontcare.box2 = [1000.0, 90.0, 1200.0, 170.0];
    let labels = vec![car(0, 1, "Car", 0.0, None), dontcare];
    let inside = |id: i64, x1: f64| {
        let mut t = car(0, id, "Car", 10.0, Some(1.0));
        t.box2 = [x1, 100.0, x1 + 80.0, 160.0];
        t
    };
    let results = vec![
        car(0, 10, "Car", 0.0, Some(1.0)), // on the car: TP
        inside(11, 1000.0),                // all of it inside: nothing
        inside(12, 950.0),                 // 30 of 80 px inside (0.375): FP
        inside(13, 955.0),                 // 35 of 80 px inside (0.44): FP
        inside(14, 955.0 + 30.0),          // 65 of 80 px inside (0.81): nothing
    ];
    for (space, min_overlap) in [
        (Space::Box3d, 0.25),
        (Space::Box3d, 0.7),
        (Space::Box2d, 0.7),
    ] {
        let rules = Rules {
            space,
            min_overlap,
            ..Rules::default()
        };
        let t = run(&labels, &results, &rules);
        assert_eq!((t.tp, t.fp, t.fn_), (1, 2, 0), "{space:?} {min_overlap}");
    }
}
