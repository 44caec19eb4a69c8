//! The detector: a `Detector` trait, the YOLOX backend on ONNX Runtime, the tensor layout it
//! wants, class-aware NMS, and the one place where COCO classes map to the service's classes.

pub mod onnx_edit;
pub mod preprocess;
pub mod yolox;

use crate::api::label;
use crate::error::Result;

/// A detection in the coordinates of the tensor the detector was given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawDetection {
    /// `[x1, y1, x2, y2]`.
    pub bbox: [f32; 4],
    pub score: f32,
    /// COCO class index (0..80).
    pub coco: usize,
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
    fn native_input(&self) -> (usize, usize) {
        (416, 416)
    }
    /// Runs on one tensor of `height x width` and returns the detections scoring at least
    /// `score_threshold`, before NMS.
    fn infer(
        &mut self,
        chw: &[f32],
        height: usize,
        width: usize,
        score_threshold: f32,
    ) -> Result<Vec<RawDetection>>;
}

pub const COCO_CLASSES: [&str; 80] = [
    "person",
    "bicycle",
    "car",
    "motorcycle",
    "airplane",
    "bus",
    "train",
    "truck",
    "boat",
    "traffic light",
    "fire hydrant",
    "stop sign",
    "parking meter",
    "bench",
    "bird",
    "cat",
    "dog",
    "horse",
    "sheep",
    "cow",
    "elephant",
    "bear",
    "zebra",
    "giraffe",
    "backpack",
    "umbrella",
    "handbag",
    "tie",
    "suitcase",
    "frisbee",
    "skis",
    "snowboard",
    "sports ball",
    "kite",
    "baseball bat",
    "baseball glove",
    "skateboard",
    "surfboard",
    "tennis racket",
    "bottle",
    "wine glass",
    "cup",
    "fork",
    "knife",
    "spoon",
    "bowl",
    "banana",
    "apple",
    "sandwich",
    "orange",
    "broccoli",
    "carrot",
    "hot dog",
    "pizza",
    "donut",
    "cake",
    "chair",
    "couch",
    "potted plant",
    "bed",
    "dining table",
    "toilet",
    "tv",
    "laptop",
    "mouse",
    "remote",
    "keyboard",
    "cell phone",
    "microwave",
    "oven",
    "toaster",
    "sink",
    "refrigerator",
    "book",
    "clock",
    "vase",
    "scissors",
    "teddy bear",
    "hair drier",
    "toothbrush",
];

pub const COCO_PERSON: usize = 0;
pub const COCO_BICYCLE: usize = 1;

/// COCO class -> the service's class name and point label. The only place this mapping lives.
pub fn service_class(coco: usize) -> (&'static str, u8) {
    match coco {
        0 => ("pedestrian", label::PEDESTRIAN),
        1 => ("cyclist", label::CYCLIST),
        2 => ("car", label::CAR),
        5 | 7 => ("truck", label::TRUCK),
        c => (
            COCO_CLASSES.get(c).copied().unwrap_or("unknown"),
            label::OTHER,
        ),
    }
}

pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let inter = intersection(a, b);
    let union = area(a) + area(b) - inter;
    if union <= 0.0 {
        0.0
    } else {
        inter / union
    }
}

pub fn area(a: &[f32; 4]) -> f32 {
    (a[2] - a[0]).max(0.0) * (a[3] - a[1]).max(0.0)
}

pub fn intersection(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    w * h
}

/// Class-aware non-maximum suppression: keeps the best-scoring box of each overlapping group
/// of the same COCO class. Sorted by score, descending.
pub fn nms(mut dets: Vec<RawDetection>, iou_threshold: f32) -> Vec<RawDetection> {
    dets.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut keep: Vec<RawDetection> = Vec::with_capacity(dets.len().min(64));
    for d in dets {
        if keep
            .iter()
            .all(|k| k.coco != d.coco || iou(&k.bbox, &d.bbox) <= iou_threshold)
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
        let d = |x: f32, s: f32, c: usize| RawDetection {
            bbox: [x, 0.0, x + 10.0, 10.0],
            score: s,
            coco: c,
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
        assert!((iou(&[0.0, 0.0, 10.0, 10.0], &[5.0, 0.0, 15.0, 10.0]) - 1.0 / 3.0).abs() < 1e-6);
        assert_eq!(service_class(0), ("pedestrian", label::PEDESTRIAN));
        assert_eq!(service_class(7), ("truck", label::TRUCK));
        assert_eq!(service_class(9), ("traffic light", label::OTHER));
    }
}
