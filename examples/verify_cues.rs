//! The LiDAR cues of every fused Car, Pedestrian and Cyclist detection on KITTI frames, beside
//! whether it matches a label: the data the LiDAR-verification rules are chosen from (tune on one
//! fold, check on the other). One tab-separated line per object, with the detection's image box,
//! the best label's, and that of the fused 3D box projected (the loose-box study in the README).
//!
//! `cargo run --release --example verify_cues -- a` (fold a or b; the folder is `RYOLO_KITTI` or
//! `../shared/data/kitti/training`; the model `RYOLO_MODEL`). `NAME=VALUE` overrides follow the
//! fold.
mod common;

use ryolo::api::{Class, Mode, Options, Source};
use ryolo::project::image_box_of;

fn main() {
    let mut study = common::study();
    let opts = Options {
        mode: Mode::Ryolo,
        score_threshold: 0.05,
        ..Options::default()
    };
    println!("frame\tclass\tscore\tiou\tlabel\tbox_h_px\tdist_m\tdepth_m\theight_m\tlen_m\twid_m\tpoints\timg_height_m\tbox\tlabel_box\tbox3d_proj");
    for id in study.ids.clone() {
        let (frame, labels) = study.frame(&id);
        let out = study.pipeline.run(&frame, &opts).expect("run");
        let fy = frame.calib.p2[(1, 1)] as f32;
        for o in &out.result.objects {
            if o.source != Source::Fused
                || !matches!(o.class_id, Class::Car | Class::Pedestrian | Class::Cyclist)
            {
                continue;
            }
            let (iou, kind, lb) = labels
                .iter()
                .map(|l| (l.bbox.iou(&o.box_2d), l.kind.as_str(), l.bbox))
                .max_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap_or((0.0, "-", o.box_2d));
            let corners =
                |b: &ryolo::api::Box2| format!("{:.0},{:.0},{:.0},{:.0}", b.x1, b.y1, b.x2, b.y2);
            let b = o.box_3d.as_ref().expect("fused objects have a 3D box");
            let depth = b.location_cam[2];
            println!(
                "{id}\t{}\t{:.3}\t{:.2}\t{kind}\t{:.1}\t{:.1}\t{:.1}\t{:.2}\t{:.2}\t{:.2}\t{}\t{:.2}\t{}\t{}\t{}",
                o.class_id.name(),
                o.score.unwrap_or(0.0),
                iou,
                o.box_2d.height(),
                o.distance_m.unwrap_or(0.0),
                depth,
                b.size[2],
                b.size[0],
                b.size[1],
                o.num_points,
                o.box_2d.height() * depth / fy,
                corners(&o.box_2d),
                corners(&lb),
                corners(&image_box_of(&frame.calib.image_rows(), b).unwrap_or_default()),
            );
        }
    }
}
