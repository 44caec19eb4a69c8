//! The cues `fuse.far_camera` weighs, for every Car, Pedestrian and Cyclist detection the LiDAR
//! gate refuses (no cluster under it), beside the best label: the depth its box height gives
//! for the class, the depth where the ray through its bottom meets the LiDAR's ground, and the
//! returns inside the box (all, and those nearer than the depth / `far_depth_ratio`).
//!
//! `cargo run --release --example camera_cues -- a` (fold a or b, `NAME=VALUE` settings after it;
//! examples/common says where the frames and the model come from).
mod common;

use ryolo::api::{Mode, Options};
use ryolo::fuse::far;

fn main() {
    let mut study = common::study();
    let fp = study.config.fuse.clone();
    let opts = Options {
        mode: Mode::Ryolo,
        gate: Some(false),
        score_threshold: 0.05,
        ..Options::default()
    };
    println!("frame\tclass\tscore\tlabel\tiou\tbox_h\tz_height\tz_foot\tinside\tnearer\tbox");
    for id in study.ids.clone() {
        let (frame, labels) = study.frame(&id);
        let out = study.pipeline.run(&frame, &opts).expect("run");
        let seg = &out.segmentation;
        let calib = &frame.calib;
        let f = calib.p2[(1, 1)] as f32;
        for o in &out.result.objects {
            let Some(typical) = fp.typical_height(o.class_id) else {
                continue;
            };
            let b = o.box_2d;
            if fp.gates(&b, &seg.clusters) || fp.gates_by_points(&b, seg) {
                continue;
            }
            let z_h = f * typical / b.height();
            let z_foot = far::foot_depth(seg, calib, 0.5 * (b.x1 + b.x2), b.y2);
            let (inside, nearer) = far::returns_nearer(&b, z_h / fp.far_depth_ratio, seg, calib);
            let same = |k: &str| o.class_id.kitti_type() == Some(k);
            let (iou, kind) = labels
                .iter()
                .map(|l| (l.bbox.iou(&b), l.kind.as_str()))
                .filter(|(_, k)| same(k) || *k != "Car" && *k != "Pedestrian" && *k != "Cyclist")
                .max_by(|a, c| a.0.total_cmp(&c.0))
                .unwrap_or((0.0, "-"));
            let dc = labels
                .iter()
                .any(|l| l.kind == "DontCare" && b.covered_by(&l.bbox) > 0.5);
            println!(
                "{id}\t{}\t{:.3}\t{}\t{:.2}\t{:.1}\t{:.1}\t{:.1}\t{inside}\t{nearer}\t{:.0},{:.0},{:.0},{:.0}",
                o.class_id.name(),
                o.score.unwrap_or(0.0),
                if dc { "DontCare" } else { kind },
                iou,
                b.height(),
                z_h,
                z_foot.unwrap_or(f32::NAN),
                b.x1,
                b.y1,
                b.x2,
                b.y2
            );
        }
    }
}
