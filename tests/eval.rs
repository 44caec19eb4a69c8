//! `ryolo eval`'s protocol on the shared frames: the two folds cover every labelled frame
//! once, AP is monotone in the score threshold (adding lower-ranked detections may only
//! extend the precision-recall curve) in every mode on each fold, car headings and facing
//! directions agree with `label_2`, and R-YOLO is not worse than the gated full-image baseline
//! on any class or on small objects.

mod common;

use ryolo::api::Options;
use ryolo::eval::{evaluate, fold, Evaluation, Run, Thresholds, FOLDS};
use ryolo::frame::Limits;
use std::process::Command;

#[test]
fn the_folds_split_the_shared_frames() {
    let Some(a) = common::assets() else { return };
    let mut all: Vec<String> = FOLDS
        .iter()
        .flat_map(|(name, _)| fold(name).unwrap())
        .collect();
    all.sort();
    let mut labelled = ryolo::frame::kitti_frame_ids(&a.kitti).unwrap();
    labelled.sort();
    assert_eq!(all, labelled, "each labelled frame in exactly one fold");
    assert_eq!(fold("A").unwrap().len(), 11);
    assert!(fold("c").is_none());
}

/// The evaluation of `runs` on `frames` at the default thresholds (0.05 for AP, 0.3).
fn evaluate_runs(a: &common::Assets, frames: &[String], runs: &[&str]) -> ryolo::eval::Report {
    let mut p = a.pipeline();
    let runs: Vec<Run> = runs.iter().map(|s| s.parse().unwrap()).collect();
    let thresholds = Thresholds::default();
    assert_eq!((thresholds.ap, thresholds.operating), (0.05, 0.3));
    let evaluation = Evaluation {
        dir: &a.kitti,
        frames,
        runs: &runs,
        base: Options::default(),
        thresholds,
        explain: false,
        limits: Limits::default(),
    };
    evaluate(&mut p, &evaluation, |_, _, _| {}).unwrap()
}

/// Every (run, class, difficulty) of a report: the AP of the whole curve (from 0.05) is at
/// least the AP of the curve cut at 0.3. Returns how many were checked.
fn assert_monotone(report: &ryolo::eval::Report, what: &str) -> usize {
    let mut checked = 0;
    for (run, m) in &report.modes {
        for (class, by_diff) in &m.ap_curve {
            for (diff, &low) in by_diff {
                let high = m.ap_curve_operating[class][diff];
                assert!(
                    low + 1e-3 >= high,
                    "{what} {run} {class} {diff}: AP {low:.1} at 0.05 < {high:.1} at 0.3"
                );
                checked += 1;
            }
        }
    }
    checked
}

#[test]
fn ap_is_monotone_in_the_threshold_in_every_mode_on_each_fold() {
    let Some(a) = common::assets() else { return };
    let modes = [
        "ryolo",
        "full",
        "full-native",
        "full-native+gate",
        "full+gate",
    ];
    for (name, _) in FOLDS {
        let frames = fold(name).unwrap();
        let report = evaluate_runs(&a, &frames, &modes);
        assert_eq!(report.frames, 11);
        assert_eq!(assert_monotone(&report, name), modes.len() * 3 * 3);
        // The cost row's costliest frame: the native image is padded to the stride (1248 x
        // 384) on every frame, so its costliest is its mean; R-YOLO's varies by frame.
        let native = &report.modes["full-native"].detector;
        assert_eq!(native.max_pixels, 1248 * 384);
        assert_eq!(native.pixels_per_frame, (1248 * 384) as f64);
        let r = &report.modes["ryolo"].detector;
        assert!(r.max_pixels as f64 > r.pixels_per_frame, "{r:?}");
        assert!(frames.contains(&r.max_pixels_frame), "{r:?}");
        // The tail row: a frame of the fold, no faster than the median frame (a bound, not a
        // timing: the slowest of 11 totals is at least their median).
        for (run, m) in &report.modes {
            let t = &m.tail;
            assert!(frames.contains(&t.slowest_frame), "{run}: {t:?}");
            assert!(t.slowest_total_ms >= m.timings_ms["total"], "{run}: {t:?}");
            assert!(t.slowest_over_median >= 1.0, "{run}: {t:?}");
        }
    }
}

#[test]
fn ap_at_a_low_threshold_is_at_least_ap_at_the_operating_one() {
    let Some(a) = common::assets() else { return };
    let frames = ryolo::frame::kitti_frame_ids(&a.kitti).unwrap();
    let report = evaluate_runs(&a, &frames, &["ryolo", "full-native+gate"]);
    assert_eq!(report.frames, 22);
    assert_eq!(assert_monotone(&report, "pooled"), 2 * 3 * 3);
    // 3D boxes against label_2: the headings of matched cars with 50 points or more, within
    // 30 degrees of the label's axis for at least 80% of them; half of all 3D car matches
    // with a bird's-eye-view IoU of 0.5.
    let cars = &report.modes["ryolo"].boxes_3d["car"];
    assert!(cars.heading_count >= 25, "{cars:?}");
    assert!(cars.heading_within_30 >= 80.0, "{cars:?}");
    // Over the whole turn (front and back told apart), the same cars: 80% within 30 degrees,
    // and where the box says its facing is known, three in four.
    assert!(cars.direction_within_30 >= 80.0, "{cars:?}");
    assert!(
        cars.facing_known >= 20 && 4 * cars.facing_known_within_30 >= 3 * cars.facing_known,
        "{cars:?}"
    );
    assert!(2 * cars.bev_iou_50 >= cars.matched, "{cars:?}");
    // KITTI's truncated and occluded fields, estimated: most labelled-visible objects are
    // estimated visible and most labelled-occluded ones occluded; no whole object is truncated.
    let v = &report.modes["ryolo"].visibility;
    assert!(
        v.visible.1 >= 30 && 10 * v.visible.0 >= 9 * v.visible.1,
        "{v:?}"
    );
    assert!(
        v.occluded.1 >= 10 && 10 * v.occluded.0 >= 8 * v.occluded.1,
        "{v:?}"
    );
    assert_eq!(v.whole.0, v.whole.1, "{v:?}");
    assert!(
        v.truncated.1 >= 5 && v.truncated.0 + 1 >= v.truncated.1,
        "{v:?}"
    );
    // The detector's cost, free of timing noise: the native baseline's one image per frame
    // (1224-1242 x 370-376 here) padded to the 32 px stride is 1248 x 384; ryolo under half.
    let native = &report.modes["full-native+gate"].detector;
    assert_eq!(native.pixels_per_frame, 1248.0 * 384.0, "{native:?}");
    assert_eq!(native.runs_per_frame, 1.0);
    let ryolo = &report.modes["ryolo"].detector;
    assert!(
        ryolo.pixels_per_frame < 0.5 * native.pixels_per_frame && ryolo.runs_per_frame >= 1.0,
        "{ryolo:?}"
    );
    // The README's claim against the fair baseline (the whole image at native scale, gated and
    // verified alike), on the 22 frames: no class's moderate AP lower, and at least as many
    // small objects found at no lower precision.
    let base = &report.modes["full-native+gate"];
    let ours = &report.modes["ryolo"];
    for class in ["car", "pedestrian", "cyclist"] {
        let (b, o) = (
            base.ap_curve[class]["moderate"],
            ours.ap_curve[class]["moderate"],
        );
        assert!(
            o + 1e-3 >= b,
            "{class} moderate AP: ryolo {o:.1} < baseline {b:.1}"
        );
    }
    let (b, o) = (&base.small_objects, &ours.small_objects);
    assert!(o.count >= 20 && o.found >= b.found, "{o:?} vs {b:?}");
    assert!(
        o.tp * (b.tp + b.fp) >= b.tp * (o.tp + o.fp),
        "small-object precision {o:?} vs {b:?}"
    );
}

#[test]
fn eval_takes_max_regions_and_nms_and_names_them_when_out_of_range() {
    let Some(a) = common::assets() else { return };
    let run = |flag: &str, n: &str| {
        Command::new(env!("CARGO_BIN_EXE_ryolo"))
            .args(["eval", "--frames", "000008", "--mode", "ryolo", "--json"])
            .args([flag, n, "--kitti"])
            .arg(&a.kitti)
            .env("RYOLO_MODEL", &a.model)
            .env("ORT_DYLIB_PATH", &a.ort_lib)
            .output()
            .unwrap()
    };
    for (flag, bad) in [("--max-regions", "9"), ("--nms-threshold", "1.5")] {
        let out = run(flag, bad);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{err}");
        assert!(
            err.contains(flag) && err.contains(&format!("got {bad}")),
            "{err}"
        );
    }
    let ok = run("--max-regions", "1");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&ok.stdout).unwrap();
    assert!(report["modes"]["ryolo"].is_object(), "{report}");
}
