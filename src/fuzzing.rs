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
    if let Ok(b) = RT.with(|rt| rt.block_on(http::bundle(req, 32 << 20))) {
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
            calib: r.calib,
        };
        admit(&input, &opts);
    }
}

/// A fuzz target's body.
pub type Target = fn(&[u8]);

/// The targets by name, for the corpus replay.
pub const TARGETS: [(&str, Target); 6] = [
    ("velodyne", velodyne),
    ("calib", calib),
    ("labels", labels),
    ("image", image),
    ("http_request", http_request),
    ("grpc_request", grpc_request),
];
