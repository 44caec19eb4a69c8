//! ryolo-loadtest against a real ryolo server on loopback: its counts must match what the
//! server's /metrics counted, and budgets must set the exit code.

use std::path::PathBuf;
use std::process::Command;

fn assets() -> Option<(PathBuf, PathBuf, PathBuf)> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let kitti = root.join("../shared/data/kitti");
    let model = std::env::var_os("RYOLO_MODEL")
        .map(PathBuf::from)
        .unwrap_or(root.join(".local/models/yolox_nano.onnx"));
    let lib = std::env::var_os("ORT_DYLIB_PATH")
        .map(PathBuf::from)
        .unwrap_or(root.join(".local/lib/libonnxruntime.so"));
    if kitti.exists() && model.exists() && lib.exists() {
        return Some((kitti, model, lib));
    }
    let msg = format!("test assets missing: {kitti:?} {model:?} {lib:?} (run scripts/setup.sh)");
    if std::env::var("CI").as_deref() == Ok("true") {
        panic!("{msg}");
    }
    eprintln!("SKIPPED: {msg}");
    None
}

fn metric_sum(text: &str, name: &str, filter: &str) -> u64 {
    text.lines()
        .filter(|l| l.starts_with(name) && l.contains(filter))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum::<f64>() as u64
}

/// A one-worker server on loopback ports with a `queue` and the access settings `auth`.
fn config(
    model: PathBuf,
    ort_lib: PathBuf,
    queue: usize,
    auth: ryolo::server::auth::AuthConfig,
) -> ryolo::server::ServerConfig {
    ryolo::server::ServerConfig {
        http_addr: "127.0.0.1:0".parse().unwrap(),
        grpc_addr: "127.0.0.1:0".parse().unwrap(),
        workers: 1,
        queue,
        max_body_bytes: 32 << 20,
        max_inflight_body_bytes: 256 << 20,
        conn: Default::default(),
        default_timeout_ms: 10_000,
        model: ryolo::detect::yolox::YoloxConfig {
            model,
            ort_lib,
            intra_threads: 1,
            arena: Default::default(),
        },
        pipeline: Default::default(),
        detector: None,
        auth,
        trim_when_idle: true,
    }
}

/// A running server: its URLs and how to stop it.
struct Server {
    http: String,
    grpc: String,
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<anyhow::Result<()>>,
}

impl Server {
    /// Serves `cfg` and returns once /readyz says ready.
    async fn start(cfg: ryolo::server::ServerConfig) -> Server {
        let bound = ryolo::server::Bound::bind(&cfg).await.unwrap();
        let http = format!("http://{}", bound.http.local_addr().unwrap());
        let grpc = format!("http://{}", bound.grpc.local_addr().unwrap());
        let (stop, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(ryolo::server::serve(cfg, bound, async move {
            let _ = rx.await;
        }));
        let c = reqwest::Client::new();
        for _ in 0..200 {
            if c.get(format!("{http}/readyz"))
                .send()
                .await
                .map(|r| r.status() == 200)
                .unwrap_or(false)
            {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
        Server {
            http,
            grpc,
            stop,
            task,
        }
    }

    async fn stop(self) {
        self.stop.send(()).unwrap();
        self.task.await.unwrap().unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn report_counts_match_the_servers_metrics() {
    let Some((kitti, model, lib)) = assets() else {
        return;
    };
    let server = Server::start(config(model, lib, 2, Default::default())).await;
    let (http, grpc) = (server.http.clone(), server.grpc.clone());
    let c = reqwest::Client::new();
    let bin = env!("CARGO_BIN_EXE_ryolo-loadtest");
    let run = |args: Vec<String>| {
        let out = Command::new(bin).args(&args).output().unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).to_string(),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    let k = kitti.display().to_string();
    // Open loop over HTTP, well past one worker's capacity: some 200s, some fast 429s. The
    // full frame at scale 1 costs ~25-100 ms a request on the CPUs this has run on (ryolo's
    // ~18 ms let a fast day serve 112 of 120 at 60 req/s).
    let (code, out, err) = run(vec![
        "--url".into(),
        http.clone(),
        "--kitti".into(),
        k.clone(),
        "--mode".into(),
        "full-native".into(),
        "--frames".into(),
        "3".into(),
        "--rate".into(),
        "120".into(),
        "--duration".into(),
        "1".into(),
        "--json".into(),
    ]);
    let rep: serde_json::Value =
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out} {err}"));
    let ok = rep["status"]["200"].as_u64().unwrap_or(0);
    let refused = rep["status"]["429"].as_u64().unwrap_or(0);
    assert_eq!(rep["sent"].as_u64().unwrap(), 120);
    assert_eq!(rep["completed"].as_u64().unwrap(), 120);
    assert!(ok >= 5 && refused >= 10, "{rep}");
    assert!(rep["latency_ms"]["p99"].as_f64().unwrap() > 0.0);
    assert!(rep["server_stages_ms"]["inference"].as_f64().unwrap() > 0.0);
    assert_eq!(code, Some(0), "no budget given: exit 0");

    let m = metrics_text(&c, &http).await;
    assert_eq!(metric_sum(&m, "ryolo_requests_total", "status=\"200\""), ok);
    assert_eq!(
        metric_sum(&m, "ryolo_requests_total", "status=\"429\""),
        refused
    );

    // gRPC, closed loop, with a budget it cannot meet: exit code 1.
    let (code, out, _) = run(vec![
        "--url".into(),
        grpc.clone(),
        "--protocol".into(),
        "grpc".into(),
        "--kitti".into(),
        k.clone(),
        "--frames".into(),
        "2".into(),
        "--concurrency".into(),
        "2".into(),
        "--max-requests".into(),
        "6".into(),
        "--duration".into(),
        "5".into(),
        "--p99-ms".into(),
        "0.001".into(),
        "--json".into(),
    ]);
    let rep: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(rep["sent"].as_u64().unwrap(), 6);
    assert_eq!(rep["status"]["200"].as_u64().unwrap(), 6);
    assert_eq!(code, Some(1));
    let m = metrics_text(&c, &http).await;
    assert_eq!(
        metric_sum(
            &m,
            "ryolo_requests_total",
            "protocol=\"grpc\",route=\"Detect\""
        ),
        6
    );

    // A non-loopback target is refused.
    let (code, _, err) = run(vec![
        "--url".into(),
        "http://example.invalid:8080".into(),
        "--kitti".into(),
        k,
        "--rate".into(),
        "1".into(),
    ]);
    assert_eq!(code, Some(2));
    assert!(err.contains("not a loopback"), "{err}");

    server.stop().await;
}

async fn metrics_text(c: &reqwest::Client, http: &str) -> String {
    c.get(format!("{http}/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_a_key_every_request_is_served_without_one_each_is_a_401() {
    let Some((kitti, model, lib)) = assets() else {
        return;
    };
    let keys = std::env::temp_dir().join(format!("ryolo-loadtest-keys-{}", std::process::id()));
    std::fs::write(&keys, "loadtest:lt-key-0123456789\n").unwrap();
    let auth = ryolo::server::auth::AuthConfig {
        keys_file: Some(keys.clone()),
        ..Default::default()
    };
    let server = Server::start(config(model, lib, 8, auth)).await;
    let (http, grpc) = (server.http.clone(), server.grpc.clone());
    let k = kitti.display().to_string();
    let run = |url: &str, protocol: &str, key: Option<&str>| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_ryolo-loadtest"));
        cmd.args(["--url", url, "--protocol", protocol, "--kitti", &k])
            .args(["--frames", "2", "--concurrency", "1", "--max-requests", "4"])
            .args(["--duration", "30", "--json"])
            .env_remove("RYOLO_API_KEY");
        if let Some(key) = key {
            cmd.args(["--api-key", key]);
        }
        let out = cmd.output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        serde_json::from_str::<serde_json::Value>(&text)
            .unwrap_or_else(|e| panic!("{e}: {text} {}", String::from_utf8_lossy(&out.stderr)))
    };
    for (url, protocol) in [(&http, "http"), (&grpc, "grpc")] {
        let served = run(url, protocol, Some("lt-key-0123456789"));
        assert_eq!(served["status"]["200"], 4, "{protocol}: {served}");
        let refused = run(url, protocol, None);
        assert_eq!(refused["status"]["401"], 4, "{protocol}: {refused}");
    }
    server.stop().await;
    std::fs::remove_file(&keys).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_lanes_each_get_their_report_and_the_flood_does_not_starve_the_light_key() {
    let Some((kitti, model, lib)) = assets() else {
        return;
    };
    let keys = std::env::temp_dir().join(format!("ryolo-loadtest-lanes-{}", std::process::id()));
    std::fs::write(&keys, "flood:flood-key-000001\nlight:light-key-000001\n").unwrap();
    let auth = ryolo::server::auth::AuthConfig {
        keys_file: Some(keys.clone()),
        ..Default::default()
    };
    let server = Server::start(config(model, lib, 3, auth)).await;
    let k = kitti.display().to_string();
    let url = server.http.clone();
    let keys_arg = keys.display().to_string();
    // One worker answers 10-40 full frames a second on the CPUs this has run on: 120 req/s is
    // a flood (ryolo frames at 40 req/s were not: a fast day served all 120 of them).
    let out = tokio::task::spawn_blocking(move || {
        Command::new(env!("CARGO_BIN_EXE_ryolo-loadtest"))
            .args(["--url", &url, "--kitti", &k, "--frames", "2"])
            .args(["--mode", "full-native"])
            .args(["--keys", &keys_arg, "--lane", "flood=120", "--lane"])
            .args(["light=2,errors=0", "--duration", "3", "--json"])
            .env_remove("RYOLO_API_KEY")
            .output()
            .unwrap()
    })
    .await
    .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let v: serde_json::Value = serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("{e}: {text} {}", String::from_utf8_lossy(&out.stderr)));
    let lanes = v["lanes"].as_array().unwrap();
    let (flood, light) = (&lanes[0], &lanes[1]);
    assert_eq!(
        (flood["lane"].as_str(), light["lane"].as_str()),
        (Some("flood"), Some("light"))
    );
    let sent = light["sent"].as_u64().unwrap();
    assert!(sent >= 5, "{light}");
    assert_eq!(light["status"]["200"].as_u64(), Some(sent), "{light}");
    assert!(flood["status"]["429"].as_u64().unwrap_or(0) > 0, "{flood}");
    // The light lane's budget (no errors) held, so the run passes.
    assert!(out.status.success(), "{text}");
    server.stop().await;
    std::fs::remove_file(&keys).unwrap();
}
