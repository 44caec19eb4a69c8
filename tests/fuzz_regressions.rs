//! Replays the fuzz corpus (fuzz/corpus/TARGET: seeds) and every crash the fuzzers found
//! (fuzz/regressions/TARGET) through the fuzz targets' own bodies (`ryolo::fuzzing`), so a
//! fixed crash stays fixed without libFuzzer in the loop. `scripts/fuzz.sh` runs the fuzzers.

use std::path::PathBuf;

#[test]
fn corpus_and_found_crashes_replay_without_panic() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut failures = Vec::new();
    for (name, target) in ryolo::fuzzing::TARGETS {
        let mut n = 0;
        for dir in ["corpus", "regressions"] {
            let Ok(entries) = std::fs::read_dir(root.join(dir).join(name)) else {
                continue;
            };
            for e in entries.flatten() {
                let data = std::fs::read(e.path()).unwrap();
                n += 1;
                if std::panic::catch_unwind(|| target(&data)).is_err() {
                    failures.push(e.path().display().to_string());
                }
            }
        }
        assert!(n > 0, "no seeds for fuzz target {name}");
    }
    assert!(failures.is_empty(), "panicked on: {failures:?}");
}

/// The pipeline target's seed of a street (ground, a car at 12 m, a person at 8 m, three stub
/// boxes) reaches every stage: clusters, regions, detections and fused objects.
#[test]
fn the_pipeline_seed_reaches_fusion() {
    let seed =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/pipeline/kitti_like_ryolo.bin");
    let r = ryolo::fuzzing::run_pipeline(&std::fs::read(seed).unwrap()).expect("a frame");
    assert!(r.segmentation.clusters_kept >= 2, "{:?}", r.segmentation);
    assert!(!r.regions.is_empty() && !r.detections.is_empty());
    assert!(
        r.objects
            .iter()
            .any(|o| o.source == ryolo::api::Source::Fused),
        "{:#?}",
        r.objects
    );
}
