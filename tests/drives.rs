//! Drives as fleets record them: the real KITTI raw drive in `../shared/data/kitti-raw` (its
//! own calibration pair), a tracking sequence laid out from object frames, labelling a whole
//! drive with the real binary (kill -9 and resume, shards across two drives, renders), and the
//! raw calibration pair over HTTP and gRPC against a real server.

mod common;
#[path = "common/server.rs"]
mod srv;

use ryolo::api::{Class, DetectResult, Look, Mode, Options, Source};
use ryolo::frame::{discover, find_frame, Layout, Limits};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const DRIVE: &str = "2011_09_26_drive_sfnd_sync";

/// `../shared/data/kitti-raw/2011_09_26`, beside the object frames.
fn raw_date(a: &common::Assets) -> Option<PathBuf> {
    let d = a.kitti.parent()?.join("kitti-raw/2011_09_26");
    if d.is_dir() {
        Some(d)
    } else {
        common::missing(&format!("{} missing", d.display()));
        None
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ryolo-drives-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn bin(a: &common::Assets) -> Command {
    srv::ryolo_bin(a)
}

fn count(dir: &Path, ext: &str) -> usize {
    std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .filter(|e| e.path().extension().is_some_and(|x| x == ext))
                .count()
        })
        .unwrap_or(0)
}

fn in_view_share(r: &DetectResult) -> f32 {
    r.segmentation.points_in_view as f32 / r.segmentation.points as f32
}

#[test]
fn raw_drive_projects_and_finds_road_users() {
    let Some(a) = common::assets() else { return };
    let Some(date) = raw_date(&a) else { return };
    let drives = discover(&date).unwrap();
    assert_eq!(drives.len(), 1);
    let d = &drives[0];
    assert_eq!((d.name.as_str(), d.layout), (DRIVE, Layout::RawDate));
    let names: Vec<String> = (0..20).map(|k| format!("{k:010}")).collect();
    assert_eq!(
        d.frames.iter().map(|f| f.name.clone()).collect::<Vec<_>>(),
        names,
        "recording order"
    );
    // The drive folder alone finds the calibration in its parent.
    let alone = discover(&date.join(DRIVE)).unwrap();
    assert_eq!(alone[0].frames, d.frames);
    assert_eq!(alone[0].layout, Layout::RawDrive);

    let mut p = a.pipeline();
    let opts = Options::default();
    // The object frames' share of points in the camera's view, with their own calibrations:
    // the raw calibration must put about as many of a scan's points into the image.
    let mut object = Vec::new();
    for id in ryolo::frame::kitti_frame_ids(&a.kitti).unwrap() {
        let f = a.paths(&id).load(&Limits::default()).unwrap();
        object.push(in_view_share(&p.run(&f, &opts).unwrap().result));
    }
    let lo = object.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = object.iter().copied().fold(0.0, f32::max);
    let mut with_road_users = 0;
    for f in &d.frames {
        let frame = f.load(&Limits::default()).unwrap();
        let r = p.run(&frame, &opts).unwrap().result;
        let share = in_view_share(&r);
        assert!(
            share >= 0.8 * lo && share <= 1.25 * hi,
            "{}: {share:.3} of the points in view; object frames {lo:.3}..{hi:.3}",
            f.name
        );
        let fused_road_user = r
            .objects
            .iter()
            .any(|o| matches!(o.class_id, Class::Car | Class::Truck) && o.source == Source::Fused);
        with_road_users += fused_road_user as usize;
    }
    assert!(
        with_road_users >= 10,
        "a fused car or truck on {with_road_users} of 20 frames"
    );
}

/// The raw drive's frames that show a silver car 4 m ahead on the left, cut by the image's
/// left edge (seen in the images; its cluster is 4 m away) ...
const SILVER_CAR_FRAMES: [usize; 5] = [11, 12, 15, 17, 18];

/// ... and that car among a frame's objects: a car box from the left edge, under 6 m away.
fn is_the_silver_car(o: &ryolo::api::Object) -> bool {
    o.class_id == Class::Car && o.box_2d.x1 < 5.0 && o.distance_m.is_some_and(|d| d < 6.0)
}

/// In `SILVER_CAR_FRAMES`, with the ground
/// climbing from the seed over a full `ground_max_gap_m` (`ground_seed_gap_m` 5, as before
/// that parameter) and a face only from a 0.3 m rise (`ground_face_height_m`, as before session
/// 25) its underside is ground, the car floats, and too low and cut to look like a whole road
/// user it is the first the pixel budget leaves out of the regions: the coarse look at the
/// left-out near ROIs is what names it a car. (With the default seed gap or face rise it stands
/// on the road and is found either way.)
#[test]
fn a_near_car_the_budget_leaves_out_is_seen_coarsely() {
    let Some(a) = common::assets() else { return };
    let Some(date) = raw_date(&a) else { return };
    let drive = &discover(&date).unwrap()[0];
    let mut on = ryolo::pipeline::Config::default();
    on.segment.ground_seed_gap_m = on.segment.ground_max_gap_m;
    on.segment.ground_face_height_m = 0.3;
    let mut off = on.clone();
    // No coarse look at all: neither for the ROIs the budget left out nor for the near ROIs
    // split from a mixed region (frame 18's car is one of those).
    off.regions.coarse_pixel_budget = 0.0;
    off.regions.split_mixed = false;
    let mut on = ryolo::pipeline::Pipeline::load(&a.yolox(), on).unwrap();
    let mut off = ryolo::pipeline::Pipeline::load(&a.yolox(), off).unwrap();
    let near_left_car = |r: &DetectResult| {
        r.objects
            .iter()
            .any(|o| is_the_silver_car(o) && o.score.is_some_and(|s| s >= 0.5))
    };
    for k in SILVER_CAR_FRAMES {
        let f = drive.frames[k].load(&Limits::default()).unwrap();
        let with = on.run(&f, &Options::default()).unwrap().result;
        assert!(near_left_car(&with), "frame {k}: {:?}", with.objects);
        let without = off.run(&f, &Options::default()).unwrap().result;
        assert!(
            !near_left_car(&without),
            "frame {k} without the coarse look"
        );
        let coarse = |r: &DetectResult| r.regions.iter().any(|g| g.look == Look::Coarse);
        assert!(coarse(&with) && !coarse(&without), "frame {k}");
    }
}

/// A tanker truck passes 4 m to the right in frames 5-18; its box reaches the image's top
/// row, which at 4 m lies 2.6 m above the road (`P2`: rows 0-173 above the centre, f 721 px):
/// nothing that tall is a car, whatever the detector calls it, so a "car" there is
/// contradicted: its score is the camera's less `fuse.contradict_logit` (3) in log-odds.
#[test]
fn a_car_rising_past_the_image_top_within_6_m_is_contradicted() {
    let Some(a) = common::assets() else { return };
    let Some(date) = raw_date(&a) else { return };
    let drive = &discover(&date).unwrap()[0];
    let mut p = a.pipeline();
    // At a low threshold the demoted ones stay in the result.
    let opts = Options {
        score_threshold: 0.05,
        ..Options::default()
    };
    let mut near_tall = 0;
    for f in &drive.frames {
        let r = p.run(&f.load(&Limits::default()).unwrap(), &opts).unwrap();
        for o in &r.result.objects {
            if o.box_2d.y1 <= 4.0 && o.distance_m.is_some_and(|d| d < 6.0) {
                near_tall += 1;
                if o.class_id == Class::Car {
                    let c = o.camera_score.unwrap();
                    let demoted = 1.0 / (1.0 + (-((c / (1.0 - c)).ln() - 3.0)).exp());
                    let s = o.score.unwrap();
                    assert!((s - demoted).abs() < 1e-3, "{}: {o:?}", f.name);
                }
            }
        }
    }
    assert!(
        near_tall >= 10,
        "{near_tall} objects reach the top row within 6 m"
    );
}

/// Near vehicles stand on the road: the road beside the sensor lies `sensor_height_m` (KITTI's
/// 1.73 m) under it on this flat street, so a car's or truck's 3D box within 12 m starts within
/// 0.2 m of that. Where a vehicle beside the sensor hides the near road (the parked car on the
/// left, the tanker passing on the right), the first return in view is its underside; taken for
/// ground, the vehicle floated 0.4-0.8 m up (frames 5-8, 11-12, 15 and 17-19).
#[test]
fn near_vehicles_stand_on_the_road() {
    let Some(a) = common::assets() else { return };
    let Some(date) = raw_date(&a) else { return };
    let drive = &discover(&date).unwrap()[0];
    let mut p = a.pipeline();
    let mut seen = 0;
    for f in &drive.frames {
        let r = p.run(&f.load(&Limits::default()).unwrap(), &Options::default());
        for o in &r.unwrap().result.objects {
            let Some(b) = &o.box_3d else { continue };
            let near = b.center[0].hypot(b.center[1]) < 12.0;
            if !(near && o.num_points >= 300 && matches!(o.class_id, Class::Car | Class::Truck)) {
                continue;
            }
            seen += 1;
            let bottom = b.center[2] - b.size[2] / 2.0;
            assert!((bottom + 1.73).abs() < 0.2, "{}: {o:?}", f.name);
        }
    }
    assert!(seen >= 40, "{seen} near vehicles in 20 frames");
}

/// The silver car 4 m ahead on the left that the image's left edge cuts (`SILVER_CAR_FRAMES`,
/// the coarse-look test above): the camera sees its bonnet, under its roof line, while the scan
/// holds the whole car. Boxed from the scan as well, it stands as tall as a car (1.4 m or
/// more; from the seen part alone 1.20-1.27 m).
#[test]
fn the_car_the_left_edge_cuts_is_as_tall_as_a_car() {
    let Some(a) = common::assets() else { return };
    let Some(date) = raw_date(&a) else { return };
    let drive = &discover(&date).unwrap()[0];
    let mut p = a.pipeline();
    for k in SILVER_CAR_FRAMES {
        let f = drive.frames[k].load(&Limits::default()).unwrap();
        let r = p.run(&f, &Options::default()).unwrap().result;
        let car = r
            .objects
            .iter()
            .find(|o| is_the_silver_car(o))
            .unwrap_or_else(|| panic!("frame {k}: the cut car ({:?})", r.objects));
        let b = car.box_3d.as_ref().unwrap();
        assert!(b.size[2] >= 1.4, "frame {k}: {b:?}");
    }
}

/// A tracking sequence (`velodyne/0000/`, `image_02/0000/`, `calib/0000.txt` with `R_rect` and
/// `Tr_velo_cam` without colons, as the devkit writes them) made of an object frame gives
/// that frame's result.
#[test]
fn tracking_sequence_gives_the_object_frames_result() {
    let Some(a) = common::assets() else { return };
    let root = tmp("tracking");
    let src = a.paths("000008");
    for d in ["velodyne/0000", "image_02/0000", "calib"] {
        std::fs::create_dir_all(root.join(d)).unwrap();
    }
    for k in ["000000", "000001"] {
        std::os::unix::fs::symlink(&src.velodyne, root.join(format!("velodyne/0000/{k}.bin")))
            .unwrap();
        std::os::unix::fs::symlink(&src.image, root.join(format!("image_02/0000/{k}.png")))
            .unwrap();
    }
    let object = std::fs::read_to_string(&src.calib).unwrap();
    let tracking: String = object
        .lines()
        .map(|l| {
            if let Some(v) = l.strip_prefix("R0_rect: ") {
                format!("R_rect {v}\n")
            } else if let Some(v) = l.strip_prefix("Tr_velo_to_cam: ") {
                format!("Tr_velo_cam {v}\n")
            } else if let Some(v) = l.strip_prefix("Tr_imu_to_velo: ") {
                format!("Tr_imu_velo {v}\n")
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    assert!(!tracking.contains("R_rect:") && tracking.contains("R_rect "));
    std::fs::write(root.join("calib/0000.txt"), tracking).unwrap();

    let drives = discover(&root).unwrap();
    assert_eq!(drives.len(), 1);
    assert_eq!(
        (drives[0].name.as_str(), drives[0].layout),
        ("0000", Layout::Tracking)
    );
    let (_, files) = find_frame(&drives, "0000/000001").unwrap();
    assert_eq!(files.oxts, None, "no oxts/ folder");
    // With `oxts/0000.txt`, frame 000001 is its second line, the calibration its IMU's.
    std::fs::create_dir_all(root.join("oxts")).unwrap();
    std::fs::write(
        root.join("oxts/0000.txt"),
        "49.0 8.4 113 0 0 0.1\n49.00001 8.4 113 0 0 0.2\n",
    )
    .unwrap();
    let with = discover(&root).unwrap();
    let (_, f1) = find_frame(&with, "0000/000001").unwrap();
    let r = f1.oxts.as_ref().expect("an OXTS record");
    assert_eq!((r.line, &r.imu_to_velo), (1, &root.join("calib/0000.txt")));
    assert_eq!(ryolo::frame::read_records(&[r]).unwrap()[0].yaw, 0.2);
    let calib = std::fs::read_to_string(&r.imu_to_velo).unwrap();
    ryolo::frame::parse_imu_to_velo(&calib, "calib/0000.txt").unwrap();
    let mut p = a.pipeline();
    let opts = Options {
        mode: Mode::Ryolo,
        point_labels: true,
        ..Options::default()
    };
    let got = p
        .run(&files.load(&Limits::default()).unwrap(), &opts)
        .unwrap();
    let want = p
        .run(&src.load(&Limits::default()).unwrap(), &opts)
        .unwrap();
    assert_eq!(got.result.objects, want.result.objects);
    assert_eq!(got.labels, want.labels);
    assert!(find_frame(&drives, "000002").is_err());
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn labels_a_raw_drive_resumes_after_kill_and_renders() {
    let Some(a) = common::assets() else { return };
    let Some(date) = raw_date(&a) else { return };
    let out = tmp("label");
    let drive_out = out.join(DRIVE);
    let label = |extra: &[&str]| {
        let mut c = bin(&a);
        c.args(["label", "--quiet", "--render-every", "5"])
            .args(extra)
            .arg("--input")
            .arg(&date)
            .arg("--out")
            .arg(&out);
        c
    };
    let mut child = label(&["--workers", "1"])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while count(&drive_out.join("json"), "json") < 3 && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let partial = count(&drive_out.join("json"), "json");
    assert!(
        (3..20).contains(&partial),
        "{partial} finished before the kill"
    );

    let o = label(&[]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["skipped"].as_u64(), Some(partial as u64), "{s}");
    assert_eq!(s["labelled"].as_u64(), Some(20 - partial as u64), "{s}");
    let part = &s["drives"][DRIVE];
    assert_eq!(part["frames"], 20, "{s}");
    assert!(part["objects"]["car"].as_u64().unwrap_or(0) > 0, "{s}");
    // Each frame once, under its own name, with all three outputs.
    for k in 0..20 {
        let name = format!("{k:010}");
        for (dir, ext) in [("json", "json"), ("label_2", "txt"), ("labels", "label")] {
            assert!(
                drive_out.join(dir).join(format!("{name}.{ext}")).is_file(),
                "{dir}/{name}.{ext}"
            );
        }
    }
    assert_eq!(count(&drive_out.join("json"), "json"), 20);
    let labels = std::fs::read(drive_out.join("labels/0000000007.label")).unwrap();
    let scan = std::fs::metadata(date.join(DRIVE).join("velodyne_points/data/0000000007.bin"))
        .unwrap()
        .len();
    assert_eq!(labels.len() as u64, scan / 16, "one label per point");
    // Every 5th frame rendered (frames 0, 5, 10, 15), whichever run labelled it.
    let renders: Vec<String> = (0..20)
        .filter(|k| drive_out.join(format!("render/{k:010}.png")).is_file())
        .map(|k| format!("{k:010}"))
        .collect();
    assert_eq!(
        renders,
        ["0000000000", "0000000005", "0000000010", "0000000015"]
    );
    assert_eq!(count(&drive_out.join("render"), "png"), 4);
    let png = image::open(drive_out.join("render/0000000015.png")).unwrap();
    assert_eq!(png.width(), 1242, "the camera view's width");
    std::fs::remove_dir_all(&out).unwrap();
}

/// Two drives (the shared one and a copy under another name) labelled as two shards into one
/// folder: the shards tile the sorted (drive, frame) list, so each takes one whole drive here.
#[test]
fn shards_tile_frames_across_drives() {
    let Some(a) = common::assets() else { return };
    let Some(date) = raw_date(&a) else { return };
    let two = tmp("two-drives");
    for f in ["calib_cam_to_cam.txt", "calib_velo_to_cam.txt"] {
        std::fs::copy(date.join(f), two.join(f)).unwrap();
    }
    for name in ["2011_09_26_drive_a_sync", "2011_09_26_drive_b_sync"] {
        for sub in ["image_02", "velodyne_points"] {
            std::fs::create_dir_all(two.join(name).join(sub)).unwrap();
            std::os::unix::fs::symlink(
                date.join(DRIVE).join(sub).join("data"),
                two.join(name).join(sub).join("data"),
            )
            .unwrap();
        }
    }
    let out = tmp("two-drives-out");
    let mut labelled = 0;
    for (shard, drive) in [
        ("0/2", "2011_09_26_drive_a_sync"),
        ("1/2", "2011_09_26_drive_b_sync"),
    ] {
        let o = bin(&a)
            .args(["label", "--quiet", "--shard", shard, "--input"])
            .arg(&two)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let drives = s["drives"].as_object().unwrap();
        assert_eq!(drives.keys().collect::<Vec<_>>(), vec![drive], "{s}");
        assert_eq!(drives[drive]["labelled"], 20, "{s}");
        labelled += s["labelled"].as_u64().unwrap();
    }
    assert_eq!(labelled, 40);
    for drive in ["2011_09_26_drive_a_sync", "2011_09_26_drive_b_sync"] {
        assert_eq!(count(&out.join(drive).join("json"), "json"), 20, "{drive}");
    }
    assert!(out.join("summary-0-of-2.json").is_file() && out.join("summary-1-of-2.json").is_file());
    for d in [two, out] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// The raw pair over the wire: `calib` + `calib_velo` (multipart parts, JSON fields, proto
/// fields) on a raw frame; `calib_cam_to_cam.txt` alone is refused naming the missing key.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn raw_calibration_pair_over_http_and_grpc() {
    let Some(a) = common::assets() else { return };
    let Some(date) = raw_date(&a) else { return };
    let server = srv::start(&a, 1, 4, 32 << 20).await;
    let url = format!("{}/v1/detect", server.http);
    let frame = date.join(DRIVE);
    let points = std::fs::read(frame.join("velodyne_points/data/0000000007.bin")).unwrap();
    let image = std::fs::read(frame.join("image_02/data/0000000007.png")).unwrap();
    let cam = std::fs::read_to_string(date.join("calib_cam_to_cam.txt")).unwrap();
    let velo = std::fs::read_to_string(date.join("calib_velo_to_cam.txt")).unwrap();
    use reqwest::multipart::{Form, Part};
    let form = |with_velo: bool| {
        let f = Form::new()
            .part("points", Part::bytes(points.clone()))
            .part("image", Part::bytes(image.clone()))
            .part("calib", Part::text(cam.clone()));
        if with_velo {
            f.part("calib_velo", Part::text(velo.clone()))
        } else {
            f
        }
    };
    let c = reqwest::Client::new();
    let r = c.post(&url).multipart(form(true)).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let body: DetectResult = r.json().await.unwrap();
    assert!(
        body.objects.iter().any(|o| o.source == Source::Fused),
        "{body:?}"
    );

    let r = c.post(&url).multipart(form(false)).send().await.unwrap();
    assert_eq!(r.status(), 400);
    let e: serde_json::Value = r.json().await.unwrap();
    assert_eq!(e["error"]["field"], "calib.R", "{e}");

    use base64::Engine;
    let b64 = |v: &[u8]| base64::engine::general_purpose::STANDARD.encode(v);
    let j = serde_json::json!({"points": b64(&points), "image": b64(&image), "calib": cam, "calib_velo": velo});
    let r = c.post(&url).json(&j).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let json_body: DetectResult = r.json().await.unwrap();
    assert_eq!(json_body.objects, body.objects);

    let mut grpc = ryolo::proto::ryolo_client::RyoloClient::connect(server.grpc.clone())
        .await
        .unwrap()
        .max_decoding_message_size(64 << 20);
    let resp = grpc
        .detect(ryolo::proto::DetectRequest {
            frame_id: "7".into(),
            points: points.clone(),
            image: image.clone(),
            calib: cam.clone(),
            calib_velo: velo.clone(),
            options: None,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(resp.objects.len(), body.objects.len());
    server.stop().await;
}

/// `ryolo label --track` on the raw drive: one KITTI tracking file for the drive whose ids
/// each keep one class, the tracked per-frame files agreeing with it, and the car the drive
/// follows (the preceding vehicle of the SFND time-to-collision drive, its rear seen in every
/// frame) one track over all 20 frames, facing away from the sensor, as is the car parked
/// beside the sensor.
#[test]
fn a_tracked_drive_keeps_the_car_ahead_one_track_facing_away() {
    let Some(a) = common::assets() else { return };
    let Some(date) = raw_date(&a) else { return };
    let out = tmp("track");
    let o = bin(&a)
        .args([
            "label",
            "--quiet",
            "--track",
            "--render-every",
            "10",
            "--input",
        ])
        .arg(&date)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains(&format!("tracked {DRIVE}: ")), "{err}");
    let drive = out.join(DRIVE);
    let text = std::fs::read_to_string(drive.join("label_02.txt")).unwrap();
    let mut class_of = std::collections::BTreeMap::new();
    let mut frames_of: std::collections::BTreeMap<u32, Vec<u32>> = Default::default();
    let mut seen = std::collections::BTreeSet::new();
    for line in text.lines() {
        let f: Vec<&str> = line.split(' ').collect();
        assert_eq!(f.len(), 18, "{line}");
        let (frame, id): (u32, u32) = (f[0].parse().unwrap(), f[1].parse().unwrap());
        assert!(frame < 20, "{line}");
        assert!(
            seen.insert((frame, id)),
            "one line per track and frame: {line}"
        );
        let class = class_of.entry(id).or_insert(f[2].to_string());
        assert_eq!(class, f[2], "track {id} keeps one class");
        frames_of.entry(id).or_default().push(frame);
    }
    // Each tracked frame's JSON carries the ids the file does, frame by frame.
    let tracked: Vec<DetectResult> = (0..20u32)
        .map(|k| {
            let json = std::fs::read(drive.join(format!("tracked/json/{k:010}.json"))).unwrap();
            serde_json::from_slice(&json).unwrap()
        })
        .collect();
    for (k, r) in (0..20u32).zip(&tracked) {
        let mut ids: Vec<u32> = r
            .objects
            .iter()
            .filter(|o| o.class_id.kitti_type().is_some() && o.score.is_some())
            .filter_map(|o| o.track_id)
            .collect();
        ids.sort();
        let want: Vec<u32> = seen
            .iter()
            .filter(|(f, _)| *f == k)
            .map(|(_, i)| *i)
            .collect();
        assert_eq!(ids, want, "frame {k}");
        assert!(drive.join(format!("tracked/label_2/{k:010}.txt")).is_file());
    }
    // The car ahead in the sensor's lane (within 1.5 m of its axis, 5-15 m ahead, frame 0).
    let ahead = tracked[0]
        .objects
        .iter()
        .find(|o| {
            let l = o.box_3d.as_ref().map(|b| b.location_cam);
            o.class_id == Class::Car
                && l.is_some_and(|l| l[0].abs() < 1.5 && (5.0..15.0).contains(&l[2]))
        })
        .expect("a car ahead in frame 0");
    let id = ahead.track_id.expect("the car ahead is tracked");
    assert_eq!(
        frames_of[&id],
        (0..20).collect::<Vec<u32>>(),
        "one id, 20 frames"
    );
    for (k, r) in tracked.iter().enumerate() {
        let o = r.objects.iter().find(|o| o.track_id == Some(id)).unwrap();
        let ry = o.box_3d.as_ref().unwrap().rotation_y;
        // Facing away: KITTI rotation_y -pi/2, within 30 degrees.
        let off = (ry + std::f32::consts::FRAC_PI_2).abs().to_degrees();
        assert!(off < 30.0, "frame {k}: rotation_y {ry}");
        // It closes ~1.2 m on the sensor while the sensor moves ~5.0 m in 1.9 s: ~2.0 m/s over
        // the ground, in every frame, the track's first included (the filter's own estimate
        // starts at 0 there and swings to 3.8 in its third frame).
        let v = o.velocity.expect("a tracked object's velocity");
        let speed = v[0].hypot(v[2]);
        assert!((1.4..2.6).contains(&speed), "frame {k}: {speed} m/s");
    }
    // The car parked beside the sensor on the left (2.3-4.2 m left; 7.5 m ahead in frame 0,
    // passed by the sensor's 5 m), in view in every frame: one track.
    let mut parked = std::collections::BTreeSet::new();
    for (k, r) in tracked.iter().enumerate() {
        let here: Vec<_> = r
            .objects
            .iter()
            .filter(|o| {
                let c = o.box_3d.as_ref().map_or([0.0; 3], |b| b.center);
                (2.0..7.5).contains(&c[0]) && (2.3..4.2).contains(&c[1]) && o.num_points >= 200
            })
            .collect();
        assert_eq!(here.len(), 1, "frame {k}: {here:?}");
        parked.insert(here[0].track_id);
        // Parked: static over the ground within what the scan odometry and a box fitted to
        // what the view holds of it allow (the image's left edge cuts up to 0.8 of it).
        let v = here[0].velocity.expect("a tracked object's velocity");
        let speed = v[0].hypot(v[2]);
        assert!(speed < 1.0, "frame {k}: the parked car at {speed} m/s");
    }
    assert_eq!(parked.len(), 1, "the parked car's ids: {parked:?}");
    assert!(parked.first().unwrap().is_some());
    // Renders after the tracks, every 10th frame: a picture as tall as the photo and the
    // bird's-eye view below it.
    for k in [0, 10] {
        let png = drive.join(format!("tracked/render/{k:010}.png"));
        let (w, h) = image::image_dimensions(&png).unwrap();
        assert_eq!(w, 1242, "{}", png.display());
        assert!(h > 375, "{}", png.display());
    }
    assert!(!drive.join("tracked/render/0000000005.png").exists());
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(drive.join("tracks.json")).unwrap()).unwrap();
    assert_eq!(report["frames"], 20);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn track_needs_drives() {
    let Some(a) = common::assets() else { return };
    let o = bin(&a)
        .args(["label", "--track", "--kitti"])
        .arg(&a.kitti)
        .args(["--out", "/tmp/ryolo-track-needs-drives"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--track needs --input"), "{err}");
    // A window of seconds cannot be negative, nor a speed: refused by name.
    for (flag, v) in [
        ("--track-velocity-window", "-0.1"),
        ("--track-min-speed", "nan"),
    ] {
        let o = bin(&a)
            .args(["label", "--track", "--input"])
            .arg(&a.kitti)
            .args(["--out", "/tmp/ryolo-track-bad-option", flag, v])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{flag}: {err}");
        assert!(err.contains(flag), "{flag}: {err}");
    }
}

/// The shared drive with OXTS records beside it (hand-made: heading north at 0.25 m a frame,
/// the IMU 0.81 m behind the Velodyne), the way a KITTI raw download has them: the tracking
/// pass takes its motion from them, 19 steps of 0.25 m, and says how far the scans'
/// registration strays from it; a record that does not parse fails the drive, naming its file.
#[test]
fn oxts_records_give_the_drive_its_motion_and_a_bad_one_is_named() {
    let Some(a) = common::assets() else { return };
    let Some(date) = raw_date(&a) else { return };
    let root = tmp("oxts");
    let day = root.join("2011_09_26");
    let drive = day.join(DRIVE);
    std::fs::create_dir_all(drive.join("oxts/data")).unwrap();
    for f in ["calib_cam_to_cam.txt", "calib_velo_to_cam.txt"] {
        std::fs::copy(date.join(f), day.join(f)).unwrap();
    }
    std::fs::write(
        day.join("calib_imu_to_velo.txt"),
        "R: 1 0 0 0 1 0 0 0 1\nT: -0.81 0.32 -0.80\n",
    )
    .unwrap();
    for d in ["velodyne_points", "image_02"] {
        std::os::unix::fs::symlink(date.join(DRIVE).join(d), drive.join(d)).unwrap();
    }
    let earth = 6_378_137.0f64;
    let record = |k: usize| {
        let lat = 49.0 + (0.25 * k as f64 / earth).to_degrees();
        let rest = vec!["0"; 24].join(" ");
        format!(
            "{lat:.12} 8.4 113.0 0 0 {:.9} {rest}\n",
            std::f64::consts::FRAC_PI_2
        )
    };
    for k in 0..20 {
        std::fs::write(drive.join(format!("oxts/data/{k:010}.txt")), record(k)).unwrap();
    }
    let run = |out: &Path| {
        bin(&a)
            .args(["label", "--quiet", "--track", "--input"])
            .arg(&day)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    let out = root.join("out");
    let o = run(&out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("from oxts") && err.contains("scans against OXTS"),
        "{err}"
    );
    let t: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join(DRIVE).join("tracks.json")).unwrap())
            .unwrap();
    assert_eq!(t["ego_source"], "oxts", "{t}");
    let path = t["ego_path_m"].as_f64().unwrap();
    assert!((path - 19.0 * 0.25).abs() < 0.01, "{t}");
    let e = &t["ego_scan_error"];
    assert!(
        e["step_median_m"].as_f64().is_some_and(f64::is_finite),
        "{t}"
    );
    assert!(e["end_m"].as_f64().is_some_and(|m| m >= 0.0), "{t}");
    // One record broken: the drive is not tracked, and the message names the file.
    std::fs::write(drive.join("oxts/data/0000000005.txt"), "49.0 8.4 x\n").unwrap();
    let o = run(&root.join("out2"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("0000000005.txt"), "{err}");
    std::fs::remove_dir_all(&root).unwrap();
}
