//! Times the whole segmentation (`segment::segment`) on KITTI frames: min and median of 300
//! runs a frame. Build it at two commits and run both back to back for an A/B on this noisy
//! machine (criterion compares runs hours apart).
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
    for id in ids {
        let paths = KittiPaths::new(&kitti, &id).expect("frame paths");
        let frame = paths.load(&Limits::default()).expect("frame loads");
        let (w, h) = frame.image.dimensions();
        let pts = &frame.points.points;
        let mut v: Vec<f64> = (0..300)
            .map(|_| {
                let s = Instant::now();
                std::hint::black_box(segment::segment(pts, &frame.calib, w, h, &p));
                s.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        v.sort_by(|a, b| a.total_cmp(b));
        println!("{id} min {:.3} median {:.3}", v[0], v[v.len() / 2]);
    }
}
