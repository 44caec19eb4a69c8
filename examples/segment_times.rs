//! Times the whole segmentation (`segment::segment`) on KITTI frames: min and median of 300
//! runs a frame, each stage's median, and the medians over the frames. Build it at two commits
//! and run both back to back for an A/B on this noisy machine (criterion compares runs hours
//! apart).
//!
//! `cargo run --release --example segment_times -- 000008 000142` (all frames when none given;
//! the folder is `RYOLO_KITTI` or `../shared/data/kitti`).
use ryolo::frame::{KittiPaths, Limits};
use ryolo::segment::{self, Params};
use std::path::PathBuf;
use std::time::Instant;

fn main() {
    let kitti = std::env::var_os("RYOLO_KITTI")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../shared/data/kitti"));
    let mut ids: Vec<String> = std::env::args().skip(1).collect();
    if ids.is_empty() {
        ids = ryolo::frame::kitti_frame_ids(&kitti).expect("a KITTI folder");
    }
    let p = Params::default();
    let median = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    let mut all = [vec![], vec![], vec![], vec![]];
    for id in ids {
        let paths = KittiPaths::new(&kitti, &id).expect("frame paths");
        let frame = paths.load(&Limits::default()).expect("frame loads");
        let (w, h) = frame.image.dimensions();
        let pts = &frame.points.points;
        let mut runs = [vec![], vec![], vec![], vec![]];
        for _ in 0..300 {
            let s = Instant::now();
            let seg = std::hint::black_box(segment::segment(pts, &frame.calib, w, h, &p));
            runs[0].push(s.elapsed().as_secs_f64() * 1e3);
            runs[1].push(seg.times.fov);
            runs[2].push(seg.times.ground);
            runs[3].push(seg.times.clusters);
        }
        let min = runs[0].iter().copied().fold(f64::INFINITY, f64::min);
        let m = runs.map(median);
        println!(
            "{id} min {min:.3} median {:.3} (view crop + rings {:.3}, ground {:.3}, clusters {:.3})",
            m[0], m[1], m[2], m[3]
        );
        for (a, x) in all.iter_mut().zip(m) {
            a.push(x);
        }
    }
    let m = all.map(median);
    println!(
        "median over frames: whole {:.3} ms (view crop + rings {:.3}, ground {:.3}, clusters {:.3})",
        m[0], m[1], m[2], m[3]
    );
}
