//! API keys against the real server on loopback: the HTTP and gRPC answers without a key,
//! with a wrong one, with the right one, after rotation; the probes stay open; a stranger's
//! upload is answered before its body is read; an open stream ends when its key is revoked;
//! a key flooding the server leaves another key's requests answered, without a backlog.

mod common;
#[path = "common/server.rs"]
mod srv;

use ryolo::client::{ClientError, FrameBytes, GrpcClient, HttpClient};
use std::time::{Duration, Instant};
use tokio::io::AsyncReadExt;

const KEYS: &str = "labeller:k3y-of-the-labeller\nalice:alice-key-0001\n";

/// A server requiring the keys of a fresh key file (checked every 50 ms); the file's path.
async fn keyed(a: &common::Assets, tag: &str) -> (srv::Running, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!("ryolo-auth-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("keys");
    std::fs::write(&path, KEYS).unwrap();
    let mut cfg = srv::config(a, 1, 8, 8 << 20);
    cfg.auth = ryolo::server::auth::AuthConfig {
        keys_file: Some(path.clone()),
        poll: Duration::from_millis(50),
        metrics_need_key: false,
        ..Default::default()
    };
    (srv::start_with(cfg).await, path)
}

fn http_client(url: &str, key: Option<&str>) -> HttpClient {
    let mut c = HttpClient::new(url);
    c.api_key = key.map(str::to_string);
    c.retries = 0;
    c
}

async fn http_status(a: &common::Assets, url: &str, key: Option<&str>) -> u16 {
    let (p, i, c) = a.bytes("000008");
    let frame = FrameBytes {
        points: &p,
        image: &i,
        calib: &c,
    };
    match http_client(url, key)
        .detect(&frame, &Default::default())
        .await
    {
        Ok(_) => 200,
        Err(ClientError::Server { status, .. }) => status,
        Err(e) => panic!("{e}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn http_needs_a_key_and_the_probes_do_not() {
    let Some(a) = common::assets() else { return };
    let (server, path) = keyed(&a, "http").await;
    let c = reqwest::Client::new();
    // No key: 401 with the challenge and the usual error body.
    let r = c
        .post(format!("{}/v1/detect", server.http))
        .multipart(srv::form(&a, "000008"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);
    assert!(r.headers()["www-authenticate"]
        .to_str()
        .unwrap()
        .starts_with("Bearer"));
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["error"]["code"], "unauthenticated");
    // A wrong key, and one of the right length with other bytes.
    assert_eq!(http_status(&a, &server.http, Some("nope")).await, 401);
    assert_eq!(
        http_status(&a, &server.http, Some("alice-key-0002")).await,
        401
    );
    assert_eq!(
        http_status(&a, &server.http, Some("alice-key-0001")).await,
        200
    );
    // The probes and (by default) the metrics are open.
    for p in ["/healthz", "/readyz", "/metrics"] {
        let r = c.get(format!("{}{p}", server.http)).send().await.unwrap();
        assert_eq!(r.status(), 200, "{p}");
    }
    let info = c
        .get(format!("{}/v1/info", server.http))
        .send()
        .await
        .unwrap();
    assert_eq!(info.status(), 401);
    // A stranger's 3 MB upload that stalls after its head is answered at once, unread.
    let t = Instant::now();
    let mut s = srv::stalled_upload(&server.http, 3_000_000, b"--X\r\n").await;
    let mut buf = vec![0u8; 4096];
    let n = tokio::time::timeout(Duration::from_secs(5), s.read(&mut buf))
        .await
        .expect("answered before the body arrives")
        .unwrap();
    let text = String::from_utf8_lossy(&buf[..n]);
    assert!(text.starts_with("HTTP/1.1 401"), "{text}");
    assert!(t.elapsed() < Duration::from_secs(2), "{:?}", t.elapsed());
    // Rotation: alice's key is removed from the file and refused within the poll period.
    std::fs::write(&path, "labeller:k3y-of-the-labeller\n").unwrap();
    let mut refused = false;
    for _ in 0..100 {
        if http_status(&a, &server.http, Some("alice-key-0001")).await == 401 {
            refused = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(refused, "a removed key is refused after the reload");
    assert_eq!(
        http_status(&a, &server.http, Some("k3y-of-the-labeller")).await,
        200
    );
    // An emptied file keeps the keys in force.
    std::fs::write(&path, "").unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(
        http_status(&a, &server.http, Some("k3y-of-the-labeller")).await,
        200
    );
    let m = srv::metrics_text(&server.http).await;
    assert!(
        m.contains("ryolo_rejections_total{reason=\"unauthenticated\"}"),
        "{m}"
    );
    assert!(
        !m.contains("alice-key") && !m.contains("k3y-of"),
        "no key in the metrics"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_needs_a_key_and_a_revoked_key_ends_its_stream() {
    let Some(a) = common::assets() else { return };
    let (server, path) = keyed(&a, "grpc").await;
    let (p, i, c) = a.bytes("000008");
    let frame = FrameBytes {
        points: &p,
        image: &i,
        calib: &c,
    };
    let mut g = GrpcClient::connect(server.grpc.clone()).await.unwrap();
    g.retries = 0;
    for key in [None, Some("wrong"), Some("alice-key-0002")] {
        g.api_key = key.map(str::to_string);
        match g.detect(&frame, &Default::default()).await {
            Err(ClientError::Server { status, .. }) => assert_eq!(status, 401, "{key:?}"),
            other => panic!("{key:?}: {other:?}"),
        }
    }
    g.api_key = Some("alice-key-0001".into());
    g.detect(&frame, &Default::default()).await.unwrap();
    // Health stays open (the kubelet's gRPC probe has no key).
    let ch = tonic::transport::Channel::from_shared(server.grpc.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(ch);
    health
        .check(tonic_health::pb::HealthCheckRequest {
            service: String::new(),
        })
        .await
        .unwrap();
    // A stream opened with alice's key answers, then ends UNAUTHENTICATED once it is revoked.
    let (tx, mut rx) = g.stream(1).await.unwrap();
    let req = || ryolo::proto::DetectRequest {
        frame_id: "8".into(),
        points: p.clone(),
        image: i.clone(),
        calib: c.clone(),
        ..Default::default()
    };
    tx.send(req()).await.unwrap();
    let first = rx.message().await.unwrap().unwrap();
    assert!(first.error.is_none(), "{:?}", first.error);
    std::fs::write(&path, "labeller:k3y-of-the-labeller\n").unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    tx.send(req()).await.unwrap();
    let end = rx.message().await.unwrap_err();
    assert_eq!(end.code(), tonic::Code::Unauthenticated, "{end:?}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_labeller_streams_with_its_key_and_stops_without_one() {
    let Some(a) = common::assets() else { return };
    let (server, _) = keyed(&a, "label").await;
    let out = std::env::temp_dir().join(format!("ryolo-auth-label-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let label = |key: Option<&str>, dir: &std::path::Path| {
        let mut c = srv::ryolo_bin(&a);
        c.args(["label", "--quiet", "--retries", "1", "--backoff-ms", "20"])
            .args(["--frames", "000008,000001", "--server", &server.grpc])
            .arg("--kitti")
            .arg(&a.kitti)
            .arg("--out")
            .arg(dir)
            .env_remove("RYOLO_API_KEY");
        if let Some(k) = key {
            c.env("RYOLO_API_KEY", k);
        }
        c
    };
    let summary = srv::run_ok(label(Some("k3y-of-the-labeller"), &out.join("ok")), "label").await;
    let s: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(s["labelled"], 2, "{s}");
    // Without its key every frame fails, naming the refusal, and the run exits 1.
    let mut c = label(None, &out.join("refused"));
    let o = tokio::task::spawn_blocking(move || c.output().unwrap())
        .await
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["labelled"], 0, "{s}");
    assert!(s.to_string().contains("401"), "{s}");
    std::fs::remove_dir_all(&out).unwrap();
    server.stop().await;
}

/// A detect call's outcome: the result's queue wait and compute time (ms), or the status.
async fn timed(c: &HttpClient, frame: &FrameBytes<'_>) -> Result<(f64, f64), u16> {
    match c.detect(frame, &Default::default()).await {
        Ok(r) => Ok((r.timings_ms.queue, r.timings_ms.total - r.timings_ms.queue)),
        Err(ClientError::Server { status, .. }) => Err(status),
        Err(e) => panic!("{e}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flooding_key_leaves_another_key_its_share_and_its_turn() {
    let Some(a) = common::assets() else { return };
    // One worker and a queue of 3: 4 places, 2 for each of two active keys.
    let dir = std::env::temp_dir().join(format!("ryolo-auth-fair-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("keys");
    std::fs::write(&path, "flood:flood-key-0001\nlight:light-key-0001\n").unwrap();
    let mut cfg = srv::config(&a, 1, 3, 8 << 20);
    cfg.auth.keys_file = Some(path);
    let server = srv::start_with(cfg).await;
    let (p, i, c) = a.bytes("000008");
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    // The flood: 8 clients sending back to back, each retry-free.
    let flooders: Vec<_> = (0..8)
        .map(|_| {
            let (p, i, c) = (p.clone(), i.clone(), c.clone());
            let (url, stop) = (server.http.clone(), stop.clone());
            tokio::spawn(async move {
                let client = http_client(&url, Some("flood-key-0001"));
                let frame = FrameBytes {
                    points: &p,
                    image: &i,
                    calib: &c,
                };
                let (mut ok, mut refused, mut service) = (0, 0, 0f64);
                while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                    match timed(&client, &frame).await {
                        Ok((_, ms)) => (ok, service) = (ok + 1, service.max(ms)),
                        Err(429) => {
                            refused += 1;
                            tokio::time::sleep(Duration::from_millis(100)).await;
                        }
                        Err(s) => panic!("flood got {s}"),
                    }
                }
                (ok, refused, service)
            })
        })
        .collect();
    tokio::time::sleep(Duration::from_millis(500)).await;
    // The light key: one request at a time, a few hundred ms apart.
    let light = http_client(&server.http, Some("light-key-0001"));
    let frame = FrameBytes {
        points: &p,
        image: &i,
        calib: &c,
    };
    let mut waits = Vec::new();
    for _ in 0..8 {
        let (queue_ms, _) = timed(&light, &frame)
            .await
            .expect("every light request is answered");
        waits.push(queue_ms);
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let (mut ok, mut refused, mut service) = (0, 0, 0f64);
    for f in flooders {
        let (o, r, s) = f.await.unwrap();
        (ok, refused, service) = (ok + o, refused + r, service.max(s));
    }
    assert!(
        ok > 0 && refused > 0,
        "the flood was served and refused: {ok} / {refused}"
    );
    // The light key's job goes next when the worker frees: it waits for at most the one job
    // running (a first-come queue would put it behind the flood's queued jobs as well).
    let worst = waits.iter().cloned().fold(0.0, f64::max);
    assert!(
        worst <= service + 15.0,
        "light waited {worst:.1} ms; the longest flood job took {service:.1} ms ({waits:?})"
    );
    let m = srv::metrics_text(&server.http).await;
    assert!(m.contains("ryolo_key_refused_total{key=\"flood\"}"), "{m}");
    assert!(
        m.contains("ryolo_rejections_total{reason=\"over_share\"}"),
        "{m}"
    );
    assert!(!m.contains("ryolo_key_refused_total{key=\"light\"}"), "{m}");
    std::fs::remove_dir_all(&dir).unwrap();
    server.stop().await;
}
