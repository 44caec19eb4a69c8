//! What a tensor shape the detector has not run before costs: ONNX Runtime plans memory per
//! input shape, and the regions' shapes change from frame to frame. Each shape of a list is
//! run twice in a row (first sight, then seen), the shapes in a fresh order each round; the
//! medians of both and their difference.
//!
//! `cargo run --release --example shape_cost [ROUNDS]` (one ONNX Runtime thread, the default
//! arena; `RYOLO_MODEL`, `ORT_DYLIB_PATH` as for every command).
use ryolo::detect::yolox::{Yolox, YoloxConfig};
use ryolo::detect::{Detector, TensorShape};
use std::time::Instant;

fn main() {
    let rounds: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    // `RYOLO_MODEL`, `ORT_DYLIB_PATH`; one thread, the default arena.
    let cfg = YoloxConfig::default();
    let mut first = Vec::new();
    let mut again = Vec::new();
    // Region-like shapes (multiples of 32), a different set each round so each is new.
    for round in 0..rounds {
        let mut yolox = Yolox::load(&cfg).expect("the model loads (run scripts/setup.sh)");
        for k in 0..12usize {
            let width = 32 * (4 + (k * 7 + round * 3) % 30);
            let height = 32 * (3 + (k * 5 + round) % 6);
            let shape = TensorShape { width, height };
            let t = vec![114.0f32; 3 * width * height];
            let s = Instant::now();
            std::hint::black_box(yolox.infer(&t, shape, 0.3).expect("run"));
            let a = s.elapsed().as_secs_f64() * 1e3;
            let s = Instant::now();
            std::hint::black_box(yolox.infer(&t, shape, 0.3).expect("run"));
            let b = s.elapsed().as_secs_f64() * 1e3;
            println!("{width}x{height}\tfirst {a:.2} ms\tagain {b:.2} ms");
            if k > 0 {
                first.push(a);
                again.push(b);
            }
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let d: Vec<f64> = first.iter().zip(&again).map(|(a, b)| a - b).collect();
    println!(
        "median first {:.2} ms, again {:.2} ms, first - again {:.2} ms ({} shapes)",
        median(first.clone()),
        median(again.clone()),
        median(d),
        first.len()
    );
}
