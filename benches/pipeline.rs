//! Criterion benchmarks of each stage and the whole pipeline on a real KITTI frame (000008).
//! Run: `cargo bench --bench pipeline` (after scripts/setup.sh). Skips when ../shared is absent.

use criterion::{criterion_group, criterion_main, Criterion};
use ryolo::api::{Mode, Options};
use ryolo::detect::yolox::YoloxConfig;
use ryolo::detect::TensorShape;
use ryolo::frame::{decode_image, KittiPaths, Limits};
use ryolo::pipeline::{Config, Pipeline};
use ryolo::roi::PlannedRegion;
use ryolo::segment::{self, ground, rings, Params};
use std::hint::black_box;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bench(c: &mut Criterion) {
    let kitti = root().join("../shared/data/kitti");
    if !kitti.exists() {
        eprintln!("SKIPPED: {} not found", kitti.display());
        return;
    }
    let paths = KittiPaths::new(&kitti, "000008").unwrap();
    let frame = paths.load(&Limits::default()).unwrap();
    let (w, h) = frame.image.dimensions();
    let pts = &frame.points.points;
    let p = Params::default();

    let mut g = c.benchmark_group("segment");
    g.bench_function("rings", |b| b.iter(|| rings::recover_rings(black_box(pts))));
    let r = rings::recover_rings(pts);
    g.bench_function("fov", |b| {
        b.iter(|| segment::fov::crop(black_box(pts), &r.ring, &frame.calib, w, h, &p))
    });
    g.bench_function("fov_with_rings", |b| {
        b.iter(|| segment::fov::crop_with_rings(black_box(pts), &frame.calib, w, h, &p))
    });
    // The view as the pipeline has it: sorted by ring and azimuth.
    let (mut view, n_rings) = segment::fov::crop_with_rings(pts, &frame.calib, w, h, &p);
    g.bench_function("ground", |b| {
        b.iter(|| ground::remove_ground(black_box(&mut view), &p))
    });
    ground::remove_ground(&mut view, &p);
    g.bench_function("clusters", |b| {
        b.iter(|| segment::cluster::cluster(black_box(&view), n_rings, &p))
    });
    g.bench_function("whole_segmentation", |b| {
        b.iter(|| segment::segment(black_box(pts), &frame.calib, w, h, &p))
    });
    g.finish();

    let png = std::fs::read(&paths.image).unwrap();
    let mut g = c.benchmark_group("decode");
    g.bench_function("png", |b| {
        b.iter(|| decode_image(black_box(&png), 16_000_000).unwrap())
    });
    // The same picture as a JPEG at quality 90, as a client that sends JPEG would.
    let jpeg = {
        let img = decode_image(&png, 16_000_000).unwrap();
        let mut out = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
            .encode_image(&img)
            .unwrap();
        out
    };
    eprintln!(
        "decode: png {} bytes, jpeg q90 {} bytes",
        png.len(),
        jpeg.len()
    );
    g.bench_function("jpeg_q90", |b| {
        b.iter(|| decode_image(black_box(&jpeg), 16_000_000).unwrap())
    });
    let bin = std::fs::read(&paths.velodyne).unwrap();
    g.bench_function("velodyne_bin", |b| {
        b.iter(|| ryolo::frame::PointCloud::from_kitti_bin(black_box(&bin), 1_000_000).unwrap())
    });
    g.finish();

    let mut g = c.benchmark_group("preprocess");
    let mut pre = ryolo::detect::preprocess::Preprocessor::default();
    let native = PlannedRegion::whole(w, h, 32).crop();
    g.bench_function("crop_native_1248x384", |b| {
        b.iter(|| pre.fill(&frame.image, &native))
    });
    let twice = PlannedRegion::new(600, 150, 1000, 250, 2.0, 32).crop();
    g.bench_function("crop_2x_400x100", |b| {
        b.iter(|| pre.fill(&frame.image, &twice))
    });
    let square = TensorShape {
        width: 416,
        height: 416,
    };
    let letterbox = PlannedRegion::letterbox(w, h, square).crop();
    g.bench_function("letterbox_416", |b| {
        b.iter(|| pre.fill(&frame.image, &letterbox))
    });
    g.finish();

    let model = YoloxConfig {
        model: std::env::var_os("RYOLO_MODEL")
            .map(PathBuf::from)
            .unwrap_or_else(|| root().join(".local/models/yolox_nano.onnx")),
        ort_lib: std::env::var_os("ORT_DYLIB_PATH")
            .map(PathBuf::from)
            .unwrap_or_else(|| root().join(".local/lib/libonnxruntime.so")),
        intra_threads: 1,
        arena: Default::default(),
    };
    let mut pipeline = match Pipeline::load(&model, Config::default()) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("SKIPPED pipeline benchmarks: {e}");
            return;
        }
    };
    let mut g = c.benchmark_group("pipeline");
    g.sample_size(20);
    for mode in Mode::ALL {
        let opts = Options {
            mode,
            ..Options::default()
        };
        g.bench_function(mode.as_str(), |b| {
            b.iter(|| pipeline.run(black_box(&frame), &opts).unwrap())
        });
    }
    // What LiDAR verification costs: the detector's floor at 0.05 brings more candidates to
    // NMS and fusion.
    let mut unverified = Config::default();
    unverified.fuse.verify = false;
    let mut plain = Pipeline::load(&model, unverified).unwrap();
    let opts = Options::default();
    g.bench_function("ryolo_unverified", |b| {
        b.iter(|| plain.run(black_box(&frame), &opts).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
