//! `ryolo eval --explain`: where each labelled Car, Pedestrian and Cyclist was lost or found,
//! and what each false positive sat on, from one run's output at the operating threshold.

use super::accumulate::above_floor;
use super::kitti_ap::Evaluated;
use super::SMALL_PX;
use crate::api::{Class, Object, Source};
use crate::frame::{Frame, LabelObject};
use crate::pipeline::Output;
use crate::segment::{Params, Priority};
mod classify;
mod markdown;
#[cfg(test)]
mod tests;

use classify::{false_positive, labelled, owners};
pub use markdown::markdown;
use serde::Serialize;
use std::collections::BTreeMap;

/// A detection overlapping a label this much is on it, if not tightly enough to count.
const LOOSE_IOU: f32 = 0.5;

/// The first stage that lost a labelled object (in pipeline order), or `Found`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// No LiDAR return in view inside its 3D box (far, occluded, outside the crop).
    NoPoints,
    /// Its returns were taken for ground.
    Ground,
    /// Its returns were in no kept cluster: removed as background (too tall, too big, too
    /// small) or too few to cluster.
    NoCluster,
    /// Its cluster's ROI is in no detector region (left out by the planner).
    NotInRegion,
    /// No detection of any class overlaps it by half.
    NoDetection,
    /// A detection of its class overlaps it by half, but not by the class's KITTI overlap
    /// (0.7 for cars): the box is too loose or off.
    LooseBox,
    /// Written as another class (an object of another road-user class on it, whichever rule
    /// or detection made it), or detected as another class only.
    WrongClass,
    /// Detected as its class, but no object came out of fusion for it (gate or fusion rule).
    DroppedInFusion,
    Found,
}

impl Stage {
    pub const ALL: [Stage; 9] = [
        Stage::NoPoints,
        Stage::Ground,
        Stage::NoCluster,
        Stage::NotInRegion,
        Stage::NoDetection,
        Stage::LooseBox,
        Stage::WrongClass,
        Stage::DroppedInFusion,
        Stage::Found,
    ];

    pub fn key(self) -> &'static str {
        match self {
            Stage::NoPoints => "no_points",
            Stage::Ground => "ground",
            Stage::NoCluster => "no_cluster",
            Stage::NotInRegion => "not_in_region",
            Stage::NoDetection => "no_detection",
            Stage::LooseBox => "loose_box",
            Stage::WrongClass => "wrong_class",
            Stage::DroppedInFusion => "dropped_in_fusion",
            Stage::Found => "found",
        }
    }
}

/// What a false positive sat on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Support {
    /// No cluster: a camera-only object.
    NoCluster,
    /// A cluster taller than a road user (van, truck, structure).
    TallCluster,
    /// A floating or low cluster (a fragment, a bush, a curb).
    Fragment,
    /// A cluster of road-user shape.
    RoadUser,
}

impl Support {
    pub const ALL: [Support; 4] = [
        Support::NoCluster,
        Support::TallCluster,
        Support::Fragment,
        Support::RoadUser,
    ];

    pub fn key(self) -> &'static str {
        match self {
            Support::NoCluster => "no_cluster",
            Support::TallCluster => "tall_cluster",
            Support::Fragment => "fragment",
            Support::RoadUser => "road_user",
        }
    }
}

/// The best detection on a labelled object.
#[derive(Debug, Clone, Serialize)]
pub struct Seen {
    pub class: String,
    pub score: f32,
    pub iou: f32,
}

/// One labelled object's way through the pipeline.
#[derive(Debug, Clone, Serialize)]
pub struct Labelled {
    pub frame: String,
    pub kind: String,
    pub box_height_px: f32,
    pub small: bool,
    /// View points inside its 3D box (above its floor), and how segmentation took them.
    pub points: usize,
    pub ground_points: usize,
    pub clustered_points: usize,
    /// The kept cluster holding most of them, and its planner priority.
    pub cluster: Option<u32>,
    pub priority: Option<String>,
    /// The region that saw it (index, scale): its cluster's, or without one the first
    /// holding half its box (a far band look).
    pub region: Option<(usize, f32)>,
    pub best_detection: Option<Seen>,
    pub stage: Stage,
}

/// One false positive (an object of an evaluated class matching no label of its class).
#[derive(Debug, Clone, Serialize)]
pub struct FalsePositive {
    pub frame: String,
    pub class: String,
    pub score: f32,
    pub box_height_px: f32,
    pub small: bool,
    pub on: Support,
    /// The labelled object of another type it overlaps most (IoU >= 0.5), if any
    /// (`Van`, `DontCare`, ...).
    pub over_label: Option<String>,
}

/// One run's explanation over all frames.
#[derive(Debug, Clone, Serialize, Default)]
pub struct Explanation {
    /// By stage: (all labelled objects, small ones).
    pub stages: Counts,
    /// By support: (all false positives, small ones).
    pub false_positives: Counts,
    pub labelled: Vec<Labelled>,
    pub false_positive_list: Vec<FalsePositive>,
}

impl Explanation {
    /// Adds one frame's run.
    pub fn add(
        &mut self,
        id: &str,
        gt: &[LabelObject],
        frame: &Frame,
        out: &Output,
        seg_params: &Params,
        threshold: f32,
    ) {
        let owner = owners(out);
        for g in gt {
            let Some(class) = Evaluated::of_kitti(&g.kind) else {
                continue;
            };
            let l = labelled(id, g, class, frame, out, &owner, seg_params);
            let e = self.stages.entry(l.stage.key().into()).or_default();
            e.0 += 1;
            e.1 += l.small as usize;
            self.labelled.push(l);
        }
        for o in out.result.objects.iter() {
            if let Some(fp) = false_positive(id, o, gt, out, seg_params, threshold) {
                let e = self.false_positives.entry(fp.on.key().into()).or_default();
                e.0 += 1;
                e.1 += fp.small as usize;
                self.false_positive_list.push(fp);
            }
        }
    }
}

/// Counts by row key: (all, small).
type Counts = BTreeMap<String, (usize, usize)>;
