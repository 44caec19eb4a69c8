//! The detector: a `Detector` trait, the YOLOX backend on ONNX Runtime, the tensor layout it
//! wants, class-aware NMS (the COCO -> service class mapping is `crate::class`).

pub mod onnx_edit;
pub mod preprocess;
pub mod yolox;

use crate::api::{self, Box2, Class, CocoClass};
use crate::error::Result;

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
}

/// The spatial size of a detector input tensor, in tensor pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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

#[cfg(test)]
mod tests {
    use super::*;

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
