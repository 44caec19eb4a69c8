//! What the detector can see of each small labelled object (Car, Pedestrian, Cyclist under
//! 40 px) given a perfect crop: a window around the label's own box, at every scale and
//! context tried, mirrored or not, down to score 0.01. For each object, the best score of a
//! box of its class at IoU >= 0.5 with the label (after class-aware NMS at 0.45, as the
//! pipeline does), and the setting that gave it. An object no setting finds is out of reach
//! of this detector whatever the segmentation, planner or fusion do.
//!
//! `cargo run --release --example detector_ceiling -- b` (fold a or b; examples/common says
//! where the frames and the model come from).
mod common;

use ryolo::detect::preprocess::Preprocessor;
use ryolo::detect::yolox::{Yolox, YoloxConfig};
use ryolo::detect::{nms, Detector};
use ryolo::geom::Box2;
use ryolo::roi::PlannedRegion;

const SCALES: [f32; 4] = [1.0, 2.0, 3.0, 4.0];
/// Window side as a multiple of the label box's larger side (at least `MIN_SIDE` px).
const CONTEXTS: [f32; 2] = [3.0, 6.0];
const MIN_SIDE: f32 = 96.0;
const FLOOR: f32 = 0.01;

fn window(b: &Box2, context: f32, w: u32, h: u32) -> (u32, u32, u32, u32) {
    let side = (context * (b.x2 - b.x1).max(b.y2 - b.y1)).max(MIN_SIDE);
    let (cx, cy) = (0.5 * (b.x1 + b.x2), 0.5 * (b.y1 + b.y2));
    let clamp = |v: f32, hi: u32| v.clamp(0.0, hi as f32) as u32;
    (
        clamp(cx - side / 2.0, w),
        clamp(cy - side / 2.0, h),
        clamp(cx + side / 2.0, w),
        clamp(cy + side / 2.0, h),
    )
}

fn main() {
    let study = common::study();
    let mut det = Yolox::load(&YoloxConfig::default()).expect("model");
    let mut pre = Preprocessor::default();
    let (mut n, mut reached, mut at_03) = (0, 0, 0);
    println!("frame\tclass\tpx\tbest_score\tiou\tscale\tcontext\tmirrored");
    for id in &study.ids {
        let (frame, labels) = study.frame(id);
        let (w, h) = frame.image.dimensions();
        for l in &labels {
            let px = l.bbox.height();
            let kind = l.kind.as_str();
            if px >= 40.0 || !matches!(kind, "Car" | "Pedestrian" | "Cyclist") {
                continue;
            }
            n += 1;
            let mut best: Option<(f32, f32, f32, f32, bool)> = None;
            for &context in &CONTEXTS {
                let (x0, y0, x1, y1) = window(&l.bbox, context, w, h);
                for &scale in &SCALES {
                    let region = PlannedRegion::new(x0, y0, x1, y1, scale, det.stride() as u32);
                    let crop = region.crop();
                    for mirrored in [false, true] {
                        pre.fill(&frame.image, &crop);
                        if mirrored {
                            pre.mirror(&crop);
                        }
                        let raw = det.infer(&pre.tensor, crop.tensor, FLOOR).expect("infer");
                        let found: Vec<_> = raw
                            .into_iter()
                            .map(|mut d| {
                                if mirrored {
                                    d.bbox = crop.unmirrored(&d.bbox);
                                }
                                d.bbox = region.to_image(&d.bbox);
                                d
                            })
                            .collect();
                        for d in nms(found, 0.45) {
                            let iou = d.bbox.iou(&l.bbox);
                            // A cyclist's rider is a person box until fusion sees the bicycle's shape.
                            let class = d.class().kitti_type();
                            let fits = class == Some(kind)
                                || kind == "Cyclist" && class == Some("Pedestrian");
                            if !fits || iou < 0.5 {
                                continue;
                            }
                            if best.is_none_or(|b| d.score > b.0) {
                                best = Some((d.score, iou, scale, context, mirrored));
                            }
                        }
                    }
                }
            }
            match best {
                Some((s, iou, scale, context, mirrored)) => {
                    reached += 1;
                    at_03 += (s >= 0.3) as usize;
                    println!(
                        "{id}\t{kind}\t{px:.0}\t{s:.3}\t{iou:.2}\t{scale}\t{context}\t{mirrored}"
                    );
                }
                None => println!("{id}\t{kind}\t{px:.0}\t-\t-\t-\t-\t-"),
            }
        }
    }
    println!("# {n} small objects; {reached} reached at some score >= {FLOOR}; {at_03} at >= 0.3");
}
