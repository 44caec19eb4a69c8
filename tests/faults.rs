//! Faults: a detector that panics or fails in one job, a model that loads slowly, a model
//! that is missing or corrupt, SIGTERM while requests are queued. The real server, real
//! clients, and (for start-up and signals) the real binary.

mod common;
#[path = "common/server.rs"]
mod srv;

use ryolo::detect::yolox::Yolox;
use ryolo::detect::{Detector, RawDetection, TensorShape};
use ryolo::server::DetectorFactory;
use srv::form;
use std::process::Command;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const OK: u8 = 0;
const PANIC: u8 = 1;
const FAIL: u8 = 2;
/// Each inference takes 400 ms longer.
const SLOW: u8 = 3;

/// The real detector, with a switch that makes its next inferences panic or fail.
struct Faulty {
    inner: Yolox,
    mode: Arc<AtomicU8>,
}

impl Detector for Faulty {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn sha256(&self) -> &str {
        self.inner.sha256()
    }
    fn infer(
        &mut self,
        chw: &[f32],
        shape: TensorShape,
        score_threshold: f32,
    ) -> ryolo::Result<Vec<RawDetection>> {
        match self.mode.load(Ordering::SeqCst) {
            PANIC => panic!("injected panic"),
            FAIL => Err(ryolo::Error::detector("injected failure")),
            SLOW => {
                std::thread::sleep(Duration::from_millis(400));
                self.inner.infer(chw, shape, score_threshold)
            }
            _ => self.inner.infer(chw, shape, score_threshold),
        }
    }
}

async fn post(c: &reqwest::Client, url: &str, a: &common::Assets) -> reqwest::Response {
    c.post(url)
        .multipart(form(a, "000008"))
        .send()
        .await
        .unwrap()
}

/// A server whose `workers` detectors are `Faulty`, switched by `mode`.
async fn faulty_server(a: &common::Assets, workers: usize, mode: &Arc<AtomicU8>) -> srv::Running {
    let mut cfg = srv::config(a, workers, 8, 32 << 20);
    let (model, m) = (a.yolox(), mode.clone());
    cfg.detector = Some(DetectorFactory(Arc::new(move || {
        Ok(Box::new(Faulty {
            inner: Yolox::load(&model)?,
            mode: m.clone(),
        }) as Box<dyn Detector>)
    })));
    srv::start_with(cfg).await
}

async fn metric(http: &str, name: &str) -> f64 {
    let m = srv::metrics_text(http).await;
    m.lines()
        .find(|l| l.starts_with(&format!("{name} ")))
        .and_then(|l| l.rsplit(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("{name} not in /metrics"))
}

/// A deadline that passes while the job runs stops it between detector runs: 504 in about
/// one slow inference (400 ms), not the two the frame's two regions would take, and the worker
/// takes the next job at once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_deadline_stops_a_running_job() {
    let Some(a) = common::assets() else { return };
    let mode = Arc::new(AtomicU8::new(SLOW));
    let server = faulty_server(&a, 1, &mode).await;
    let c = reqwest::Client::new();
    let url = format!("{}/v1/detect", server.http);
    // 000000 gets two regions in ryolo mode (the golden snapshot), so two inferences.
    let t0 = Instant::now();
    let r = c
        .post(&url)
        .multipart(form(&a, "000000"))
        .header("x-request-timeout-ms", "200")
        .send()
        .await
        .unwrap();
    let took = t0.elapsed();
    assert_eq!(r.status(), 504);
    let body = r.text().await.unwrap();
    assert!(body.contains("the deadline passed during"), "{body}");
    assert!(took < Duration::from_millis(750), "answered after {took:?}");
    let m = srv::metrics_text(&server.http).await;
    assert!(
        m.contains("ryolo_rejections_total{reason=\"deadline_exceeded\"} 1"),
        "{m}"
    );
    // The one worker is free again: a good request is answered right away.
    mode.store(OK, Ordering::SeqCst);
    let t0 = Instant::now();
    let r = post(&c, &url, &a).await;
    assert_eq!(r.status(), 200);
    assert!(t0.elapsed() < Duration::from_secs(5));
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_panicking_or_failing_detector_fails_only_its_job() {
    let Some(a) = common::assets() else { return };
    let mode = Arc::new(AtomicU8::new(OK));
    let server = faulty_server(&a, 2, &mode).await;
    let c = reqwest::Client::new();
    let url = format!("{}/v1/detect", server.http);
    // More panics than workers: if a panic killed its worker, the later requests would hang.
    for (m, n, needle) in [(PANIC, 4, "injected panic"), (FAIL, 2, "injected failure")] {
        mode.store(m, Ordering::SeqCst);
        for _ in 0..n {
            let r = post(&c, &url, &a).await;
            assert_eq!(r.status(), 500);
            let body = r.text().await.unwrap();
            assert!(
                body.contains(needle) && body.contains("\"internal\""),
                "{body}"
            );
        }
    }
    assert_eq!(metric(&server.http, "ryolo_workers").await, 2.0);
    mode.store(OK, Ordering::SeqCst);
    for _ in 0..2 {
        let r = post(&c, &url, &a).await;
        assert_eq!(r.status(), 200);
        let body: ryolo::api::DetectResult = r.json().await.unwrap();
        assert!(
            body.objects
                .iter()
                .filter(|o| o.class_id == ryolo::api::Class::Car)
                .count()
                >= 5
        );
    }
    // gRPC reports the same fault as INTERNAL.
    mode.store(PANIC, Ordering::SeqCst);
    let (p, i, cal) = a.bytes("000008");
    let mut g = ryolo::proto::ryolo_client::RyoloClient::connect(server.grpc.clone())
        .await
        .unwrap();
    let e = g
        .detect(ryolo::proto::DetectRequest {
            points: p,
            image: i,
            calib: cal,
            calib_velo: String::new(),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::Internal, "{e:?}");
    assert_eq!(metric(&server.http, "ryolo_workers").await, 2.0);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn not_ready_until_the_model_is_loaded() {
    let Some(a) = common::assets() else { return };
    let mut cfg = srv::config(&a, 1, 4, 32 << 20);
    let gate = Arc::new(std::sync::Barrier::new(2));
    let (model, g2) = (a.yolox(), gate.clone());
    // The load waits until the test has seen the server not ready.
    cfg.detector = Some(DetectorFactory(Arc::new(move || {
        g2.wait();
        Ok(Box::new(Yolox::load(&model)?) as Box<dyn Detector>)
    })));
    let bound = ryolo::server::Bound::bind(&cfg).await.unwrap();
    let http = format!("http://{}", bound.http.local_addr().unwrap());
    let grpc = format!("http://{}", bound.grpc.local_addr().unwrap());
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(ryolo::server::serve(cfg, bound, async move {
        let _ = rx.await;
    }));
    let c = reqwest::Client::new();
    let mut ready = None;
    for _ in 0..100 {
        if let Ok(r) = c.get(format!("{http}/readyz")).send().await {
            ready = Some(r.status().as_u16());
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(ready, Some(503), "/readyz before the model loaded");
    assert_eq!(
        c.get(format!("{http}/healthz"))
            .send()
            .await
            .unwrap()
            .status(),
        200,
        "alive meanwhile"
    );
    let r = post(&c, &format!("{http}/v1/detect"), &a).await;
    assert_eq!(r.status(), 503);
    assert!(r.text().await.unwrap().contains("still loading"));
    let ch = tonic::transport::Channel::from_shared(grpc.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(ch);
    let service = "ryolo.v1.Ryolo".to_string();
    let s = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: service.clone(),
        })
        .await
        .unwrap()
        .into_inner()
        .status;
    assert_eq!(
        s,
        tonic_health::pb::health_check_response::ServingStatus::NotServing as i32
    );

    tokio::task::spawn_blocking(move || gate.wait())
        .await
        .unwrap();
    let t0 = Instant::now();
    loop {
        let r = c.get(format!("{http}/readyz")).send().await.unwrap();
        if r.status() == 200 {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "never ready");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let r = post(&c, &format!("{http}/v1/detect"), &a).await;
    assert_eq!(r.status(), 200);
    tx.send(()).unwrap();
    task.await.unwrap().unwrap();
}

#[test]
fn a_missing_or_corrupt_model_stops_start_up_with_a_clear_error() {
    let Some(a) = common::assets() else { return };
    let dir = std::env::temp_dir().join(format!("ryolo-faults-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let corrupt = dir.join("corrupt.onnx");
    // The first half of the real model: an ONNX file cut off mid-way.
    let bytes = std::fs::read(&a.model).unwrap();
    std::fs::write(&corrupt, &bytes[..bytes.len() / 2]).unwrap();
    let garbage = dir.join("garbage.onnx");
    std::fs::write(&garbage, b"this is not a model").unwrap();
    for (model, needle) in [
        (dir.join("missing.onnx"), "model not found"),
        (corrupt.clone(), "corrupt.onnx"),
        (garbage.clone(), "garbage.onnx"),
    ] {
        let t0 = Instant::now();
        let out = srv::serve_cmd(&a, &model, srv::free_port(), srv::free_port())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {err}", model.display());
        assert!(err.contains(needle), "{}: {err}", model.display());
        assert!(t0.elapsed() < Duration::from_secs(60));
    }
    // The one-shot commands fail with the same message, and exit non-zero.
    let out = Command::new(env!("CARGO_BIN_EXE_ryolo"))
        .args(["detect", "--frame", "000008", "--kitti"])
        .arg(&a.kitti)
        .arg("--model")
        .arg(&corrupt)
        .env("ORT_DYLIB_PATH", &a.ort_lib)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("corrupt.onnx"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_drains_every_accepted_request() {
    let Some(a) = common::assets() else { return };
    let (mut child, http) = srv::spawn_serve(&a, &["--workers", "1", "--queue", "16"]).await;
    let c = reqwest::Client::new();
    // Eight frames accepted (one running, seven queued), then SIGTERM.
    let n = 8;
    let mut calls = Vec::new();
    for _ in 0..n {
        // Full-native: each job takes a few times longer than the uploads, so all eight pile
        // up even when other tests load the cores.
        let f = form(&a, "000008").part(
            "options",
            reqwest::multipart::Part::text(r#"{"mode":"full-native"}"#),
        );
        let (c, url) = (c.clone(), format!("{http}/v1/detect"));
        calls.push(tokio::spawn(async move {
            let r = c.post(url).multipart(f).send().await?;
            let status = r.status().as_u16();
            let body: serde_json::Value = r.json().await?;
            Ok::<_, reqwest::Error>((status, body))
        }));
    }
    let t0 = Instant::now();
    loop {
        let held =
            metric(&http, "ryolo_queue_depth").await + metric(&http, "ryolo_jobs_in_flight").await;
        if held as usize == n {
            break;
        }
        if t0.elapsed() > Duration::from_secs(30) {
            // Say what the finished calls got, to tell a slow machine from a refusal.
            let mut done = Vec::new();
            for call in calls.iter_mut().filter(|c| c.is_finished()) {
                done.push(format!("{:?}", call.await.unwrap().map(|(s, _)| s)));
            }
            panic!("{held} of {n} accepted after 30 s; finished: {done:?}");
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    for call in calls {
        let (status, body) = call
            .await
            .unwrap()
            .expect("an accepted request is answered");
        assert_eq!(status, 200, "{body}");
        assert!(body["objects"].as_array().unwrap().len() > 5);
    }
    // Then it exits cleanly and takes no new work.
    let t0 = Instant::now();
    let code = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s.code();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "still running after the drain"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(code, Some(0));
    assert!(c.get(format!("{http}/healthz")).send().await.is_err());
}
