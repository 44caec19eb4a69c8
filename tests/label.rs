//! `ryolo label` as a fleet user runs it: the real binary on real KITTI frames, in-process and
//! against a real server on loopback; resume, kill -9, shards, unreachable servers.

mod common;
#[path = "common/server.rs"]
mod srv;

use ryolo::api::{Class, DetectResult};
use ryolo::frame::parse_labels;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn bin(a: &common::Assets) -> Command {
    srv::ryolo_bin(a)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ryolo-label-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn run(c: &mut Command) -> (Output, serde_json::Value) {
    let out = c.output().expect("ryolo runs");
    let summary = serde_json::from_slice(&out.stdout).unwrap_or_default();
    (out, summary)
}

/// `run`, killing the child if it has not ended within `limit` (a hang fails the test).
fn run_within(c: &mut Command, limit: Duration) -> (Output, serde_json::Value) {
    let mut child = c
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("ryolo starts");
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            child.kill().unwrap();
            let out = child.wait_with_output().unwrap();
            panic!("ryolo still running after {limit:?}: {}", stderr(&out));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    let summary = serde_json::from_slice(&out.stdout).unwrap_or_default();
    (out, summary)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Every finished frame (JSON present) has all three outputs, each complete and readable;
/// returns the finished ids.
fn check_outputs(a: &common::Assets, out: &Path) -> Vec<String> {
    let mut ids = Vec::new();
    for f in files(&out.join("json")) {
        let id = f
            .strip_suffix(".json")
            .expect("only .json files")
            .to_string();
        let r: DetectResult =
            serde_json::from_slice(&std::fs::read(out.join("json").join(&f)).unwrap())
                .unwrap_or_else(|e| panic!("{f}: {e}"));
        let lines = std::fs::read_to_string(out.join("label_2").join(format!("{id}.txt"))).unwrap();
        let labels = parse_labels(&lines).unwrap_or_else(|e| panic!("{id}: {e}"));
        let detected = r.objects.iter().filter(|o| o.score.is_some()).count();
        assert!(labels.len() <= detected, "{id}: a line per detected object");
        let points = std::fs::read(out.join("labels").join(format!("{id}.label"))).unwrap();
        let scan = std::fs::metadata(a.paths(&id).velodyne).unwrap().len() as usize;
        assert_eq!(points.len(), scan / 16, "{id}: one label byte per point");
        assert!(points.iter().all(|&v| v <= Class::Other.id()));
        ids.push(id);
    }
    ids
}

#[test]
fn labels_frames_in_process_resumes_and_survives_kill() {
    let Some(a) = common::assets() else { return };
    let out = tmp("local");
    let frames = "000008,000142,000001";
    let (o, s) = run(bin(&a)
        .args(["label", "--quiet", "--workers", "2", "--frames", frames])
        .arg("--kitti")
        .arg(&a.kitti)
        .arg("--out")
        .arg(&out));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(s["labelled"], 3, "{s}");
    // The labelling span lies within the run, which also loaded two models: faster per frame.
    let (span, all) = (
        s["labelling_s"].as_f64().unwrap(),
        s["elapsed_s"].as_f64().unwrap(),
    );
    assert!(span > 0.0 && span < all, "{s}");
    let fps = s["labelling_frames_per_s"].as_f64().unwrap();
    assert!((fps - 3.0 / span).abs() < 1e-6 && fps > s["frames_per_s"].as_f64().unwrap());
    assert_eq!(check_outputs(&a, &out), ["000001", "000008", "000142"]);
    assert_eq!(files(&out.join(".tmp")), Vec::<String>::new());

    // The KITTI lines are the detector's cars: most of 000008's labelled cars are there.
    let mine =
        parse_labels(&std::fs::read_to_string(out.join("label_2/000008.txt")).unwrap()).unwrap();
    let gt = a.paths("000008").labels().unwrap();
    let gt_cars: Vec<_> = gt.iter().filter(|g| g.kind == "Car").collect();
    let found = gt_cars
        .iter()
        .filter(|g| {
            mine.iter()
                .any(|m| m.kind == "Car" && common::iou(&m.bbox, &g.bbox) >= 0.5)
        })
        .count();
    assert!(found >= 5, "{found} of {} cars", gt_cars.len());
    // 3D fields: fused cars carry a camera-frame location in front of the camera.
    assert!(mine
        .iter()
        .filter(|m| m.kind == "Car")
        .any(|m| m.location[2] > 2.0 && m.dimensions[2] > 1.0));
    // Points of the nearest car's box carry the car label.
    let labels = std::fs::read(out.join("labels/000008.label")).unwrap();
    let cars = labels.iter().filter(|&&v| v == Class::Car.id()).count();
    assert!(cars > 500, "{cars} car points");

    // A rerun skips every finished frame and rewrites nothing.
    let before = std::fs::metadata(out.join("json/000008.json"))
        .unwrap()
        .modified()
        .unwrap();
    let (o, s) = run(bin(&a)
        .args(["label", "--quiet", "--frames", frames])
        .arg("--kitti")
        .arg(&a.kitti)
        .arg("--out")
        .arg(&out));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        (s["labelled"].as_u64(), s["skipped"].as_u64()),
        (Some(0), Some(3)),
        "{s}"
    );
    let after = std::fs::metadata(out.join("json/000008.json"))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(before, after);

    // kill -9 in the middle of a whole drive: what is there is whole, a rerun finishes it.
    let all = tmp("kill");
    let mut child = bin(&a)
        .args(["label", "--quiet", "--workers", "1"])
        .arg("--kitti")
        .arg(&a.kitti)
        .arg("--out")
        .arg(&all)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while files(&all.join("json")).len() < 3 && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let partial = check_outputs(&a, &all);
    assert!(
        partial.len() >= 3 && partial.len() < 22,
        "{} finished before the kill",
        partial.len()
    );
    let (o, s) = run(bin(&a)
        .args(["label", "--quiet"])
        .arg("--kitti")
        .arg(&a.kitti)
        .arg("--out")
        .arg(&all));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(s["skipped"].as_u64(), Some(partial.len() as u64), "{s}");
    assert_eq!(
        s["labelled"].as_u64(),
        Some(22 - partial.len() as u64),
        "{s}"
    );
    assert_eq!(check_outputs(&a, &all).len(), 22);

    // A frame that fails is reported and the others are labelled; exit code 1.
    let (o, s) = run(bin(&a)
        .args(["label", "--quiet", "--frames", "000008,999999"])
        .arg("--kitti")
        .arg(&a.kitti)
        .arg("--out")
        .arg(&out));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_eq!(s["failed"], 1, "{s}");
    assert!(
        s["failures"][0]["error"]
            .as_str()
            .unwrap()
            .contains("999999.bin"),
        "{s}"
    );
    assert!(stderr(&o).contains("frame 999999 failed"), "{}", stderr(&o));

    for d in [out, all] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn shards_split_a_drive_without_overlap_or_gap() {
    let Some(a) = common::assets() else { return };
    let out = tmp("shards");
    let frames = "000001,000008,000142,000002,000003";
    let mut labelled = 0;
    for i in 0..3 {
        let mut c = bin(&a);
        c.args(["label", "--quiet", "--frames", frames])
            .arg("--kitti")
            .arg(&a.kitti)
            .arg("--out")
            .arg(&out);
        // Shard 2 comes the way a Kubernetes Indexed Job gives it.
        if i == 2 {
            c.args(["--shards", "3"]).env("JOB_COMPLETION_INDEX", "2");
        } else {
            c.arg("--shard").arg(format!("{i}/3"));
        }
        let (o, s) = run(&mut c);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_eq!(s["skipped"], 0, "shards overlap: {s}");
        labelled += s["labelled"].as_u64().unwrap();
        assert!(out.join(format!("summary-{i}-of-3.json")).is_file());
    }
    assert_eq!(labelled, 5);
    assert_eq!(check_outputs(&a, &out).len(), 5);

    // Setup errors exit 2 with the reason.
    for args in [
        vec!["--shard", "3/3"],
        vec!["--shards", "2"],
        vec!["--frames", "000001,000001"],
    ] {
        let (o, _) = run(bin(&a)
            .arg("label")
            .args(&args)
            .arg("--kitti")
            .arg(&a.kitti)
            .arg("--out")
            .arg(&out));
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.contains("shard") || e.contains("JOB_COMPLETION_INDEX") || e.contains("listed twice"),
            "{args:?}: {e}"
        );
    }
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn labels_on_servers_over_grpc_streams() {
    let Some(a) = common::assets() else { return };
    let rt = tokio::runtime::Runtime::new().unwrap();
    let server = rt.block_on(srv::start(&a, 2, 4, 32 << 20));
    let grpc = server.grpc.clone();
    let frames = "000001,000008,000142,000002";
    let remote = tmp("remote");
    // One server is down: its lane gives up, the live one labels every frame.
    let (o, s) = run(bin(&a)
        .args([
            "label",
            "--log-json",
            "--retries",
            "2",
            "--backoff-ms",
            "20",
            "--frames",
            frames,
        ])
        .args(["--server", "http://127.0.0.1:1", "--server", &grpc])
        .arg("--kitti")
        .arg(&a.kitti)
        .arg("--out")
        .arg(&remote));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(s["labelled"], 4, "{s}");
    let log: Vec<serde_json::Value> = stderr(&o)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .filter(|v: &serde_json::Value| v.get("frame").is_some())
        .collect();
    assert_eq!(log.len(), 4, "a JSON log line per frame: {}", stderr(&o));
    assert!(log.iter().all(|v| v["status"] == "labelled"));

    // The same frames in-process give the same labels.
    let local = tmp("remote-local");
    let (o, _) = run(bin(&a)
        .args(["label", "--quiet", "--frames", frames])
        .arg("--kitti")
        .arg(&a.kitti)
        .arg("--out")
        .arg(&local));
    assert!(o.status.success(), "{}", stderr(&o));
    for id in check_outputs(&a, &remote) {
        for f in [format!("labels/{id}.label"), format!("label_2/{id}.txt")] {
            assert_eq!(
                std::fs::read(remote.join(&f)).unwrap(),
                std::fs::read(local.join(&f)).unwrap(),
                "{f}"
            );
        }
    }

    // No server reachable: every frame fails with the reason, exit 1, no hang.
    let dead = tmp("dead");
    let t0 = Instant::now();
    let (o, s) = run(bin(&a)
        .args([
            "label",
            "--quiet",
            "--retries",
            "1",
            "--backoff-ms",
            "10",
            "--frames",
            frames,
        ])
        .args(["--server", "http://127.0.0.1:1"])
        .arg("--kitti")
        .arg(&a.kitti)
        .arg("--out")
        .arg(&dead));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_eq!(s["failed"], 4, "{s}");
    assert!(
        s["failures"][0]["error"]
            .as_str()
            .unwrap()
            .contains("no server"),
        "{s}"
    );
    assert!(t0.elapsed() < Duration::from_secs(20));

    rt.block_on(server.stop());
    for d in [remote, local, dead] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// Serves a fake gRPC peer on a loopback port of `rt` (frames up to 64 MiB each way); its URL.
fn serve_peer(
    rt: &tokio::runtime::Runtime,
    peer: impl ryolo::proto::ryolo_server::Ryolo,
) -> String {
    let listener = rt
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let svc = ryolo::proto::ryolo_server::RyoloServer::new(peer)
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20);
    rt.spawn(
        tonic::transport::Server::builder()
            .add_service(svc)
            .serve_with_incoming(tonic::transport::server::TcpIncoming::from(listener)),
    );
    url
}

/// A gRPC peer that answers each stream's first frame (from a real server) and then ends the
/// stream, as a proxy that closes streams does.
struct OneFramePerStream {
    upstream: String,
}

type Answers = std::pin::Pin<
    Box<dyn futures::Stream<Item = Result<ryolo::proto::DetectResponse, tonic::Status>> + Send>,
>;

async fn forward(
    upstream: String,
    req: ryolo::proto::DetectRequest,
) -> Result<ryolo::proto::DetectResponse, tonic::Status> {
    let mut c = ryolo::proto::ryolo_client::RyoloClient::connect(upstream)
        .await
        .map_err(|e| tonic::Status::unavailable(e.to_string()))?
        .max_decoding_message_size(64 << 20);
    Ok(c.detect(req).await?.into_inner())
}

#[tonic::async_trait]
impl ryolo::proto::ryolo_server::Ryolo for OneFramePerStream {
    async fn detect(
        &self,
        r: tonic::Request<ryolo::proto::DetectRequest>,
    ) -> Result<tonic::Response<ryolo::proto::DetectResponse>, tonic::Status> {
        let answer = forward(self.upstream.clone(), r.into_inner()).await?;
        Ok(tonic::Response::new(answer))
    }

    type DetectStreamStream = Answers;

    async fn detect_stream(
        &self,
        r: tonic::Request<tonic::Streaming<ryolo::proto::DetectRequest>>,
    ) -> Result<tonic::Response<Answers>, tonic::Status> {
        let mut inbound = r.into_inner();
        let upstream = self.upstream.clone();
        let one = futures::stream::once(async move {
            let first = inbound.message().await?;
            let first = first.ok_or_else(|| tonic::Status::invalid_argument("no frame"))?;
            forward(upstream, first).await
        });
        Ok(tonic::Response::new(Box::pin(one)))
    }
}

/// Behind a proxy that ends every stream after one frame, the labeller reconnects each time
/// and labels all four frames with `--retries 1`: the count of broken streams before a server
/// is given up is of breaks in a row, and a stream that labelled frames starts it again.
#[test]
fn streams_that_end_after_each_frame_are_reconnected() {
    let Some(a) = common::assets() else { return };
    let rt = tokio::runtime::Runtime::new().unwrap();
    let server = rt.block_on(srv::start(&a, 2, 4, 32 << 20));
    let proxy = serve_peer(
        &rt,
        OneFramePerStream {
            upstream: server.grpc.clone(),
        },
    );
    let out = tmp("one-frame-streams");
    let (o, s) = run_within(
        bin(&a)
            .args(["label", "--quiet", "--retries", "1", "--backoff-ms", "10"])
            .args(["--depth", "1", "--frames", "000001,000008,000142,000002"])
            .args(["--server", &proxy])
            .arg("--kitti")
            .arg(&a.kitti)
            .arg("--out")
            .arg(&out),
        Duration::from_secs(60),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(s["labelled"], 4, "{s}");
    assert_eq!(check_outputs(&a, &out).len(), 4);
    rt.block_on(server.stop());
    std::fs::remove_dir_all(out).unwrap();
}

/// A gRPC peer that answers every frame of a stream under another frame's id.
struct WrongFrameIds;

#[tonic::async_trait]
impl ryolo::proto::ryolo_server::Ryolo for WrongFrameIds {
    async fn detect(
        &self,
        _: tonic::Request<ryolo::proto::DetectRequest>,
    ) -> Result<tonic::Response<ryolo::proto::DetectResponse>, tonic::Status> {
        Err(tonic::Status::unimplemented("streams only"))
    }

    type DetectStreamStream = Answers;

    async fn detect_stream(
        &self,
        r: tonic::Request<tonic::Streaming<ryolo::proto::DetectRequest>>,
    ) -> Result<tonic::Response<Answers>, tonic::Status> {
        use futures::StreamExt;
        let answers = r.into_inner().map(|m| {
            m.map(|req| ryolo::proto::DetectResponse {
                frame_id: format!("{}-not", req.frame_id),
                ..Default::default()
            })
        });
        Ok(tonic::Response::new(Box::pin(answers)))
    }
}

/// A server that answers out of order is given up after `--retries` broken streams, and every
/// frame it held fails with why: none is lost and the run ends (exit 1, not a hang).
#[test]
fn a_server_answering_for_the_wrong_frame_fails_its_frames_not_hangs() {
    let Some(a) = common::assets() else { return };
    let rt = tokio::runtime::Runtime::new().unwrap();
    let url = serve_peer(&rt, WrongFrameIds);
    let out = tmp("wrong-ids");
    let (o, s) = run_within(
        bin(&a)
            .args(["label", "--quiet", "--retries", "1", "--backoff-ms", "10"])
            .args(["--depth", "2", "--frames", "000001,000008,000142"])
            .args(["--server", &url])
            .arg("--kitti")
            .arg(&a.kitti)
            .arg("--out")
            .arg(&out),
        Duration::from_secs(60),
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_eq!(
        (&s["labelled"], &s["failed"]),
        (&0.into(), &3.into()),
        "{s}"
    );
    assert!(stderr(&o).contains("while"), "{}", stderr(&o));
    std::fs::remove_dir_all(out).unwrap();
}

/// A gRPC peer that forwards each stream's frames to a real server and drops the last point
/// label of each answer.
struct ShortLabels {
    upstream: String,
}

#[tonic::async_trait]
impl ryolo::proto::ryolo_server::Ryolo for ShortLabels {
    async fn detect(
        &self,
        _: tonic::Request<ryolo::proto::DetectRequest>,
    ) -> Result<tonic::Response<ryolo::proto::DetectResponse>, tonic::Status> {
        Err(tonic::Status::unimplemented("streams only"))
    }

    type DetectStreamStream = Answers;

    async fn detect_stream(
        &self,
        r: tonic::Request<tonic::Streaming<ryolo::proto::DetectRequest>>,
    ) -> Result<tonic::Response<Answers>, tonic::Status> {
        use futures::StreamExt;
        let upstream = self.upstream.clone();
        let answers = r.into_inner().then(move |m| {
            let upstream = upstream.clone();
            async move {
                let mut a = forward(upstream, m?).await?;
                a.point_labels
                    .truncate(a.point_labels.len().saturating_sub(1));
                Ok(a)
            }
        });
        Ok(tonic::Response::new(Box::pin(answers)))
    }
}

/// Point labels that do not line up with the scan sent fail the frame, naming the counts; no
/// label file is written for it.
#[test]
fn an_answer_with_a_label_short_fails_the_frame() {
    let Some(a) = common::assets() else { return };
    let rt = tokio::runtime::Runtime::new().unwrap();
    let server = rt.block_on(srv::start(&a, 1, 4, 32 << 20));
    let url = serve_peer(
        &rt,
        ShortLabels {
            upstream: server.grpc.clone(),
        },
    );
    let out = tmp("short-labels");
    let (o, s) = run_within(
        bin(&a)
            .args(["label", "--quiet", "--frames", "000008", "--server", &url])
            .arg("--kitti")
            .arg(&a.kitti)
            .arg("--out")
            .arg(&out),
        Duration::from_secs(60),
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_eq!(
        (&s["labelled"], &s["failed"]),
        (&0.into(), &1.into()),
        "{s}"
    );
    let points = std::fs::metadata(a.kitti.join("training/velodyne/000008.bin"))
        .unwrap()
        .len()
        / 16;
    let why = format!("{} point labels for a scan of {points} points", points - 1);
    assert!(stderr(&o).contains(&why), "{}", stderr(&o));
    assert!(!out.join("label_2/000008.txt").exists());
    rt.block_on(server.stop());
    std::fs::remove_dir_all(out).unwrap();
}

/// A stray huge file where a scan should be (sparse, 100 GiB) is refused from its size: the
/// frame fails at once naming the limit, nothing is read or allocated, and the next frame is
/// labelled.
#[test]
fn a_huge_scan_file_fails_its_frame_from_its_size() {
    let Some(a) = common::assets() else { return };
    let dir = tmp("huge-scan");
    std::fs::create_dir_all(&dir).unwrap();
    let t = a.kitti.join("training");
    let huge = dir.join("huge.bin");
    std::fs::File::create(&huge)
        .unwrap()
        .set_len(100 << 30)
        .unwrap();
    let (image, calib) = (t.join("image_2/000008.png"), t.join("calib/000008.txt"));
    let list = dir.join("frames.txt");
    let line = |p: &Path| format!("{} {} {}\n", p.display(), image.display(), calib.display());
    std::fs::write(&list, line(&huge) + &line(&t.join("velodyne/000008.bin"))).unwrap();
    let out = dir.join("out");
    let (o, s) = run_within(
        bin(&a)
            .args(["label", "--quiet", "--workers", "1"])
            .arg("--frames-file")
            .arg(&list)
            .arg("--out")
            .arg(&out),
        Duration::from_secs(60),
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_eq!(
        (&s["labelled"], &s["failed"]),
        (&1.into(), &1.into()),
        "{s}"
    );
    let why = format!("is {} bytes (limit {})", 100u64 << 30, 1_000_000 * 16);
    assert!(stderr(&o).contains(&why), "{}", stderr(&o));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_full_disk_stops_the_run_with_one_error_and_a_rerun_resumes() {
    let Some(a) = common::assets() else { return };
    let out = tmp("full");
    std::fs::create_dir_all(&out).unwrap();
    // A 1 MiB filesystem holds the outputs of a few frames of the 22 (needs root, as the
    // machines and CI run).
    let mount = |opts: &str| {
        Command::new("mount")
            .args(["-t", "tmpfs", "-o", opts, "tmpfs"])
            .arg(&out)
            .status()
            .is_ok_and(|s| s.success())
    };
    if !mount("size=1m") {
        eprintln!("SKIPPED: cannot mount a small tmpfs here (not root)");
        return;
    }
    let label = || {
        let mut c = bin(&a);
        c.args(["label", "--quiet", "--workers", "1", "--kitti"])
            .arg(&a.kitti)
            .arg("--out")
            .arg(&out);
        c
    };
    let (o, _) = run_within(&mut label(), Duration::from_secs(300));
    let err = stderr(&o);
    let done = files(&out.join("json")).len();
    let left = files(&out.join(".tmp"));
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.matches("output folder is full").count(), 1, "{err}");
    assert!(err.contains(&out.display().to_string()), "{err}");
    assert!(done > 0 && done < 22, "{done} frames fit");
    assert_eq!(left, Vec::<String>::new(), "no temp file left");
    // Space freed (the filesystem grown): the rerun labels the rest, each frame once.
    let grown = Command::new("mount")
        .args(["-o", "remount,size=16m"])
        .arg(&out)
        .status()
        .is_ok_and(|s| s.success());
    assert!(grown);
    let (o, s) = run_within(&mut label(), Duration::from_secs(300));
    let _ = Command::new("umount").arg(&out).status();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(s["skipped"], done, "{s}");
    assert_eq!(s["labelled"], 22 - done, "{s}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_gated_baseline_is_a_label_mode() {
    let Some(a) = common::assets() else { return };
    let sources = |mode: &str| -> Vec<String> {
        let out = tmp(&format!("mode-{}", mode.replace('+', "-")));
        let (o, s) = run(bin(&a)
            .args(["label", "--quiet", "--frames", "000008", "--mode", mode])
            .arg("--kitti")
            .arg(&a.kitti)
            .arg("--out")
            .arg(&out));
        assert!(o.status.success(), "{mode}: {}", stderr(&o));
        assert_eq!(s["labelled"], 1, "{s}");
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("json/000008.json")).unwrap()).unwrap();
        let _ = std::fs::remove_dir_all(&out);
        r["objects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|o| o["source"].as_str().unwrap().to_string())
            .collect()
    };
    // Gated, every object has LiDAR support; ungated, the camera alone writes some.
    let gated = sources("full-native+gate");
    assert!(
        !gated.is_empty() && gated.iter().all(|s| s != "camera"),
        "{gated:?}"
    );
    assert!(sources("full-native").iter().any(|s| s == "camera"));
    let (o, _) = run(bin(&a).args(["label", "--mode", "full+x", "--frames", "000008"]));
    assert!(!o.status.success() && stderr(&o).contains("+gate or +nogate"));
}
