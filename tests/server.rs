//! The real server on loopback ports, talked to with a real HTTP client and a real gRPC client.

mod common;
#[path = "common/server.rs"]
mod srv;

use ryolo::proto::ryolo_client::RyoloClient;
use ryolo::proto::{DetectRequest, Options as PbOptions};
use std::time::Duration;

use srv::{form, start};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn http_detects_and_refuses_bad_input() {
    let Some(a) = common::assets() else { return };
    let srv = start(&a, 1, 8, 4 << 20).await;
    let c = reqwest::Client::new();
    let url = format!("{}/v1/detect", srv.http);

    let r = c
        .post(&url)
        .multipart(form(&a, "000008"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert!(r
        .headers()
        .get("server-timing")
        .unwrap()
        .to_str()
        .unwrap()
        .contains("detection;dur="));
    assert_eq!(
        r.headers().get("x-request-id").unwrap().len(),
        36,
        "a UUID request id"
    );
    let body: ryolo::api::DetectResult = r.json().await.unwrap();
    let cars = body
        .objects
        .iter()
        .filter(|o| o.class_id == ryolo::api::Class::Car)
        .count();
    assert!(cars >= 5, "{cars} cars");

    // JSON with base64 parts and calibration as matrices gives the same objects.
    let (p, i, calib_text) = a.bytes("000008");
    let cal = ryolo::frame::Calib::parse(&calib_text).unwrap();
    let flat = |m: &[f64], rows: usize, cols: usize| -> Vec<f64> {
        (0..rows)
            .flat_map(|r| (0..cols).map(move |c| m[c * rows + r]))
            .collect()
    };
    use base64::Engine;
    let b64 = |v: &[u8]| base64::engine::general_purpose::STANDARD.encode(v);
    let json = serde_json::json!({
        "points": b64(&p), "image": b64(&i),
        "calib": {"P2": flat(cal.p2.as_slice(), 3, 4), "R0_rect": flat(cal.r0_rect.as_slice(), 3, 3), "Tr_velo_to_cam": flat(cal.tr_velo_to_cam.as_slice(), 3, 4)},
        "options": {"mode": "ryolo", "point_labels": true}
    });
    let r = c.post(&url).json(&json).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let body2: ryolo::api::DetectResult = r.json().await.unwrap();
    assert_eq!(body2.objects.len(), body.objects.len());
    assert_eq!(body2.point_labels.as_ref().unwrap().len(), p.len() / 16);

    // Bad inputs: each its status and a message naming the field.
    let cases: Vec<(reqwest::RequestBuilder, u16, &str)> = vec![
        (
            c.post(&url).body("x").header("content-type", "text/plain"),
            415,
            "content type",
        ),
        (
            c.post(&url).multipart(
                reqwest::multipart::Form::new()
                    .part("points", reqwest::multipart::Part::bytes(p.clone())),
            ),
            400,
            "calib: missing part",
        ),
        (
            c.post(&url)
                .multipart(form(&a, "000008").part("calib", reqwest::multipart::Part::text("x"))),
            400,
            "calib: duplicated part",
        ),
        (
            c.post(&url)
                .multipart(form(&a, "000008").part("extra", reqwest::multipart::Part::text("x"))),
            400,
            "extra: unknown part",
        ),
        (
            c.post(&url).multipart(form(&a, "000008").part(
                "options",
                reqwest::multipart::Part::text("{\"mode\":\"fast\"}"),
            )),
            400,
            "options",
        ),
        (
            c.post(&url).multipart(
                form(&a, "000008")
                    .part("options", reqwest::multipart::Part::text("{\"colour\":1}")),
            ),
            400,
            "unknown field",
        ),
        (
            c.post(&url).multipart(form(&a, "000008").part(
                "options",
                reqwest::multipart::Part::text("{\"score_threshold\":5}"),
            )),
            400,
            "options.score_threshold",
        ),
        (
            c.post(&url)
                .json(&serde_json::json!({"points": "!!", "image": "", "calib": ""})),
            400,
            "points: invalid base64",
        ),
        (
            c.post(&url)
                .header("content-type", "application/json")
                .body("{"),
            400,
            "invalid JSON",
        ),
        (
            c.post(&url)
                .multipart(form(&a, "000008"))
                .header("x-request-timeout-ms", "0"),
            400,
            "x-request-timeout-ms: 0",
        ),
        (
            c.post(&url).multipart(
                reqwest::multipart::Form::new()
                    .part(
                        "points",
                        reqwest::multipart::Part::bytes(p[..p.len() - 5].to_vec()),
                    )
                    .part("image", reqwest::multipart::Part::bytes(i.clone()))
                    .part("calib", reqwest::multipart::Part::text(calib_text.clone())),
            ),
            400,
            "points: ",
        ),
        (
            c.post(&url).multipart(
                reqwest::multipart::Form::new()
                    .part("points", reqwest::multipart::Part::bytes(p.clone()))
                    .part(
                        "image",
                        reqwest::multipart::Part::bytes(b"not an image".to_vec()),
                    )
                    .part("calib", reqwest::multipart::Part::text(calib_text.clone())),
            ),
            400,
            "image: ",
        ),
        (
            c.post(&url).multipart(
                reqwest::multipart::Form::new()
                    .part("points", reqwest::multipart::Part::bytes(p.clone()))
                    .part("image", reqwest::multipart::Part::bytes(i.clone()))
                    .part(
                        "calib",
                        reqwest::multipart::Part::text(
                            calib_text.replace("6.095593000000e+02", "5.095593000000e+03"),
                        ),
                    ),
            ),
            422,
            "calib.P2",
        ),
        // Just over the 4 MiB limit, so the unread rest fits the socket buffers and the
        // client reads the 413 (a far larger body meets a closed connection mid-write); its
        // own client, as the server closes that connection.
        (
            reqwest::Client::new()
                .post(&url)
                .multipart(reqwest::multipart::Form::new().part(
                    "points",
                    reqwest::multipart::Part::bytes(vec![0u8; (4 << 20) + 1000]),
                )),
            413,
            "",
        ),
    ];
    let n_bad = cases.len();
    for (req, status, needle) in cases {
        let r = req.send().await.unwrap();
        let got = r.status().as_u16();
        let text = r.text().await.unwrap();
        assert_eq!(got, status, "{needle}: {text}");
        assert!(text.contains(needle), "expected {needle:?} in {text}");
    }
    // The annotated picture: a PNG of the image with the bird's-eye view below it.
    let r = c
        .post(format!("{}/v1/render", srv.http))
        .multipart(form(&a, "000008"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "image/png");
    let png = r.bytes().await.unwrap();
    let img = image::load_from_memory(&png).unwrap();
    assert_eq!(img.width(), 1242);
    assert!(img.height() > 375);

    // The client SDK: typed result, and the server's error body as a typed error.
    let sdk = ryolo::client::HttpClient::new(&srv.http);
    let frame = ryolo::client::FrameBytes {
        points: &p,
        image: &i,
        calib: &calib_text,
    };
    let typed = sdk.detect(&frame, &Default::default()).await.unwrap();
    assert_eq!(typed.objects.len(), body.objects.len());
    let bad = ryolo::client::FrameBytes {
        points: &p[..7],
        image: &i,
        calib: &calib_text,
    };
    match sdk.detect(&bad, &Default::default()).await {
        Err(ryolo::client::ClientError::Server {
            status: 400,
            message,
            ..
        }) => assert!(message.starts_with("points:"), "{message}"),
        other => panic!("{:?}", other.map(|r| r.objects.len())),
    }
    // 404 for unknown routes; the server still answers a good request afterwards.
    assert_eq!(
        c.get(format!("{}/v2/nothing", srv.http))
            .send()
            .await
            .unwrap()
            .status(),
        404
    );
    let r = c
        .post(&url)
        .multipart(form(&a, "000001"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);

    // Metrics parse and count what was sent.
    let m = srv::metrics_text(&srv.http).await;
    let count = |status: &str| -> u64 {
        m.lines()
            .filter(|l| {
                l.starts_with("ryolo_requests_total{")
                    && l.contains("route=\"/v1/detect\"")
                    && l.contains(&format!("status=\"{status}\""))
            })
            .map(|l| l.rsplit(' ').next().unwrap().parse::<u64>().unwrap())
            .sum()
    };
    // 200s: two at the start, the SDK's, the one after the bad inputs. 4xx/504 here: the bad
    // inputs except the 413 (counted under its own status), plus the SDK's bad frame.
    assert_eq!(count("200"), 4);
    assert_eq!(
        count("400") + count("415") + count("422") + count("504"),
        n_bad as u64
    );
    assert_eq!(count("413"), 1);
    assert!(m.contains("ryolo_stage_duration_seconds_bucket{stage=\"inference\""));
    assert!(m.contains("ryolo_workers 1"));
    // Prometheus' own linter, where installed (Debian's `prometheus` package).
    if let Ok(mut child) = std::process::Command::new("promtool")
        .args(["check", "metrics"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
    {
        use std::io::Write;
        child.stdin.take().unwrap().write_all(m.as_bytes()).unwrap();
        let out = child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "promtool: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    } else {
        eprintln!("promtool not installed: metrics lint skipped");
    }
    // The Grafana dashboard and the alerts only use metrics and labels this server exports.
    for f in [
        "deploy/grafana/dashboards/ryolo.json",
        "deploy/prometheus/alerts.yml",
    ] {
        let text =
            std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(f))
                .unwrap();
        let mut names = 0;
        for (i, _) in text.match_indices("ryolo_") {
            let name: String = text[i..]
                .chars()
                .take_while(|c| c.is_ascii_lowercase() || *c == '_')
                .collect();
            let family = ["_bucket", "_sum", "_count"]
                .iter()
                .find_map(|s| name.strip_suffix(s))
                .unwrap_or(&name);
            assert!(
                m.contains(&format!("# TYPE {family} ")),
                "{f} uses {name}, not exported"
            );
            names += 1;
        }
        assert!(names >= 4, "{f}: {names} metrics");
        for (i, _) in text.match_indices(['{', '(']) {
            // Label names in selectors and `by (...)`.
            let rest = &text[i + 1..];
            let label: String = rest
                .chars()
                .take_while(|c| c.is_ascii_lowercase() || *c == '_')
                .collect();
            let after = &rest[label.len()..];
            if ["=~", "=\"", "=\\\""]
                .iter()
                .any(|op| after.starts_with(op))
            {
                assert!(
                    m.contains(&format!("{label}=\"")),
                    "{f} selects on label {label}, not exported"
                );
            }
        }
    }
    // Info and OpenAPI.
    let info = srv::info_json(&srv.http).await;
    assert_eq!(info["limits"]["workers"], 1);
    // Every bound on a request's work is published.
    for (k, v) in [
        ("min_score_threshold", serde_json::json!(0.01)),
        ("max_detector_pixels", 2_000_000.into()),
        ("max_candidates", 1000.into()),
        ("max_detections", 300.into()),
        ("max_clusters", 2000.into()),
        ("max_rois", 256.into()),
        ("max_points", 1_000_000.into()),
        ("max_connections", 512.into()),
        ("header_read_timeout_ms", 10_000.into()),
        ("body_read_timeout_ms", 10_000.into()),
    ] {
        let got = &info["limits"][k];
        assert!(
            (got.as_f64().unwrap() - v.as_f64().unwrap()).abs() < 1e-6,
            "{k}: {got}"
        );
    }
    // Published as written, not widened from f32.
    assert_eq!(
        info["limits"]["min_score_threshold"],
        serde_json::json!(0.01)
    );
    let oa: serde_json::Value = c
        .get(format!("{}/openapi.json", srv.http))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(oa["paths"]["/v1/detect"]["post"].is_object());
    // Every field a real result carries is documented, and every documented field is there.
    let result: serde_json::Value = c
        .post(format!("{}/v1/detect", srv.http))
        .multipart(form(&a, "000008").text("options", r#"{"point_labels":true}"#))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let schema = &oa["components"]["schemas"]["DetectResult"];
    let checked = fields_match(&oa, schema, &result, "DetectResult");
    assert!(checked > 20, "{checked} objects checked");
    srv.stop().await;
}

/// Walks `value` with its OpenAPI `schema` (following `$ref`s): wherever the schema lists
/// `properties`, the value's keys are exactly those. Returns how many objects it compared.
fn fields_match(
    doc: &serde_json::Value,
    schema: &serde_json::Value,
    value: &serde_json::Value,
    at: &str,
) -> usize {
    let schema = match schema["$ref"].as_str() {
        Some(r) => r
            .trim_start_matches('#')
            .split('/')
            .skip(1)
            .fold(doc, |v, k| &v[k]),
        None => schema,
    };
    let mut checked = 0;
    if let (Some(props), Some(obj)) = (schema["properties"].as_object(), value.as_object()) {
        let documented: std::collections::BTreeSet<&String> = props.keys().collect();
        let sent: std::collections::BTreeSet<&String> = obj.keys().collect();
        assert_eq!(documented, sent, "{at}: openapi.json against a real result");
        checked += 1;
        for (k, v) in obj {
            checked += fields_match(doc, &props[k], v, &format!("{at}.{k}"));
        }
    }
    if let (Some(items), Some(arr)) = (schema.get("items"), value.as_array()) {
        for (i, v) in arr.iter().enumerate() {
            checked += fields_match(doc, items, v, &format!("{at}[{i}]"));
        }
    }
    checked
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn overload_gets_fast_429s_and_shutdown_drains() {
    let Some(a) = common::assets() else { return };
    let srv = start(&a, 1, 1, 32 << 20).await;
    let c = reqwest::Client::new();
    let url = format!("{}/v1/detect", srv.http);
    let mut tasks = Vec::new();
    for _ in 0..6 {
        let (c, url, f) = (c.clone(), url.clone(), form(&a, "000008"));
        tasks.push(tokio::spawn(async move {
            let r = c.post(url).multipart(f).send().await.unwrap();
            (
                r.status().as_u16(),
                r.headers()
                    .get("retry-after")
                    .map(|v| v.to_str().unwrap().to_string()),
            )
        }));
    }
    let mut ok = 0;
    let mut refused = 0;
    for t in tasks {
        match t.await.unwrap() {
            (200, _) => ok += 1,
            (429, Some(ra)) => {
                assert_eq!(ra, "1");
                refused += 1
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    assert!(ok >= 1 && refused >= 1, "ok {ok}, refused {refused}");
    let m = srv::metrics_text(&srv.http).await;
    assert!(
        m.contains(&format!(
            "ryolo_rejections_total{{reason=\"overloaded\"}} {refused}"
        )),
        "{m}"
    );

    // Shutdown while a request is in flight: it is answered, then the server stops.
    let (c2, url2, f) = (c.clone(), url.clone(), form(&a, "000008"));
    let inflight = tokio::spawn(async move {
        c2.post(url2)
            .multipart(f)
            .send()
            .await
            .unwrap()
            .status()
            .as_u16()
    });
    // Wait until the server has the job (queued or running), then stop it.
    let metrics_url = format!("{}/metrics", srv.http);
    for _ in 0..400 {
        let m = c
            .get(&metrics_url)
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        if m.contains("ryolo_jobs_in_flight 1") || m.contains("ryolo_queue_depth 1") {
            break;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    srv.stop().await;
    assert_eq!(inflight.await.unwrap(), 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_detect_stream_and_health() {
    let Some(a) = common::assets() else { return };
    let srv = start(&a, 2, 8, 32 << 20).await;
    let mut client = RyoloClient::connect(srv.grpc.clone())
        .await
        .unwrap()
        .max_decoding_message_size(64 << 20);
    let req = |id: &str| {
        let (p, i, c) = a.bytes(id);
        DetectRequest {
            frame_id: id.into(),
            points: p,
            image: i,
            calib: c,
            calib_velo: String::new(),
            options: Some(PbOptions {
                mode: "ryolo".into(),
                ..Default::default()
            }),
        }
    };
    let r = client.detect(req("000008")).await.unwrap().into_inner();
    assert_eq!(r.frame_id, "000008");
    assert!(
        r.objects
            .iter()
            .filter(|o| o.class_id == ryolo::api::Class::Car.id() as u32)
            .count()
            >= 5
    );
    assert!(r.timings_ms["total"] > 0.0);
    let full: ryolo::api::DetectResult = serde_json::from_str(&r.result_json).unwrap();
    assert_eq!(full.objects.len(), r.objects.len());

    // Unary errors map to gRPC codes.
    let mut bad = req("000008");
    bad.points.truncate(10);
    let e = client.detect(bad.clone()).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().starts_with("points:"), "{}", e.message());
    let mut opt = req("000008");
    opt.options = Some(PbOptions {
        mode: "warp".into(),
        ..Default::default()
    });
    assert_eq!(
        client.detect(opt).await.unwrap_err().code(),
        tonic::Code::InvalidArgument
    );

    // A stream of frames with a bad one in the middle: answered in order, the bad one tagged.
    bad.frame_id = "broken".into();
    let reqs = vec![req("000001"), bad, req("000002"), req("000003")];
    let out: Vec<_> = client
        .detect_stream(futures::stream::iter(reqs))
        .await
        .unwrap()
        .into_inner()
        .collect::<Vec<_>>()
        .await;
    let ids: Vec<String> = out
        .iter()
        .map(|r| r.as_ref().unwrap().frame_id.clone())
        .collect();
    assert_eq!(ids, ["000001", "broken", "000002", "000003"]);
    let broken = out[1].as_ref().unwrap().error.as_ref().unwrap();
    assert_eq!(broken.status, 400);
    assert!(out[2].as_ref().unwrap().error.is_none());

    // Standard health service.
    let ch = tonic::transport::Channel::from_shared(srv.grpc.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(ch);
    let h = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: "ryolo.v1.Ryolo".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        h.status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    srv.stop().await;
}

use futures::StreamExt;

/// schemathesis (scripts/dev-tools.sh) against the running server's own /openapi.json: no
/// 5xx, every status, content type, header and body as documented, negative data refused.
/// (`positive_data_acceptance` is left out: a schema cannot say what a valid LiDAR scan is,
/// so "schema-valid" random bytes are rightly refused.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn schemathesis_finds_no_server_error_or_schema_break() {
    let Some(a) = common::assets() else { return };
    let st = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(".local/venv/bin/st");
    if !st.is_file() {
        common::missing("schemathesis not installed (run scripts/dev-tools.sh)");
        return;
    }
    let srv = start(&a, 2, 8, 4 << 20).await;
    let url = format!("{}/openapi.json", srv.http);
    let mut cmd = std::process::Command::new(&st);
    cmd.args(["run", &url, "--checks", "all"])
        .args(["--exclude-checks", "positive_data_acceptance"])
        .args(["--max-examples", "60", "--workers", "2", "--no-color"]);
    let text = srv::run_ok(cmd, "schemathesis").await;
    assert!(text.contains("passed"), "{text}");
    srv.stop().await;
}

/// The README's Python example (grpcio, stubs generated from proto/ at start) against the
/// running server.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_grpc_example_detects() {
    let Some(a) = common::assets() else { return };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let py = root.join(".local/venv/bin/python");
    let has_grpc = py.is_file()
        && std::process::Command::new(&py)
            .args(["-c", "import grpc, grpc_tools"])
            .status()
            .is_ok_and(|s| s.success());
    if !has_grpc {
        common::missing("grpcio/grpcio-tools not installed (run scripts/dev-tools.sh)");
        return;
    }
    let srv = start(&a, 1, 4, 32 << 20).await;
    let addr = srv.grpc.trim_start_matches("http://").to_string();
    let kitti = a
        .paths("000008")
        .velodyne
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .to_path_buf();
    let script = root.join("examples/python/detect.py");
    let mut cmd = std::process::Command::new(&py);
    cmd.arg(script)
        .args(["--server", &addr, "--frame", "000008", "--kitti"])
        .arg(kitti);
    let text = srv::run_ok(cmd, "examples/python/detect.py").await;
    assert!(
        text.lines().filter(|l| l.starts_with("car ")).count() >= 5,
        "{text}"
    );
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(last["frame"], "000008");
    srv.stop().await;
}
