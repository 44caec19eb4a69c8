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
        default_timeout_ms: 30_000,
        model: a.yolox(),
        pipeline: Default::default(),
        detector: None,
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
