use super::*;

fn gt(kind: &str, b: Box2) -> LabelObject {
    LabelObject {
        kind: kind.into(),
        truncated: 0.0,
        occluded: 0,
        alpha: 0.0,
        bbox: b,
        dimensions: [1.5, 1.6, 3.9],
        location: [0.0, 1.7, 10.0],
        rotation_y: 0.0,
        score: None,
    }
}
fn det(name: &str, b: Box2, s: f32) -> EvalDet {
    EvalDet {
        name: name.into(),
        bbox: b,
        score: s,
    }
}
fn bx(x: f32) -> Box2 {
    Box2::new(x, 100.0, x + 60.0, 160.0)
}

#[test]
fn perfect_detector_scores_100() {
    let perfect = |n: usize| -> Vec<EvalFrame> {
        (0..n)
            .map(|k| EvalFrame {
                gt: vec![gt("Car", bx(10.0))],
                dets: vec![det("Car", bx(10.0), 0.1 + k as f32 / 100.0)],
            })
            .collect()
    };
    // With more valid boxes than recall steps, the devkit reaches 100.
    let r = average_precision(&perfect(80), Evaluated::Car, Difficulty::Moderate);
    assert_eq!(r.n_gt, 80);
    assert!((r.ap40 - 100.0).abs() < 1e-3, "{r:?}");
    assert!((r.ap11 - 100.0).abs() < 1e-3, "{r:?}");
    assert!((r.ap_curve - 100.0).abs() < 1e-3, "{r:?}");
    // With exactly 40 the devkit's sampling tops out at 39/40; the whole curve does not.
    let r = average_precision(&perfect(40), Evaluated::Car, Difficulty::Moderate);
    assert!((r.ap40 - 97.5).abs() < 1e-3, "{r:?}");
    assert!((r.ap_curve - 100.0).abs() < 1e-3, "{r:?}");
}

#[test]
fn few_boxes_cap_the_devkit_but_not_the_curve() {
    // 4 cars found perfectly: the devkit's sampling gives (4 thresholds, recall 1/4 steps).
    let frames = vec![EvalFrame {
        gt: (0..4).map(|k| gt("Car", bx(100.0 * k as f32))).collect(),
        dets: (0..4)
            .map(|k| det("Car", bx(100.0 * k as f32), 0.9 - k as f32 * 0.1))
            .collect(),
    }];
    let r = average_precision(&frames, Evaluated::Car, Difficulty::Moderate);
    assert_eq!(r.n_gt, 4);
    assert!((r.ap_curve - 100.0).abs() < 1e-3);
    // Four sampled thresholds fill prec[0..4] with 1.0: R40 counts indices 1..=3 -> 3/40.
    assert!((r.ap40 - 7.5).abs() < 1e-3, "{r:?}");
    // 11-point: indices 0 and 4 -> only index 0 is filled -> 1/11.
    assert!((r.ap11 - 100.0 / 11.0).abs() < 1e-3, "{r:?}");
}

#[test]
fn false_positive_worked_by_hand() {
    // 2 pedestrians; detections: TP 0.9, FP 0.8 (nothing there), TP 0.7.
    // Curve: (P=1, R=.5) at 0.9; (P=2/3, R=1) at 0.7. Interpolated precision: 1 for
    // recall <= .5 (20 points), 2/3 above (20 points): AP = (20 + 20*2/3)/40 = 83.33.
    let frames = vec![EvalFrame {
        gt: vec![gt("Pedestrian", bx(0.0)), gt("Pedestrian", bx(200.0))],
        dets: vec![
            det("Pedestrian", bx(0.0), 0.9),
            det("Pedestrian", bx(500.0), 0.8),
            det("Pedestrian", bx(200.0), 0.7),
        ],
    }];
    let r = average_precision(&frames, Evaluated::Pedestrian, Difficulty::Moderate);
    assert!((r.ap_curve - 83.333).abs() < 0.01, "{r:?}");
}

#[test]
fn dontcare_and_neighbours_are_ignored() {
    // A detection inside a DontCare region and one on a Van: neither is a false positive.
    let frames = vec![EvalFrame {
        gt: vec![
            gt("Car", bx(0.0)),
            gt("DontCare", bx(300.0)),
            gt("Van", bx(600.0)),
        ],
        dets: vec![
            det("Car", bx(0.0), 0.9),
            det("Car", bx(300.0), 0.95),
            det("Car", bx(600.0), 0.97),
        ],
    }];
    let r = average_precision(&frames, Evaluated::Car, Difficulty::Moderate);
    assert_eq!(r.n_gt, 1);
    assert!((r.ap_curve - 100.0).abs() < 1e-3, "{r:?}");
    // Without the DontCare line the 0.95 detection is a false positive ahead of the TP.
    let frames = vec![EvalFrame {
        gt: vec![gt("Car", bx(0.0))],
        dets: vec![det("Car", bx(0.0), 0.9), det("Car", bx(300.0), 0.95)],
    }];
    let r = average_precision(&frames, Evaluated::Car, Difficulty::Moderate);
    assert!((r.ap_curve - 50.0).abs() < 1e-3, "{r:?}");
    // Small boxes are not counted at Easy (min height 40 px): no ground truth there.
    let small = vec![EvalFrame {
        gt: vec![gt("Car", Box2::new(0.0, 0.0, 30.0, 30.0))],
        dets: vec![],
    }];
    assert_eq!(
        average_precision(&small, Evaluated::Car, Difficulty::Easy).n_gt,
        0
    );
    assert_eq!(
        average_precision(&small, Evaluated::Car, Difficulty::Moderate).n_gt,
        1
    );
}
