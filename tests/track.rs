//! `ryolo track` and `ryolo eval-track` end to end on the shared KITTI tracking benchmark: the
//! files the benchmark's tools read, and the labels themselves as detections, which a tracker
//! must follow with no identity switch and no false positive.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn tracking() -> Option<PathBuf> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/kitti-tracking");
    if d.join("label_02/0012.txt").exists() {
        return Some(d);
    }
    common::missing(&format!("{} (the KITTI tracking benchmark)", d.display()));
    None
}

fn ryolo(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_ryolo"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

/// The labels of `seq` written as detections of score 1 (the benchmark's detection format).
fn labels_as_detections(labels: &Path, out: &Path, seq: &str) -> usize {
    let text = std::fs::read_to_string(labels.join(format!("{seq}.txt"))).unwrap();
    let mut n = 0;
    for (class, code) in [("Car", 2), ("Pedestrian", 1), ("Cyclist", 3)] {
        let dir = out.join(class);
        std::fs::create_dir_all(&dir).unwrap();
        let lines: Vec<String> = text
            .lines()
            .map(|l| l.split_whitespace().collect::<Vec<_>>())
            .filter(|f| f[2] == class)
            .map(|f| {
                // frame, type, x1 y1 x2 y2, score, h w l x y z ry, alpha
                format!(
                    "{},{code},{},{},{},{},1,{},{},{},{},{},{},{},{}",
                    f[0],
                    f[6],
                    f[7],
                    f[8],
                    f[9],
                    f[10],
                    f[11],
                    f[12],
                    f[13],
                    f[14],
                    f[15],
                    f[16],
                    f[5]
                )
            })
            .collect();
        n += lines.len();
        std::fs::write(dir.join(format!("{seq}.txt")), lines.join("\n") + "\n").unwrap();
    }
    n
}

#[test]
fn the_labels_as_detections_are_tracked_without_a_switch_and_scored_by_eval_track() {
    let Some(t) = tracking() else { return };
    let dir = std::env::temp_dir().join(format!("ryolo-track-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let dets = dir.join("dets");
    let n = labels_as_detections(&t.join("label_02"), &dets, "0012");
    assert!(n > 0);
    let seqmap = dir.join("seqmap");
    std::fs::write(&seqmap, "0012 empty 000000 000078\n").unwrap();
    let (d, s, o) = (
        dets.display().to_string(),
        seqmap.display().to_string(),
        dir.join("out"),
    );
    let run: serde_json::Value = serde_json::from_str(&ryolo(&[
        "track",
        "--detections",
        &d,
        "--seqmap",
        &s,
        "--out",
        &o.display().to_string(),
        // Exact boxes end when the object leaves: a coasted box past the end would be false.
        "--set",
        "track.pedestrian.write_missed=0",
    ]))
    .unwrap();
    assert_eq!(run["detections"], n);
    // Every line: the 17 KITTI fields and a score; one id once a frame.
    let text = std::fs::read_to_string(o.join("data/0012.txt")).unwrap();
    let mut seen = std::collections::HashSet::new();
    for l in text.lines() {
        let f: Vec<&str> = l.split_whitespace().collect();
        assert_eq!(f.len(), 18, "{l}");
        assert!(seen.insert((f[0].to_string(), f[1].to_string())), "{l}");
    }
    let labels = t.join("label_02").display().to_string();
    let results_dir = o.display().to_string();
    let base = [
        "eval-track",
        "--results",
        &results_dir,
        "--labels",
        &labels,
        "--seqmap",
        &s,
        "--json",
    ];
    let out = ryolo(&base);
    let results: Vec<serde_json::Value> = serde_json::from_str(&out).unwrap();
    assert_eq!(
        results.len(),
        3 * 4,
        "three classes at 3D 0.25, 0.5, 0.7 and 2D 0.5"
    );
    for r in &results {
        let b = &r["best"];
        let (tp, fp, ids) = (
            b["tp"].as_u64().unwrap(),
            b["fp"].as_u64().unwrap(),
            b["ids"].as_u64().unwrap(),
        );
        if tp == 0 {
            continue;
        }
        // Exact boxes: no false positive, no switch; a track is written from its second hit
        // (cars) or later, so each trajectory may miss its first frames, and no more.
        assert_eq!((fp, ids), (0, 0), "{r}");
        let lost = b["fn"].as_u64().unwrap();
        let most = 3 * b["trajectories"].as_u64().unwrap();
        assert!(lost <= most, "{lost} missed over {most}: {r}");
    }
    // An empty list asks for no setting of that kind; an overlap outside (0, 1] is refused,
    // naming the option.
    let only_3d: Vec<serde_json::Value> = serde_json::from_str(&ryolo(
        &[&base[..], &["--iou-3d", "0.5", "--iou-2d", ""]].concat(),
    ))
    .unwrap();
    assert_eq!(only_3d.len(), 3, "three classes at 3D 0.5 only");
    for bad in [
        ["--iou-3d", "1.5"],
        ["--iou-2d", "0"],
        ["--iou-3d", "0.5,x"],
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_ryolo"))
            .args([&base[..], &bad[..]].concat())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(bad[0]),
            "{bad:?}: {err}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
