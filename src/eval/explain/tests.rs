use super::classify::{stage, Returns, Seeing};
use super::*;
use crate::api::{Mode, Options};
use crate::detect::Canned;
use crate::frame::PointCloud;
use crate::pipeline::{Config, Pipeline};
use crate::segment::synthetic::{camera, flat, scan, SceneBox};

/// A label for a box of the scene (axis-aligned: rotation_y pi/2), its 2D box from the
/// projection of its corners (`frame` is shot with `camera()`).
fn label(kind: &str, b: &SceneBox, frame: &Frame) -> LabelObject {
    LabelObject {
        kind: kind.into(),
        truncated: 0.0,
        occluded: 0,
        alpha: 0.0,
        bbox: b.image_box(),
        dimensions: [b.h, b.w, b.l],
        location: frame.calib.velo_to_cam([b.cx, b.cy, b.bottom]),
        rotation_y: std::f32::consts::FRAC_PI_2,
        score: None,
    }
}

#[test]
fn each_loss_is_told_at_its_stage() {
    let bx = |cx, cy, l, w, h| SceneBox {
        cx,
        cy,
        l,
        w,
        h,
        bottom: -1.73,
    };
    let car = bx(12.0, 2.0, 4.0, 1.7, 1.5);
    // A person against a 2.6 m post: one cluster too tall for a road user, the first
    // ROI the planner leaves out when pixels are short.
    let tall = bx(10.0, -4.0, 0.6, 0.6, 2.6);
    // A "person" 0.3 m high: too low to be kept as a cluster.
    let low = bx(8.0, -1.5, 0.4, 0.4, 0.3);
    // A person with nothing there.
    let empty = bx(15.0, 5.0, 0.6, 0.6, 1.7);
    let frame = Frame {
        points: PointCloud::from_points(scan(flat, &[car, tall, low], 2000)),
        image: image::RgbImage::new(1242, 375),
        calib: camera(),
    };
    let gt = vec![
        label("Car", &car, &frame),
        label("Pedestrian", &tall, &frame),
        label("Pedestrian", &low, &frame),
        label("Pedestrian", &empty, &frame),
    ];
    let mut config = Config::default();
    // Pixels for one region only, and no coarse look: the tall cluster's ROI is left out.
    config.regions.pixel_budget = 0.08;
    config.regions.coarse_pixel_budget = 0.0;
    let seg_params = config.segment.clone();
    let mut p = Pipeline::new(Box::new(Canned(Vec::new())), config);
    let out = p
        .run(
            &frame,
            &Options {
                mode: Mode::Ryolo,
                ..Options::default()
            },
        )
        .unwrap();
    let mut e = Explanation::default();
    e.add("synthetic", &gt, &frame, &out, &seg_params, 0.3);
    let stages: Vec<Stage> = e.labelled.iter().map(|l| l.stage).collect();
    assert_eq!(
        stages,
        [
            Stage::NoDetection,
            Stage::NotInRegion,
            Stage::NoCluster,
            Stage::NoPoints
        ],
        "{:#?}\nregions {:?}",
        e.labelled,
        out.result.regions
    );
    assert_eq!(e.labelled[1].priority.as_deref(), Some("Tall"));
    assert!(e.labelled[0].region.is_some());
    assert!(e.labelled[2].points > 0 && e.labelled[2].clustered_points == 0);
    assert_eq!(e.stages["no_points"], (1, 0));
    assert!(e.false_positive_list.is_empty());
}

#[test]
fn a_label_written_as_another_class_is_wrong_class_not_dropped() {
    // A walker whose person detection fits (IoU 0.8) but whose object a class rule made a
    // cyclist: the class is what was lost, not the detection.
    let n = Returns {
        points: 40,
        ground: 0,
        clustered: 40,
        cluster: Some(0),
    };
    let seen = |written_other| Seeing {
        best: None,
        class_iou: 0.8,
        found: false,
        written_other,
    };
    assert_eq!(
        stage(&n, Some((0, 1.0)), &seen(true), 0.5),
        Stage::WrongClass
    );
    assert_eq!(
        stage(&n, Some((0, 1.0)), &seen(false), 0.5),
        Stage::DroppedInFusion
    );
}
