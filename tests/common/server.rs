//! A real server on loopback ports for the integration tests (needs features server+client).
#![allow(dead_code)]

use super::common::Assets;
use ryolo::server::{serve, Bound, ServerConfig};
use std::time::Duration;

pub struct Running {
    pub http: String,
    pub grpc: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<anyhow::Result<()>>,
}

pub fn config(a: &Assets, workers: usize, queue: usize, max_body: usize) -> ServerConfig {
    ServerConfig {
        http_addr: "127.0.0.1:0".parse().unwrap(),
        grpc_addr: "127.0.0.1:0".parse().unwrap(),
        workers,
        queue,
        max_body_bytes: max_body,
        max_inflight_body_bytes: 256 << 20,
        conn: Default::default(),
        default_timeout_ms: 30_000,
        model: a.yolox(),
        pipeline: Default::default(),
        detector: None,
        auth: Default::default(),
        trim_when_idle: true,
    }
}

pub async fn start(a: &Assets, workers: usize, queue: usize, max_body: usize) -> Running {
    start_with(config(a, workers, queue, max_body)).await
}

/// Binds loopback ports, serves, and returns once /readyz says ready.
pub async fn start_with(cfg: ServerConfig) -> Running {
    let bound = Bound::bind(&cfg).await.unwrap();
    let http = format!("http://{}", bound.http.local_addr().unwrap());
    let grpc = format!("http://{}", bound.grpc.local_addr().unwrap());
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(serve(cfg, bound, async move {
        let _ = rx.await;
    }));
    let c = reqwest::Client::new();
    for _ in 0..200 {
        if let Ok(r) = c.get(format!("{http}/readyz")).send().await {
            if r.status() == 200 {
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    Running {
        http,
        grpc,
        stop: Some(tx),
        task,
    }
}

impl Running {
    pub async fn stop(mut self) {
        self.stop.take().unwrap().send(()).unwrap();
        self.task.await.unwrap().unwrap();
    }
}

/// The `ryolo` binary with the test's model and runtime, and no shard settings from outside.
pub fn ryolo_bin(a: &Assets) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_ryolo"));
    c.env("RYOLO_MODEL", &a.model)
        .env("ORT_DYLIB_PATH", &a.ort_lib)
        .env_remove("JOB_COMPLETION_INDEX")
        .env_remove("RYOLO_SHARDS");
    c
}

/// The multipart body of a KITTI frame, as a client uploads it.
pub fn form(a: &Assets, id: &str) -> reqwest::multipart::Form {
    let (p, i, c) = a.bytes(id);
    reqwest::multipart::Form::new()
        .part(
            "points",
            reqwest::multipart::Part::bytes(p).file_name("p.bin"),
        )
        .part(
            "image",
            reqwest::multipart::Part::bytes(i).file_name("i.png"),
        )
        .part("calib", reqwest::multipart::Part::text(c))
}

/// Runs a child process to completion off the runtime threads that serve the requests,
/// asserts that it succeeded (showing its output if not) and returns its stdout.
pub async fn run_ok(mut cmd: std::process::Command, what: &str) -> String {
    let out = tokio::task::spawn_blocking(move || cmd.output().expect("the tool runs"))
        .await
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{what} failed:\n{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// The server's /metrics text.
pub async fn metrics_text(http: &str) -> String {
    reqwest::get(format!("{http}/metrics"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap()
}

/// `GET /v1/info` as JSON.
pub async fn info_json(http: &str) -> serde_json::Value {
    reqwest::get(format!("{http}/v1/info"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

/// A good frame (000008) posted to `/v1/detect` is answered 200.
pub async fn detect_ok(a: &Assets, http: &str) {
    let r = reqwest::Client::new()
        .post(format!("{http}/v1/detect"))
        .multipart(form(a, "000008"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "a good request");
}

/// A connection that posts a multipart header declaring `declared` body bytes, sends `first`
/// of them and stalls (the caller holds it open).
pub async fn stalled_upload(http: &str, declared: usize, first: &[u8]) -> tokio::net::TcpStream {
    use tokio::io::AsyncWriteExt;
    let mut s = tokio::net::TcpStream::connect(http.trim_start_matches("http://"))
        .await
        .unwrap();
    let head = format!(
        "POST /v1/detect HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary=X\r\nContent-Length: {declared}\r\n\r\n"
    );
    s.write_all(head.as_bytes()).await.unwrap();
    s.write_all(first).await.unwrap();
    s
}

/// A server (1 worker, queue 4, 4 MiB bodies) whose 7 MiB in-flight body budget is 6 MB held
/// by two uploads that declared 3 MB each, sent `first`, and stalled; after 300 ms, so that the
/// server has read their heads. Drop the streams to give the bytes back.
pub async fn start_with_budget_held(
    a: &Assets,
    first: &[u8],
) -> (Running, Vec<tokio::net::TcpStream>) {
    let mut cfg = config(a, 1, 4, 4 << 20);
    cfg.max_inflight_body_bytes = 7 << 20;
    let server = start_with(cfg).await;
    let mut stalled = Vec::new();
    for _ in 0..2 {
        stalled.push(stalled_upload(&server.http, 3_000_000, first).await);
    }
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    (server, stalled)
}

/// A free loopback port (for servers run as child processes).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `ryolo serve` on loopback ports with the given model; stderr piped, logs at warn.
pub fn serve_cmd(
    a: &Assets,
    model: &std::path::Path,
    http: u16,
    grpc: u16,
) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_ryolo"));
    c.arg("serve")
        .args(["--http-addr", &format!("127.0.0.1:{http}")])
        .args(["--grpc-addr", &format!("127.0.0.1:{grpc}")])
        .arg("--model")
        .arg(model)
        .env("ORT_DYLIB_PATH", &a.ort_lib)
        .env("RYOLO_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped());
    c
}

/// Waits (up to 60 s) until the server at `http` says it is ready.
pub async fn wait_ready(http: &str) {
    let c = reqwest::Client::new();
    let t0 = std::time::Instant::now();
    while !matches!(c.get(format!("{http}/readyz")).send().await, Ok(r) if r.status() == 200) {
        assert!(t0.elapsed() < Duration::from_secs(60), "server never ready");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// `ryolo serve` with `args` on ports the OS picks (no race with other tests for a free
/// port), its HTTP URL read from its "listening" log line (stdout); returns once it is ready. Its log
/// is drained in the background; the last lines are in the panic message if it exits early.
pub async fn spawn_serve(a: &Assets, args: &[&str]) -> (std::process::Child, String) {
    let (child, http, _) = spawn_serve_both(a, args).await;
    (child, http)
}

/// `spawn_serve`, with the gRPC URL too.
pub async fn spawn_serve_both(a: &Assets, args: &[&str]) -> (std::process::Child, String, String) {
    use std::io::BufRead;
    let mut child = serve_cmd(a, &a.model, 0, 0)
        .args(args)
        .env("RYOLO_LOG", "info")
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The log goes to stdout.
    let log = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(log).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let t0 = std::time::Instant::now();
    let mut seen = Vec::new();
    let (http, grpc) = loop {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(line) => {
                let line = strip_ansi(&line);
                let field = |k: &str| {
                    line.split_whitespace()
                        .find_map(|w| w.strip_prefix(k))
                        .map(|a| format!("http://{a}"))
                };
                if let (true, Some(h), Some(g)) =
                    (line.contains("listening"), field("http="), field("grpc="))
                {
                    break (h, g);
                }
                seen.push(line);
            }
            Err(_) => {
                if let Some(status) = child.try_wait().unwrap() {
                    panic!(
                        "ryolo serve exited ({status}) before listening:\n{}",
                        seen.join("\n")
                    );
                }
            }
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no listening line:\n{}",
            seen.join("\n")
        );
    };
    // The rest of the log is drained so that the child never blocks on a full pipe.
    std::thread::spawn(move || while rx.recv().is_ok() {});
    wait_ready(&http).await;
    (child, http, grpc)
}

/// The text of a log line without its terminal colour codes.
fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for c in chars.by_ref() {
                if c.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}
