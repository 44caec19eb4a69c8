//! The truncation and occlusion fusion estimates for every fused Car, Pedestrian and Cyclist
//! matched to a label of its type (IoU >= 0.5), beside the label's own `truncated` and
//! `occluded` fields, then the agreement of the two: one line per object, a summary last.
//!
//! `cargo run --release --example visibility_cues -- a` (fold a or b, `NAME=VALUE` settings after
//! it; examples/common says where the frames and the model come from).
mod common;

use ryolo::api::{Class, Mode, Options, Source};

fn main() {
    let mut study = common::study();
    let opts = Options {
        mode: Mode::Ryolo,
        ..Options::default()
    };
    // Rows: the label's `occluded` (0, 1, 2); columns: the estimate (0, 1, 2, none).
    let mut occlusion = [[0usize; 4]; 3];
    // (label, estimate) pairs.
    let mut truncation = Vec::new();
    println!("frame\tclass\tiou\tlabel_truncated\ttruncation\tlabel_occluded\tocclusion");
    for id in study.ids.clone() {
        let (frame, labels) = study.frame(&id);
        let out = study.pipeline.run(&frame, &opts).expect("run");
        for o in &out.result.objects {
            if o.source != Source::Fused
                || !matches!(o.class_id, Class::Car | Class::Pedestrian | Class::Cyclist)
            {
                continue;
            }
            let kind = o.class_id.kitti_type();
            let Some((iou, l)) = labels
                .iter()
                .filter(|l| Some(l.kind.as_str()) == kind)
                .map(|l| (l.bbox.iou(&o.box_2d), l))
                .max_by(|a, b| a.0.total_cmp(&b.0))
                .filter(|(iou, _)| *iou >= 0.5)
            else {
                continue;
            };
            let est = o.occlusion.map(|v| v.kitti());
            if let Ok(row) = usize::try_from(l.occluded) {
                if row < 3 {
                    occlusion[row][est.map_or(3, usize::from)] += 1;
                }
            }
            if let Some(t) = o.truncation {
                truncation.push((l.truncated, t));
            }
            println!(
                "{id}\t{}\t{iou:.2}\t{:.2}\t{}\t{}\t{}",
                o.class_id.name(),
                l.truncated,
                o.truncation.map_or("-".into(), |t| format!("{t:.2}")),
                l.occluded,
                est.map_or("-".into(), |v| v.to_string()),
            );
        }
    }
    for (k, row) in occlusion.iter().enumerate() {
        println!("# label occluded {k}: estimated 0/1/2/none {row:?}");
    }
    let whole: Vec<_> = truncation.iter().filter(|(l, _)| *l == 0.0).collect();
    let cut: Vec<_> = truncation.iter().filter(|(l, _)| *l > 0.0).collect();
    let mut errors: Vec<f32> = cut.iter().map(|(l, t)| (t - l).abs()).collect();
    errors.sort_by(f32::total_cmp);
    println!(
        "# truncation: label 0 estimated under 0.05 for {}/{}; label > 0 estimated over 0.05 for {}/{}, |error| median {:.2}",
        whole.iter().filter(|(_, t)| *t < 0.05).count(),
        whole.len(),
        cut.iter().filter(|(_, t)| *t > 0.05).count(),
        cut.len(),
        errors.get(errors.len() / 2).copied().unwrap_or(f32::NAN),
    );
}
