//! The memory budget, tested: `ryolo serve` as deployed (2 workers, queue 16, default limits)
//! takes the worst requests it allows and a flood of maximal uploads at once, answers each
//! in time, and its resident memory stays under the Kubernetes limit (1 GiB,
//! deploy/k8s/deployment.yaml).

mod common;
#[path = "common/server.rs"]
mod srv;

use reqwest::multipart::{Form, Part};
use std::time::{Duration, Instant};

/// The pod's memory limit in deploy/k8s/deployment.yaml.
const POD_LIMIT: u64 = 1 << 30;

/// `VmRSS` or `VmHWM` (peak) of a process, in bytes.
fn status_bytes(pid: u32, key: &str) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    s.lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn worst_requests_and_an_upload_flood_stay_under_the_pod_limit() {
    let Some(a) = common::assets() else { return };
    if !std::path::Path::new("/proc/self/status").exists() {
        eprintln!("skipped: needs /proc to read resident memory");
        return;
    }
    let (mut child, http) = srv::spawn_serve(&a, &["--workers", "2", "--queue", "16"]).await;
    let pid = child.id();
    let info = srv::info_json(&http).await;
    let limits = &info["limits"];
    let max_pixels = limits["max_image_pixels"].as_u64().unwrap();
    let max_body = limits["max_body_bytes"].as_u64().unwrap() as usize;
    let min_threshold = limits["min_score_threshold"].as_f64().unwrap();
    let ready_rss = status_bytes(pid, "VmRSS:");

    // The worst single request: the largest image allowed, one grey colour (every anchor
    // scores alike), full native resolution, the lowest threshold allowed.
    let side = (max_pixels as f64).sqrt() as u32;
    let grey = image::RgbImage::from_pixel(side, side, image::Rgb([128, 128, 128]));
    let mut png = Vec::new();
    grey.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let (points, _, calib) = a.bytes("000008");
    let options = format!(r#"{{"mode":"full-native","score_threshold":{min_threshold}}}"#);
    let worst = || {
        Form::new()
            .part("points", Part::bytes(points.clone()))
            .part("image", Part::bytes(png.clone()))
            .part("calib", Part::text(calib.clone()))
            .part("options", Part::text(options.clone()))
    };
    // A flood: 40 uploads of the largest body allowed, all at once: a points part just under
    // the body limit, read whole, then refused (more points than allowed) or turned away.
    let (_, small_png, _) = a.bytes("000008");
    let flood_points = vec![7u8; (max_body - small_png.len() - 8192) / 16 * 16];
    let url = format!("{http}/v1/detect");
    let mut calls = Vec::new();
    for i in 0..44 {
        let form = if i < 4 {
            worst()
        } else {
            Form::new()
                .part("points", Part::bytes(flood_points.clone()))
                .part("image", Part::bytes(small_png.clone()))
                .part("calib", Part::text(calib.clone()))
        };
        let (c, url) = (reqwest::Client::new(), url.clone());
        calls.push(tokio::spawn(async move {
            let t0 = Instant::now();
            let r = c
                .post(url)
                .timeout(Duration::from_secs(120))
                .multipart(form)
                .send()
                .await;
            let status = match r {
                Ok(r) => r.status().as_u16(),
                Err(e) => panic!("upload {i}: {e}"),
            };
            (i, status, t0.elapsed())
        }));
    }
    let mut statuses = std::collections::BTreeMap::new();
    for call in calls {
        let (i, status, took) = call.await.unwrap();
        if i < 4 {
            // Two at a time on the two workers, both at most a few seconds each.
            assert_eq!(status, 200, "worst request {i}");
        } else {
            assert!(
                [413, 429, 503].contains(&status),
                "flood upload {i}: {status} (too many points, queue full, or busy)"
            );
        }
        assert!(took < Duration::from_secs(60), "request {i} took {took:?}");
        *statuses.entry(status).or_insert(0) += 1;
    }
    let peak = status_bytes(pid, "VmHWM:");
    let after = status_bytes(pid, "VmRSS:");
    eprintln!(
        "resident: ready {} MiB, peak {} MiB, after {} MiB; statuses {statuses:?}",
        ready_rss >> 20,
        peak >> 20,
        after >> 20
    );
    assert!(
        statuses.get(&503).copied().unwrap_or(0) > 0,
        "the in-flight budget turned some uploads away"
    );
    assert!(
        peak < POD_LIMIT,
        "peak resident {} MiB is over the pod limit",
        peak >> 20
    );
    // Still serving.
    srv::detect_ok(&a, &http).await;
    let _ = child.kill();
    let _ = child.wait();
}

/// Waits (up to a minute, the throughput issue's bound: on a loaded 2-core runner the queued
/// calls and the idle trim took longer than 10 s) for the resident size of `pid` to fall to
/// `limit`; returns the last read.
async fn settles_to(pid: u32, limit: u64) -> u64 {
    let t0 = std::time::Instant::now();
    let mut rss = status_bytes(pid, "VmRSS:");
    while rss > limit && t0.elapsed() < Duration::from_secs(60) {
        tokio::time::sleep(Duration::from_millis(200)).await;
        rss = status_bytes(pid, "VmRSS:");
    }
    rss
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn memory_a_burst_took_comes_back_when_idle() {
    let Some(a) = common::assets() else { return };
    if status_bytes(std::process::id(), "VmRSS:") == 0 {
        eprintln!("skipped: needs /proc to read resident memory");
        return;
    }
    let (mut child, http, grpc) =
        srv::spawn_serve_both(&a, &["--workers", "2", "--queue", "16"]).await;
    let pid = child.id();
    srv::detect_ok(&a, &http).await;
    let first = status_bytes(pid, "VmRSS:");
    // 150 calls at once on one gRPC channel: most are refused, each held its 2.7 MB message.
    let ch = tonic::transport::Channel::from_shared(grpc)
        .unwrap()
        .connect()
        .await
        .unwrap();
    let (p, i, c) = a.bytes("000008");
    let calls: Vec<_> = (0..150)
        .map(|_| {
            let mut g = ryolo::proto::ryolo_client::RyoloClient::new(ch.clone())
                .max_decoding_message_size(64 << 20);
            let req = ryolo::proto::DetectRequest {
                points: p.clone(),
                image: i.clone(),
                calib: c.clone(),
                ..Default::default()
            };
            tokio::spawn(async move { g.detect(req).await.map(|_| ()).map_err(|s| s.code()) })
        })
        .collect();
    let mut ok = 0;
    for call in calls {
        ok += usize::from(call.await.unwrap().is_ok());
    }
    let burst = status_bytes(pid, "VmHWM:");
    // The connection's buffers go with it.
    drop(ch);
    let idle = settles_to(pid, first * 3 / 2).await;
    eprintln!(
        "resident: after the first request {} MiB, burst peak {} MiB, idle after {} MiB; {ok} of 150 answered",
        first >> 20,
        burst >> 20,
        idle >> 20
    );
    assert!(ok > 0);
    assert!(
        idle <= first * 3 / 2,
        "idle {} MiB, over 1.5x the {} MiB after the first request",
        idle >> 20,
        first >> 20
    );
    let _ = child.kill();
    let _ = child.wait();
}
