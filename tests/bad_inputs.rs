//! The bad-input matrix: distinct malformed requests against the real server, over HTTP (and
//! gRPC for the protobuf path), each answered with its documented status and a message that
//! names the problem; a good request is answered correctly right after. None may panic the
//! server, hang, or get a 5xx.

mod common;
#[path = "common/server.rs"]
mod srv;

use base64::Engine;
use reqwest::multipart::{Form, Part};
use ryolo::proto::ryolo_client::RyoloClient;
use ryolo::proto::{DetectRequest, Options as PbOptions};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

struct Parts {
    points: Vec<u8>,
    image: Vec<u8>,
    calib: String,
}

fn form(p: &Parts) -> Form {
    Form::new()
        .part("points", Part::bytes(p.points.clone()))
        .part("image", Part::bytes(p.image.clone()))
        .part("calib", Part::text(p.calib.clone()))
}

fn with_points(p: &Parts, points: Vec<u8>) -> Form {
    form(&Parts {
        points,
        image: p.image.clone(),
        calib: p.calib.clone(),
    })
}

fn with_image(p: &Parts, image: Vec<u8>) -> Form {
    form(&Parts {
        points: p.points.clone(),
        image,
        calib: p.calib.clone(),
    })
}

fn with_calib(p: &Parts, calib: String) -> Form {
    form(&Parts {
        points: p.points.clone(),
        image: p.image.clone(),
        calib,
    })
}

fn with_options(p: &Parts, options: &str) -> Form {
    form(p).part("options", Part::text(options.to_string()))
}

/// The calibration text with the line `key:` replaced (or removed when `line` is empty).
fn calib_line(calib: &str, key: &str, line: &str) -> String {
    calib
        .lines()
        .map(|l| {
            if l.starts_with(&format!("{key}:")) {
                line.to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn set_f32(points: &[u8], index: usize, value: f32) -> Vec<u8> {
    let mut v = points.to_vec();
    v[index * 4..index * 4 + 4].copy_from_slice(&value.to_le_bytes());
    v
}

/// CRC-32 (PNG's, the zlib polynomial), bitwise: a test needs a few bytes of it.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A PNG of `w x h` whose header claims `cw x ch`, with a valid IHDR checksum (a decoder
/// believes it, as it would a crafted decompression bomb).
fn png_claiming(w: u32, h: u32, cw: u32, ch: u32) -> Vec<u8> {
    let img = image::RgbImage::new(w, h);
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
        .unwrap();
    out[16..20].copy_from_slice(&cw.to_be_bytes());
    out[20..24].copy_from_slice(&ch.to_be_bytes());
    // IHDR: length at 8, type+data at 12..29, CRC at 29..33.
    let crc = crc32(&out[12..29]);
    out[29..33].copy_from_slice(&crc.to_be_bytes());
    out
}

/// A raw HTTP/1.1 request on a fresh connection: for what reqwest will not send (a body
/// claimed far larger than sent). Returns the status code and the body read.
async fn raw(addr: &str, head: &str, body: &[u8]) -> (u16, String) {
    let mut s = tokio::net::TcpStream::connect(addr.trim_start_matches("http://"))
        .await
        .unwrap();
    s.write_all(head.as_bytes()).await.unwrap();
    let _ = s.write_all(body).await;
    let mut buf = Vec::new();
    let _ = tokio::time::timeout(std::time::Duration::from_secs(10), s.read_to_end(&mut buf))
        .await
        .expect("the server answers and closes, without hanging");
    let text = String::from_utf8_lossy(&buf).into_owned();
    let status = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (status, text)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bad_request_gets_its_status_and_a_named_problem() {
    let Some(a) = common::assets() else { return };
    // Room for a 10-million-point scan (160 MB), so the point limit, not the body limit,
    // refuses it.
    let mut cfg = srv::config(&a, 1, 4, 200 << 20);
    cfg.pipeline.limits.max_points = 1_000_000;
    let server = srv::start_with(cfg).await;
    let url = format!("{}/v1/detect", server.http);
    let c = reqwest::Client::new();
    let (points, image, calib) = a.bytes("000008");
    let p = Parts {
        points,
        image,
        calib,
    };
    let b64 = |v: &[u8]| base64::engine::general_purpose::STANDARD.encode(v);
    let json = |points: &str, image: &str, calib: serde_json::Value| serde_json::json!({"points": points, "image": image, "calib": calib});
    let good_json = json(&b64(&p.points), &b64(&p.image), p.calib.clone().into());
    let post = || c.post(&url);
    let ten_million = vec![0u8; 10_000_000 * 16];
    let mut gif = b"GIF89a".to_vec();
    gif.extend_from_slice(&[1, 0, 1, 0, 0, 0, 0, 0x3b]);

    let cases: Vec<(&str, reqwest::RequestBuilder, u16, &str)> = vec![
        // Point clouds.
        ("truncated scan", post().multipart(with_points(&p, p.points[..p.points.len() - 5].to_vec())), 400, "points: "),
        ("misaligned scan (15 bytes)", post().multipart(with_points(&p, vec![0; 15])), 400, "not a multiple of 16"),
        ("NaN coordinate", post().multipart(with_points(&p, set_f32(&p.points, 4 * 1000, f32::NAN))), 400, "point 1000 has a non-finite x"),
        ("infinite reflectance", post().multipart(with_points(&p, set_f32(&p.points, 4 * 7 + 3, f32::INFINITY))), 400, "non-finite reflectance"),
        ("0 points", post().multipart(with_points(&p, Vec::new())), 400, "points: empty point cloud"),
        ("10 million points", post().multipart(with_points(&p, ten_million.clone())), 413, "points: 10000000 points exceeds the limit of 1000000"),
        // Calibrations.
        ("calib without P2", post().multipart(with_calib(&p, calib_line(&p.calib, "P2", ""))), 400, "P2"),
        ("calib without Tr_velo_to_cam", post().multipart(with_calib(&p, calib_line(&p.calib, "Tr_velo_to_cam", ""))), 400, "Tr_velo_to_cam"),
        ("calib with a word for a number", post().multipart(with_calib(&p, calib_line(&p.calib, "R0_rect", "R0_rect: 1 0 0 0 one 0 0 0 1"))), 400, "R0_rect"),
        ("calib with 11 numbers in P2", post().multipart(with_calib(&p, calib_line(&p.calib, "P2", "P2: 1 2 3 4 5 6 7 8 9 10 11"))), 400, "P2"),
        ("singular R0_rect", post().multipart(with_calib(&p, calib_line(&p.calib, "R0_rect", "R0_rect: 0 0 0 0 0 0 0 0 0"))), 400, "calib.R0_rect: not a rotation"),
        ("calib not UTF-8", post().multipart(form(&p).part("calib", Part::bytes(vec![0xff, 0xfe, 0x00]))), 400, "calib"),
        ("calib naming no KITTI form", post().multipart(with_calib(&p, "calib_time: 09-Jan-2012 13:57:47\nK_00: 1 0 0 0 1 0 0 0 1\n".into())), 400, "calib: names none of the KITTI calibration forms"),
        ("raw calib_cam_to_cam without calib_velo", post().multipart(with_calib(&p, p.calib.replace("P2:", "P_rect_02:").replace("R0_rect:", "R_rect_00:").replace("Tr_velo_to_cam:", "Tr_velo_to_cam_off:"))), 400, "calib.R: missing key R for the KITTI Raw form"),
        ("calib for another camera", post().multipart(with_calib(&p, p.calib.replace("6.095593000000e+02", "5.095593000000e+03"))), 422, "do not match"),
        // Images.
        ("image that is not an image", post().multipart(with_image(&p, b"%PDF-1.4 not an image".to_vec())), 400, "not a PNG or JPEG"),
        ("zero-byte image", post().multipart(with_image(&p, Vec::new())), 400, "image: empty image"),
        ("zero-size PNG", post().multipart(with_image(&p, png_claiming(1, 1, 0, 0))), 400, "image: "),
        ("PNG header claiming 100k x 100k", post().multipart(with_image(&p, png_claiming(1, 1, 100_000, 100_000))), 413, "image: 100000x100000"),
        ("GIF", post().multipart(with_image(&p, gif.clone())), 400, "unsupported format Gif"),
        ("truncated PNG", post().multipart(with_image(&p, p.image[..p.image.len() / 2].to_vec())), 400, "image: "),
        // Request shape.
        ("text/plain body", post().header("content-type", "text/plain").body("hello"), 415, "content type"),
        ("no content type", post().body("hello"), 415, "content type"),
        ("missing image part", post().multipart(Form::new().part("points", Part::bytes(p.points.clone())).part("calib", Part::text(p.calib.clone()))), 400, "image: missing part"),
        ("missing points part", post().multipart(Form::new().part("image", Part::bytes(p.image.clone())).part("calib", Part::text(p.calib.clone()))), 400, "points: missing part"),
        ("duplicated points part", post().multipart(form(&p).part("points", Part::bytes(p.points.clone()))), 400, "points: duplicated part"),
        ("unknown part", post().multipart(form(&p).part("lidar2", Part::text("x"))), 400, "lidar2: unknown part"),
        ("broken multipart", post().header("content-type", "multipart/form-data; boundary=XYZ").body("--XYZ\r\nContent-Disposition: form-data; name=\"points\"\r\n\r\nabc"), 400, "multipart"),
        ("bad JSON", post().header("content-type", "application/json").body("{\"points\": "), 400, "body: invalid JSON"),
        ("JSON without image", post().json(&serde_json::json!({"points": "", "calib": ""})), 400, "missing field `image`"),
        ("JSON with bad base64", post().json(&json(&b64(&p.points), "@@not base64@@", p.calib.clone().into())), 400, "image: invalid base64"),
        ("JSON calib matrix of 5 numbers", post().json(&json(&b64(&p.points), &b64(&p.image), serde_json::json!({"P2": [1, 2, 3, 4, 5], "R0_rect": [1, 0, 0, 0, 1, 0, 0, 0, 1], "Tr_velo_to_cam": vec![0; 12]}))), 400, "calib.P2: expected 12 numbers"),
        ("JSON with an unknown field", post().json(&{ let mut j = good_json.clone(); j["colour"] = 1.into(); j }), 400, "unknown field `colour`"),
        // Options.
        ("unknown option", post().multipart(with_options(&p, "{\"turbo\": true}")), 400, "unknown field `turbo`"),
        ("options not JSON", post().multipart(with_options(&p, "mode=fast")), 400, "options: invalid options JSON"),
        ("unknown mode", post().multipart(with_options(&p, "{\"mode\": \"fast\"}")), 400, "options"),
        ("score threshold 5", post().multipart(with_options(&p, "{\"score_threshold\": 5}")), 400, "options.score_threshold: must be a number in 0..1, got 5"),
        ("negative NMS threshold", post().multipart(with_options(&p, "{\"nms_threshold\": -0.5}")), 400, "options.nms_threshold"),
        ("1000 regions", post().multipart(with_options(&p, "{\"max_regions\": 1000}")), 400, "options.max_regions: must be 1..8"),
        ("options of the wrong type", post().multipart(with_options(&p, "{\"point_labels\": \"yes\"}")), 400, "options.point_labels: invalid options JSON"),
        // Headers and routes.
        ("timeout not a number", post().multipart(form(&p)).header("x-request-timeout-ms", "soon"), 400, "x-request-timeout-ms: not an integer"),
        ("timeout of 0 ms", post().multipart(form(&p)).header("x-request-timeout-ms", "0"), 400, "x-request-timeout-ms: 0"),
        ("unknown route", c.post(format!("{}/v1/detekt", server.http)).multipart(form(&p)), 404, "no such route"),
        ("GET on detect", c.get(&url), 405, ""),
    ];
    let n = cases.len();
    assert!(n >= 30, "{n} cases");
    let mut failures = Vec::new();
    for (name, req, status, needle) in cases {
        let r = req.send().await.unwrap_or_else(|e| panic!("{name}: {e}"));
        let got = r.status().as_u16();
        let body = r.text().await.unwrap_or_default();
        if got != status || !body.contains(needle) {
            failures.push(format!(
                "{name}: want {status} with {needle:?}, got {got} {body}"
            ));
        } else if status != 405 && status != 404 {
            // The documented error body: code, message, status.
            let v: serde_json::Value = serde_json::from_str(&body).unwrap();
            assert_eq!(v["error"]["status"], status, "{name}: {body}");
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {n} cases wrong:\n{}",
        failures.len(),
        failures.join("\n")
    );

    // A body claimed far beyond the limit is refused from its Content-Length, unread.
    let (status, text) = raw(
        &server.http,
        "POST /v1/detect HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: 999999999999\r\nconnection: close\r\n\r\n",
        b"{\"points\":",
    )
    .await;
    assert_eq!(status, 413, "{text}");

    // The protobuf path: the same checks, as gRPC statuses.
    let mut g = RyoloClient::connect(server.grpc.clone()).await.unwrap();
    let req = |points: Vec<u8>, calib: &str, mode: &str| DetectRequest {
        frame_id: "bad".into(),
        points,
        image: p.image.clone(),
        calib: calib.to_string(),
        calib_velo: String::new(),
        options: Some(PbOptions {
            mode: mode.into(),
            ..Default::default()
        }),
    };
    for (name, r, needle) in [
        (
            "gRPC empty points",
            req(Vec::new(), &p.calib, ""),
            "points: empty",
        ),
        (
            "gRPC bad mode",
            req(p.points.clone(), &p.calib, "fast"),
            "options.mode",
        ),
        (
            "gRPC calib without P2",
            req(p.points.clone(), &calib_line(&p.calib, "P2", ""), ""),
            "P2",
        ),
    ] {
        let e = g.detect(r).await.expect_err(name);
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{name}: {e:?}");
        assert!(e.message().contains(needle), "{name}: {}", e.message());
        assert_eq!(e.metadata().get("ryolo-status").unwrap(), "400", "{name}");
    }
    let big = req(ten_million, &p.calib, "");
    let e = g.detect(big).await.expect_err("10M points over gRPC");
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");

    // Right after all that, a good request is answered correctly.
    let r = c.post(&url).json(&good_json).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let body: ryolo::api::DetectResult = r.json().await.unwrap();
    let cars = body
        .objects
        .iter()
        .filter(|o| o.class_id == ryolo::api::Class::Car)
        .count();
    assert!(cars >= 5, "{cars} cars");
    server.stop().await;
}

/// Cost bounded by the request's size, not its content: a 16-megapixel image of one grey
/// colour at full native resolution with the lowest allowed score threshold (at threshold 0
/// this took minutes and gigabytes) is answered within seconds, its detector input scaled down
/// to `limits.max_detector_pixels` and its detections capped; a threshold below the limit is
/// refused naming it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_huge_flat_image_at_the_lowest_threshold_costs_bounded_work() {
    let Some(a) = common::assets() else { return };
    let server = srv::start_with(srv::config(&a, 1, 4, 64 << 20)).await;
    let url = format!("{}/v1/detect", server.http);
    let (points, _, calib) = a.bytes("000008");
    let grey = image::RgbImage::from_pixel(4000, 3999, image::Rgb([128, 128, 128]));
    let mut png = Vec::new();
    grey.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let form = |options: &str| {
        Form::new()
            .part("points", Part::bytes(points.clone()))
            .part("image", Part::bytes(png.clone()))
            .part("calib", Part::text(calib.clone()))
            .part("options", Part::text(options.to_string()))
    };
    let c = reqwest::Client::new();
    let limits = ryolo::frame::Limits::default();
    let t0 = std::time::Instant::now();
    let r = c
        .post(&url)
        .multipart(form(r#"{"mode":"full-native","score_threshold":0.01}"#))
        .send()
        .await
        .unwrap();
    let took = t0.elapsed();
    assert_eq!(r.status(), 200);
    let body: ryolo::api::DetectResult = r.json().await.unwrap();
    assert!(took < std::time::Duration::from_secs(20), "took {took:?}");
    let pixels = body.detector_pixels();
    assert!(
        pixels <= limits.max_detector_pixels,
        "{pixels} detector pixels"
    );
    assert_eq!(body.regions[0].box_2d.x2, 4000.0, "the whole image is seen");
    assert!(body.detections.len() <= limits.max_detections);

    let r = c
        .post(&url)
        .multipart(form(r#"{"mode":"full-native","score_threshold":0}"#))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let e: serde_json::Value = r.json().await.unwrap();
    assert_eq!(e["error"]["field"], "options.score_threshold", "{e}");
    assert!(
        e["error"]["message"]
            .as_str()
            .unwrap()
            .contains("limits.min_score_threshold"),
        "{e}"
    );
    server.stop().await;
}

/// Request bodies in flight are bounded across connections: two uploads that declared 3 MB
/// and stalled hold 6 of the 7 MiB budget, so a third frame (~2.9 MB) gets 503 with
/// Retry-After at once; when the stalled connections close, their bytes return and the frame
/// is answered.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn uploads_in_flight_are_bounded_across_connections() {
    let Some(a) = common::assets() else { return };
    let (server, stalled) = srv::start_with_budget_held(&a, &[b'-'; 1000]).await;
    let c = reqwest::Client::new();
    let url = format!("{}/v1/detect", server.http);
    let t0 = std::time::Instant::now();
    let r = c
        .post(&url)
        .multipart(srv::form(&a, "000008"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 503);
    assert_eq!(r.headers()["retry-after"], "1");
    let e: serde_json::Value = r.json().await.unwrap();
    assert_eq!(e["error"]["code"], "busy", "{e}");
    assert!(t0.elapsed() < std::time::Duration::from_secs(5));
    drop(stalled);
    let mut status = 0;
    for _ in 0..40 {
        let r = c
            .post(&url)
            .multipart(srv::form(&a, "000008"))
            .send()
            .await
            .unwrap();
        status = r.status().as_u16();
        if status == 200 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert_eq!(status, 200, "the stalled uploads' bytes came back");
    let m = srv::metrics_text(&server.http).await;
    assert!(m.contains("ryolo_rejections_total{reason=\"busy\"}"), "{m}");
    server.stop().await;
}
