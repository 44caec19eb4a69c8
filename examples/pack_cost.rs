//! What packing regions into shared detector runs (`detect.pack_runs`) saves, side by side in
//! one process: every frame through the whole pipeline with packing on and off, the two
//! alternated run by run (this machine's speed drifts), `ROUNDS` of each. Prints each frame's
//! runs and median detection stage with each setting, and over the frames the sum of the
//! medians and the median of the per-frame ratios.
//!
//! `cargo run --release --example pack_cost -- [ROUNDS] [FRAME...]` (all frames when none
//! given; the folder is `RYOLO_KITTI` or `../shared/data/kitti`; `RYOLO_MODEL`,
//! `ORT_DYLIB_PATH` as for every command).
use ryolo::api::Options;
use ryolo::detect::yolox::YoloxConfig;
use ryolo::frame::{KittiPaths, Limits};
use ryolo::pipeline::{Config, Pipeline};
use std::path::PathBuf;

fn main() {
    let kitti = std::env::var_os("RYOLO_KITTI")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../shared/data/kitti"));
    let mut args = std::env::args().skip(1);
    let rounds: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(20);
    let mut ids: Vec<String> = args.collect();
    if ids.is_empty() {
        ids = ryolo::frame::kitti_frame_ids(&kitti).expect("a KITTI folder");
    }
    let config = |pack: bool| {
        let mut c = Config::default();
        c.detect.pack_runs = pack;
        c
    };
    let mut p = Pipeline::load(&YoloxConfig::default(), config(true)).expect("the model loads");
    let opts = Options::default();
    let median = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    let (mut sums, mut ratios) = ([0.0; 2], Vec::new());
    println!("| frame | runs packed / alone | detection ms packed | alone | ratio |\n|---|---|---|---|---|");
    for id in &ids {
        let frame = KittiPaths::new(&kitti, id)
            .expect("frame paths")
            .load(&Limits::default())
            .expect("frame loads");
        let mut ms = [Vec::new(), Vec::new()];
        let mut runs = [0; 2];
        for round in 0..=rounds {
            for k in 0..2 {
                // Alternate which setting goes first; round 0 warms both up.
                let pack = (k + round) % 2 == 0;
                p.set_config(config(pack)).expect("valid config");
                let out = p.run(&frame, &opts).expect("the frame runs");
                let slot = usize::from(!pack);
                runs[slot] = out.result.detector_runs();
                if round > 0 {
                    ms[slot].push(out.result.timings_ms.detection);
                }
            }
        }
        let m = [median(&mut ms[0]), median(&mut ms[1])];
        sums[0] += m[0];
        sums[1] += m[1];
        ratios.push(m[0] / m[1]);
        println!(
            "| {id} | {} / {} | {:.2} | {:.2} | {:.3} |",
            runs[0],
            runs[1],
            m[0],
            m[1],
            m[0] / m[1]
        );
    }
    println!(
        "\n{} frames, {rounds} rounds: detection medians summed {:.1} ms packed, {:.1} alone ({:.3}x); median per-frame ratio {:.3}",
        ids.len(),
        sums[0],
        sums[1],
        sums[0] / sums[1],
        median(&mut ratios)
    );
}
