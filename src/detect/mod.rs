//! The detector: a `Detector` trait, the YOLOX backend on ONNX Runtime, the tensor layout it
//! wants, class-aware NMS (the COCO -> service class mapping is `crate::class`).

pub mod onnx_edit;
mod params;
pub mod preprocess;
pub mod yolox;

use crate::api::{self, Box2, Class, CocoClass};
use crate::error::Result;

pub use params::DetectParams;

/// One detector output: in the coordinates of the tensor it was given, then (after
/// `PlannedRegion::to_image`) in full-image pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawDetection {
    pub bbox: Box2,
    pub score: f32,
    pub coco: CocoClass,
}

impl RawDetection {
    /// The service class.
    pub fn class(&self) -> Class {
        self.coco.class()
    }

    /// As reported in a result's `detections`.
    pub fn to_api(&self) -> api::Detection {
        api::Detection {
            class: self.coco.wire_name().to_string(),
            coco_class: self.coco.name().to_string(),
            score: self.score,
            box_2d: self.bbox,
        }
    }
}

/// An object detector over BGR planar (CHW) f32 tensors whose sides are multiples of `stride()`.
pub trait Detector: Send {
    /// Human-readable model name.
    fn name(&self) -> &str;
    /// sha256 of the model file.
    fn sha256(&self) -> &str;
    /// Largest stride: inputs must be a multiple of it on both sides.
    fn stride(&self) -> usize {
        32
    }
    /// The size the model was exported at, `(width, height)`, for letterboxed full-image runs.
    fn native_input(&self) -> TensorShape {
        TensorShape {
            width: 416,
            height: 416,
        }
    }
    /// Runs on one `3 x height x width` tensor and returns the detections scoring at least
    /// `score_threshold`, before NMS, in tensor pixels.
    fn infer(
        &mut self,
        chw: &[f32],
        shape: TensorShape,
        score_threshold: f32,
    ) -> Result<Vec<RawDetection>>;
    /// Gives back the memory the detector keeps between runs for speed (an idle server
    /// worker calls it); nothing by default.
    fn release_memory(&mut self) {}
}

/// The spatial size of a detector input tensor, in tensor pixels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TensorShape {
    pub width: usize,
    pub height: usize,
}

impl TensorShape {
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }
}

/// Class-aware non-maximum suppression: keeps the best-scoring box of each overlapping group
/// of the same COCO class. Sorted by score, descending.
pub fn nms(mut dets: Vec<RawDetection>, iou_threshold: f32) -> Vec<RawDetection> {
    dets.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut keep: Vec<RawDetection> = Vec::with_capacity(dets.len().min(64));
    for d in dets {
        if keep
            .iter()
            .all(|k| k.coco != d.coco || k.bbox.iou(&d.bbox) <= iou_threshold)
        {
            keep.push(d);
        }
    }
    keep
}

/// COCO splits a road vehicle's evidence between `car`, `truck` and `bus` (an SUV, a van, a
/// pickup gets two boxes of two classes). Boxes of these classes overlapping a better-scored
/// one of another of them by at least `iou` are that vehicle: they join it, it keeps its box
/// and class and takes the chance that at least one of the group is right,
/// `1 - (1 - s1)(1 - s2)...`. A `train` box there (a truck's or bus's back, a tram) is the
/// same vehicle named a third way: it joins too, but adds no chance (a kiosk the detector
/// calls a bus and a train weakly would otherwise pass the threshold). `dets` sorted by
/// score, descending (as `nms` leaves them); so is the result.
pub fn pool_vehicles(dets: Vec<RawDetection>, iou: f32) -> Vec<RawDetection> {
    let road = |c: CocoClass| matches!(c, CocoClass::CAR | CocoClass::TRUCK | CocoClass::BUS);
    let vehicle = |c: CocoClass| road(c) || c == CocoClass::TRAIN;
    let mut kept: Vec<RawDetection> = Vec::with_capacity(dets.len());
    for d in dets {
        let joins = vehicle(d.coco).then(|| {
            kept.iter_mut()
                .find(|k| vehicle(k.coco) && k.coco != d.coco && k.bbox.iou(&d.bbox) >= iou)
        });
        match joins.flatten() {
            Some(k) if road(k.coco) && road(d.coco) => {
                k.score = 1.0 - (1.0 - k.score) * (1.0 - d.score)
            }
            Some(_) => {}
            None => kept.push(d),
        }
    }
    kept.sort_by(|a, b| b.score.total_cmp(&a.score));
    kept
}

/// Weighted box fusion (Solovyev et al., 2021) of detector passes over the same picture, each
/// after NMS: boxes of one COCO class overlapping a fused box by more than `iou` join it, best
/// first. A fused box is its members' score-weighted mean; its score their mean score times the
/// share of passes that found it (at most 1), so a box one of two passes saw alone is halved.
pub fn weighted_box_fusion(passes: &[Vec<RawDetection>], iou: f32) -> Vec<RawDetection> {
    struct Group {
        sum: [f32; 4],
        weight: f32,
        count: usize,
        fused: RawDetection,
    }
    let n = passes.len().max(1) as f32;
    let mut all: Vec<&RawDetection> = passes.iter().flatten().collect();
    all.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut groups: Vec<Group> = Vec::new();
    for d in all {
        let b = &d.bbox;
        let at = groups
            .iter()
            .position(|g| g.fused.coco == d.coco && g.fused.bbox.iou(b) > iou);
        let g = match at {
            Some(i) => &mut groups[i],
            None => {
                groups.push(Group {
                    sum: [0.0; 4],
                    weight: 0.0,
                    count: 0,
                    fused: *d,
                });
                groups.last_mut().expect("just pushed")
            }
        };
        let s = d.score;
        for (acc, v) in g.sum.iter_mut().zip([b.x1, b.y1, b.x2, b.y2]) {
            *acc += s * v;
        }
        g.weight += s;
        g.count += 1;
        let w = g.weight.max(f32::MIN_POSITIVE);
        g.fused.bbox = Box2::new(g.sum[0] / w, g.sum[1] / w, g.sum[2] / w, g.sum[3] / w);
    }
    groups
        .into_iter()
        .map(|g| {
            let k = g.count as f32;
            RawDetection {
                score: g.weight / k * k.min(n) / n,
                ..g.fused
            }
        })
        .collect()
}

/// A detector for tests: returns the same detections, in tensor pixels, on every tensor (none:
/// a detector that sees nothing).
#[cfg(test)]
pub(crate) struct Canned(pub Vec<RawDetection>);

#[cfg(test)]
impl Detector for Canned {
    fn name(&self) -> &str {
        "canned"
    }
    fn sha256(&self) -> &str {
        "0"
    }
    fn infer(&mut self, _: &[f32], _: TensorShape, _: f32) -> Result<Vec<RawDetection>> {
        Ok(self.0.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weighted_box_fusion_averages_by_score_and_halves_lone_boxes() {
        let d = |x1: f32, x2: f32, s: f32, c: u8| RawDetection {
            bbox: Box2::new(x1, 0.0, x2, 10.0),
            score: s,
            coco: CocoClass(c),
        };
        let passes = vec![
            vec![d(0.0, 10.0, 0.6, 2), d(50.0, 60.0, 0.8, 0)],
            vec![d(2.0, 12.0, 0.2, 2), d(0.0, 10.0, 0.4, 0)],
        ];
        let mut out = weighted_box_fusion(&passes, 0.55);
        out.sort_by(|a, b| a.bbox.x1.total_cmp(&b.bbox.x1));
        assert_eq!(out.len(), 3, "{out:?}");
        // The two cars (IoU 8/12) fuse: x1 = (0.6 * 0 + 0.2 * 2) / 0.8 = 0.5, score 0.4.
        let car = out.iter().find(|o| o.coco == CocoClass(2)).unwrap();
        assert!((car.bbox.x1 - 0.5).abs() < 1e-5 && (car.bbox.x2 - 10.5).abs() < 1e-5);
        assert!((car.score - 0.4).abs() < 1e-6);
        // The persons do not overlap: each was seen by one pass of two, its score halved.
        let people: Vec<f32> = out
            .iter()
            .filter(|o| o.coco == CocoClass(0))
            .map(|o| o.score)
            .collect();
        assert_eq!(people, vec![0.2, 0.4]);
    }

    #[test]
    fn a_vehicle_named_car_and_truck_is_one_box_with_both_scores() {
        let d = |x1: f32, x2: f32, s: f32, c: CocoClass| RawDetection {
            bbox: Box2::new(x1, 0.0, x2, 10.0),
            score: s,
            coco: c,
        };
        let person = CocoClass(0);
        let out = pool_vehicles(
            vec![
                d(0.0, 10.0, 0.29, CocoClass::CAR),
                // IoU with the car 9/10: the same vehicle.
                d(0.0, 9.0, 0.15, CocoClass::TRUCK),
                // A person on the car's box is no vehicle: kept as it is.
                d(0.0, 10.0, 0.1, person),
                // A truck beside it (IoU 5/15 with the car): a vehicle of its own.
                d(5.0, 15.0, 0.05, CocoClass::TRUCK),
            ],
            0.7,
        );
        assert_eq!(out.len(), 3, "{out:?}");
        // 1 - (1 - 0.29)(1 - 0.15) = 0.3965, on the car's box and class.
        assert_eq!(out[0].coco, CocoClass::CAR);
        assert_eq!(out[0].bbox, Box2::new(0.0, 0.0, 10.0, 10.0));
        assert!((out[0].score - 0.3965).abs() < 1e-6, "{}", out[0].score);
        assert_eq!((out[1].coco, out[1].score), (person, 0.1));
        assert_eq!((out[2].coco, out[2].score), (CocoClass::TRUCK, 0.05));
        // Off: nothing joins.
        assert_eq!(pool_vehicles(out.clone(), 1.1), out);
    }

    #[test]
    fn a_train_box_on_a_vehicle_joins_it_without_raising_its_score() {
        let d = |x1: f32, x2: f32, s: f32, c: CocoClass| RawDetection {
            bbox: Box2::new(x1, 0.0, x2, 10.0),
            score: s,
            coco: c,
        };
        let (bus, train, truck) = (CocoClass::BUS, CocoClass::TRAIN, CocoClass::TRUCK);
        let cases = [
            // A truck's back named bus (0.67) and train (0.34): one bus box at 0.67.
            ((0.67, bus), (0.34, train), vec![d(0.0, 10.0, 0.67, bus)]),
            // A kiosk named train (0.2) and truck (0.2): still 0.2, under a 0.3 threshold.
            ((0.2, train), (0.2, truck), vec![d(0.0, 10.0, 0.2, train)]),
            // Two train boxes on one place are one class's: NMS's business, not the pooling's.
            (
                (0.5, train),
                (0.4, train),
                vec![d(0.0, 10.0, 0.5, train), d(0.0, 9.5, 0.4, train)],
            ),
        ];
        for ((s1, c1), (s2, c2), want) in cases {
            let out = pool_vehicles(vec![d(0.0, 10.0, s1, c1), d(0.0, 9.5, s2, c2)], 0.7);
            assert_eq!(out, want);
        }
    }

    #[test]
    fn nms_is_class_aware() {
        let d = |x: f32, s: f32, c: u8| RawDetection {
            bbox: Box2::new(x, 0.0, x + 10.0, 10.0),
            score: s,
            coco: CocoClass(c),
        };
        let out = nms(
            vec![
                d(0.0, 0.5, 2),
                d(1.0, 0.9, 2),
                d(1.0, 0.8, 0),
                d(50.0, 0.3, 2),
            ],
            0.45,
        );
        assert_eq!(out.len(), 3);
        assert_eq!(out[0], d(1.0, 0.9, 2));
        assert_eq!(out[1], d(1.0, 0.8, 0));
        assert_eq!(out[2], d(50.0, 0.3, 2));
        assert_eq!(out[1].to_api().class, "pedestrian");
        assert_eq!(out[1].to_api().coco_class, "person");
    }
}
