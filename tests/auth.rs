//! API keys against the real server on loopback: the HTTP and gRPC answers without a key,
//! with a wrong one, with the right one, after rotation; the probes stay open; a stranger's
//! upload is answered before its body is read; an open stream ends when its key is revoked.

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
