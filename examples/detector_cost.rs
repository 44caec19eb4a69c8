//! The detector's cost model: one YOLOX run timed against its tensor size, from 64 x 64 to
//! 1248 x 384 (the full KITTI image at scale 1), each size's median over `RUNS` runs with the
//! sizes interleaved round by round (this machine's speed drifts); then what one more run costs
//! whatever its size (the intercept through the small tensors) and what a pixel costs at region
//! sizes (the slope through the large ones). The planner's `regions.run_overhead_px` stands for
//! the first in pixels.
//!
//! `cargo run --release --example detector_cost [RUNS]` (after scripts/setup.sh; `RYOLO_MODEL`,
//! `ORT_DYLIB_PATH` as for every command; one ONNX Runtime thread, the service's default).
use ryolo::detect::yolox::{Yolox, YoloxConfig};
use ryolo::detect::{Detector, TensorShape};
use std::time::Instant;

const SIZES: [(usize, usize); 9] = [
    (64, 64),
    (128, 128),
    (256, 128),
    (256, 256),
    (416, 416),
    (640, 192),
    (640, 384),
    (960, 320),
    (1248, 384),
];

fn main() {
    let runs: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(30);
    // `RYOLO_MODEL`, `ORT_DYLIB_PATH`; one thread, the default arena.
    let cfg = YoloxConfig::default();
    let mut yolox = Yolox::load(&cfg).expect("the model loads (run scripts/setup.sh)");
    // A mid-grey tensor: the cost of a run does not depend on what it shows, only on how many
    // candidates pass the threshold, which 0.3 keeps near none.
    let tensors: Vec<(TensorShape, Vec<f32>)> = SIZES
        .iter()
        .map(|&(width, height)| {
            (
                TensorShape { width, height },
                vec![114.0; 3 * width * height],
            )
        })
        .collect();
    for (shape, t) in &tensors {
        yolox.infer(t, *shape, 0.3).expect("warm-up run");
    }
    let mut ms = vec![Vec::with_capacity(runs); tensors.len()];
    for _ in 0..runs {
        for (k, (shape, t)) in tensors.iter().enumerate() {
            let s = Instant::now();
            std::hint::black_box(yolox.infer(t, *shape, 0.3).expect("run"));
            ms[k].push(s.elapsed().as_secs_f64() * 1e3);
        }
    }
    println!("| tensor | pixels | median ms | min ms |\n|---|---|---|---|");
    let mut points = Vec::new();
    for ((shape, _), v) in tensors.iter().zip(ms.iter_mut()) {
        v.sort_by(f64::total_cmp);
        let median = v[v.len() / 2];
        let mpx = shape.pixels() as f64 / 1e6;
        points.push((mpx, median));
        println!(
            "| {}x{} | {} | {median:.2} | {:.2} |",
            shape.width,
            shape.height,
            shape.pixels(),
            v[0]
        );
    }
    // One line does not fit: the cost of a pixel grows with the tensor (caches). The fixed
    // cost of a run is the intercept of the line through the small tensors (up to 64 kpx); a
    // pixel's cost at region sizes is the slope through the large ones (from 240 kpx).
    let (fixed, small_per_mpx) = line(&points[..4]);
    let (_, per_mpx) = line(&points[6..]);
    let worst = points[..4]
        .iter()
        .map(|p| (p.1 - (fixed + small_per_mpx * p.0)).abs() / p.1)
        .fold(0.0f64, f64::max);
    println!(
        "\nfixed {fixed:.2} ms a run ({small_per_mpx:.0} ms a megapixel on small tensors, worst fit error {:.0}%: {:.0} pixels cost as much as one more run); {per_mpx:.0} ms a megapixel from 240 kpx ({runs} runs a size)",
        worst * 100.0,
        fixed / small_per_mpx * 1e6,
    );
}

/// Least-squares line `y = a + b x` through `points` (megapixels, ms): `(a, b)`.
fn line(points: &[(f64, f64)]) -> (f64, f64) {
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let b = sxy / sxx;
    (my - b * mx, b)
}
