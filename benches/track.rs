//! The tracker over the KITTI tracking benchmark's validation split (the shared PointRCNN
//! detections, 11 sequences, 3,908 frames, three classes), files read once beforehand.
//! Run: `cargo bench --bench track`. Skips when ../shared is absent.

use criterion::{criterion_group, criterion_main, Criterion};
use ryolo::track::{kitti, read_detections, track_sequence, TrackParams};
use std::hint::black_box;
use std::path::PathBuf;

fn bench(c: &mut Criterion) {
    let t = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/kitti-tracking");
    let map = t.join("evaluate_tracking.seqmap.val");
    if !map.exists() {
        eprintln!("SKIPPED: {} not found", map.display());
        return;
    }
    let seqs = kitti::parse_seqmap(&std::fs::read_to_string(&map).unwrap(), "seqmap").unwrap();
    let dir = t.join("detections/pointrcnn");
    let inputs: Vec<_> = seqs
        .iter()
        .map(|(s, n)| (read_detections(&dir, s).unwrap(), *n))
        .collect();
    let p = TrackParams::default();
    let mut g = c.benchmark_group("track");
    g.sample_size(20);
    g.bench_function("validation_split_3908_frames", |b| {
        b.iter(|| {
            for (d, n) in &inputs {
                black_box(track_sequence(black_box(d), *n, &p));
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
