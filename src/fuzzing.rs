//! The bodies of the fuzz targets in `fuzz/`, here so that `tests/fuzz_regressions.rs` replays
//! the committed corpus (and every crash found) through the very same code on every test run.
//! Each takes arbitrary bytes, must not panic, and asserts what must hold of what it accepts.
//! Not a stable API.

use crate::frame::{decode_image, parse_labels, Calib, Limits, PointCloud};
use crate::server::{grpc, http, pool};

/// KITTI velodyne `.bin`.
pub fn velodyne(data: &[u8]) {
    if let Ok(c) = PointCloud::from_kitti_bin(data, 1 << 16) {
        assert_eq!(c.len(), data.len() / 16);
        assert!(c.points.iter().flatten().all(|v| v.is_finite()));
    }
}

/// KITTI calib text; what parses must print and parse again.
pub fn calib(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(c) = Calib::parse(text) {
        let _ = c.check_image_size(1242, 375);
        let _ = c.velo_to_cam([1.0, 2.0, 3.0]);
        Calib::parse(&c.to_kitti_text()).expect("a parsed calibration prints parseable text");
    }
}

/// KITTI `label_2` text; a parsed line printed again parses.
pub fn labels(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(labels) = parse_labels(text) {
        for l in labels {
            let _ = l.contains_cam([0.0, 0.0, 10.0], 0.1);
            parse_labels(&l.to_line()).expect("a parsed label prints a parseable line");
        }
    }
}

/// PNG/JPEG under a 1-megapixel limit (libFuzzer's -rss_limit_mb catches a decoder that
/// allocates past it).
pub fn image(data: &[u8]) {
    if let Ok(img) = decode_image(data, 1 << 20) {
        assert!(img.width() as u64 * img.height() as u64 <= 1 << 20);
    }
}

/// The server's own admission checks, as a request meets them.
fn admit(input: &pool::FrameInput, opts: &crate::api::Options) {
    let _ = pool::admit(input, opts, &Limits::default());
}

const CONTENT_TYPES: [&str; 4] = [
    "multipart/form-data; boundary=X",
    "application/json",
    "multipart/form-data; boundary=\"a b\"",
    "text/plain",
];

/// An HTTP body: the first byte picks the content type, the rest is the body; through the
/// multipart/JSON decoding and the admission checks.
pub fn http_request(data: &[u8]) {
    let Some((&k, body)) = data.split_first() else {
        return;
    };
    thread_local! {
        static RT: tokio::runtime::Runtime = tokio::runtime::Builder::new_current_thread()
            .build()
            .expect("runtime");
    }
    let req = axum::http::Request::builder()
        .method("POST")
        .uri("/v1/detect")
        .header(
            "content-type",
            CONTENT_TYPES[k as usize % CONTENT_TYPES.len()],
        )
        .body(axum::body::Body::from(body.to_vec()))
        .expect("request");
    if let Ok(b) = RT.with(|rt| rt.block_on(http::bundle(req, 32 << 20, 10_000))) {
        admit(&b.input, &b.opts);
    }
}

/// A protobuf `DetectRequest` off the wire: prost, the option conversion, admission.
pub fn grpc_request(data: &[u8]) {
    let Ok(r) = <crate::proto::DetectRequest as prost::Message>::decode(data) else {
        return;
    };
    if let Ok(opts) = grpc::options(r.options) {
        let input = pool::FrameInput {
            points: r.points.into(),
            image: r.image.into(),
            calib: crate::frame::join_calib(r.calib, Some(r.calib_velo)),
        };
        admit(&input, &opts);
    }
}

/// A detector that returns boxes made of the fuzz input: arbitrary places, sizes, scores and
/// classes, in the coordinates of whatever tensor it is given.
struct StubDetector {
    boxes: Vec<[u8; 6]>,
}

impl crate::detect::Detector for StubDetector {
    fn name(&self) -> &str {
        "stub"
    }
    fn sha256(&self) -> &str {
        "0000000000000000000000000000000000000000000000000000000000000000"
    }
    fn infer(
        &mut self,
        chw: &[f32],
        shape: crate::detect::TensorShape,
        score_threshold: f32,
    ) -> crate::Result<Vec<crate::detect::RawDetection>> {
        assert_eq!(
            chw.len(),
            3 * shape.pixels(),
            "the tensor matches its shape"
        );
        let (w, h) = (shape.width as f32, shape.height as f32);
        let at = |v: u8, side: f32| v as f32 / 255.0 * side * 1.2 - side * 0.1;
        Ok(self
            .boxes
            .iter()
            .map(|b| {
                let (x, y) = (at(b[0], w), at(b[1], h));
                crate::detect::RawDetection {
                    bbox: crate::api::Box2::new(x, y, x + at(b[2], w), y + at(b[3], h)),
                    score: b[4] as f32 / 255.0,
                    coco: crate::api::CocoClass(b[5] % 80),
                }
            })
            .filter(|d| d.score >= score_threshold)
            .collect())
    }
}

/// The whole pipeline past the parsers: an arbitrary finite point cloud, image size, camera
/// placement, mode and detector output through segmentation, region planning, the detector
/// stage and fusion. Byte 0..2: image size; 2: mode and gating; 3: focal length; 4: number of
/// stub boxes (6 bytes each, next); the rest: points (16 bytes each, non-finite ones dropped).
pub fn pipeline(data: &[u8]) {
    let _ = run_pipeline(data);
}

/// The fuzz input as a frame, the stub detector's boxes and the run's options (`None`: too
/// short, or no finite point).
fn fuzz_frame(data: &[u8]) -> Option<(crate::frame::Frame, Vec<[u8; 6]>, crate::api::Options)> {
    use crate::api::{Mode, Options};
    if data.len() < 5 {
        return None;
    }
    let (width, height) = (64 + data[0] as u32 * 8, 32 + data[1] as u32 * 4);
    let n_boxes = (data[4] as usize % 32).min((data.len() - 5) / 6);
    let boxes: Vec<[u8; 6]> = data[5..5 + 6 * n_boxes]
        .chunks_exact(6)
        .map(|c| c.try_into().unwrap())
        .collect();
    let points: Vec<[f32; 4]> = data[5 + 6 * n_boxes..]
        .chunks_exact(16)
        .map(|c| {
            std::array::from_fn(|k| f32::from_le_bytes(c[4 * k..4 * k + 4].try_into().unwrap()))
        })
        .filter(|p: &[f32; 4]| p.iter().all(|v| v.is_finite() && v.abs() < 1e6))
        .collect();
    if points.is_empty() {
        return None;
    }
    let frame = crate::frame::Frame {
        points: PointCloud::from_points(points),
        image: image::RgbImage::new(width, height),
        calib: forward_camera(100.0 + data[3] as f64 * 8.0, width, height),
    };
    let opts = Options {
        mode: Mode::ALL[data[2] as usize % 3],
        gate: Some(data[2] & 4 != 0),
        point_labels: true,
        ..Options::default()
    };
    Some((frame, boxes, opts))
}

/// A camera looking along +x from the LiDAR, principal point at the image centre.
fn forward_camera(focal: f64, width: u32, height: u32) -> Calib {
    let (cx, cy) = (width as f64 / 2.0, height as f64 / 2.0);
    #[rustfmt::skip]
    let p2 = nalgebra::Matrix3x4::new(
        focal, 0.0, cx, 0.0,
        0.0, focal, cy, 0.0,
        0.0, 0.0, 1.0, 0.0,
    );
    #[rustfmt::skip]
    let tr = nalgebra::Matrix3x4::new(
        0.0, -1.0, 0.0, 0.0,
        0.0, 0.0, -1.0, 0.0,
        1.0, 0.0, 0.0, 0.0,
    );
    Calib::from_matrices(p2, nalgebra::Matrix3::identity(), tr).expect("a camera")
}

/// `pipeline`, returning the result of the inputs that make a frame.
pub fn run_pipeline(data: &[u8]) -> Option<crate::api::DetectResult> {
    use crate::pipeline::{Config, Pipeline};
    let (frame, boxes, opts) = fuzz_frame(data)?;
    let config = Config::default();
    let limits = config.limits;
    let mut p = Pipeline::new(Box::new(StubDetector { boxes }), config);
    let out = p.run(&frame, &opts).expect("a valid frame runs");
    assert_eq!(out.labels.len(), frame.points.len(), "a label per point");
    check_bounded(&out.result, &limits, frame.points.len(), &frame.image);
    Some(out.result)
}

/// What holds of every result: a label per point, the limits kept, regions inside the image,
/// finite 3D boxes, every cluster reported.
fn check_bounded(
    r: &crate::api::DetectResult,
    limits: &crate::frame::Limits,
    n_points: usize,
    image: &image::RgbImage,
) {
    use crate::api::Class;
    assert_eq!(r.point_labels.as_ref().map(Vec::len), Some(n_points));
    assert!(r.segmentation.clusters_kept as usize <= limits.max_clusters);
    assert!(r.detections.len() <= limits.max_detections);
    let pixels = r.detector_pixels();
    assert!(
        pixels <= limits.max_detector_pixels,
        "{pixels} detector pixels"
    );
    let (width, height) = (image.width() as f32, image.height() as f32);
    for g in &r.regions {
        let b = g.box_2d;
        assert!(b.x1 >= 0.0 && b.y1 >= 0.0 && b.x2 <= width && b.y2 <= height);
    }
    // Every cluster is reported, in an object or as an obstacle; objects cite real clusters.
    let mut covered = vec![false; r.rois.len()];
    for o in &r.objects {
        for &c in &o.clusters {
            covered[c as usize] = true;
        }
        assert!(o.class_id.is_object() || o.class_id == Class::Obstacle);
        if let Some(b) = &o.box_3d {
            assert!(b.size.iter().chain(&b.center).all(|v| v.is_finite()));
        }
    }
    assert!(covered.iter().all(|c| *c), "a cluster was dropped");
}

/// A fuzz target's body.
pub type Target = fn(&[u8]);

/// The targets by name, for the corpus replay.
pub const TARGETS: [(&str, Target); 7] = [
    ("velodyne", velodyne),
    ("calib", calib),
    ("labels", labels),
    ("image", image),
    ("http_request", http_request),
    ("grpc_request", grpc_request),
    ("pipeline", pipeline),
];
