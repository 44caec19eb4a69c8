//! Fusion: detections x clusters -> objects, and a label for every point. One room per
//! concern, in the order a detection meets them:
//!
//! - `gate`: which detections are considered at all (a cluster's box or points under the
//!   detection's box; `far`: a far road user on the LiDAR's ground);
//! - `classify`: where the LiDAR or a rider box corrects the COCO class;
//! - `claim`: which clusters and points each detection takes, best first, and what is left
//!   over as `obstacle`s (never dropped);
//! - `shape`: the footprint's L-shape, heading and completed 3D box; `facing`: which end is
//!   the front;
//! - `verify`: the score moved in log-odds by the LiDAR's agreement with the class;
//! - `hidden`, `visibility`: car sides hidden by nearer clusters, KITTI truncation and
//!   occlusion;
//! - `params`: every knob, grouped as above.
//!
//! This module is the stage itself: its input and output, the candidates, and the one place
//! an `Object` is built.

use crate::api::{Box2, Box3d, Class, ClassEvidence, ImageSize, Object, Source};
use crate::class::CocoClass;
use crate::detect::RawDetection;
use crate::frame::Calib;
use crate::segment::{ClusterId, Segmentation};

mod claim;
mod classify;
mod facing;
pub mod far;
mod gate;
mod hidden;
mod lshape;
mod params;
mod shape;
mod unseen;
mod verify;
mod visibility;

#[cfg(test)]
mod fixtures;

pub use params::FuseParams;

/// What fusion works on: the detections after NMS (image pixels) and the segmentation they
/// are matched to.
pub struct FuseInput<'a> {
    pub detections: &'a [RawDetection],
    pub seg: &'a Segmentation,
    pub calib: &'a Calib,
    /// The input cloud, whole (its length is the per-point labels'; `unseen` reads the
    /// returns outside the view).
    pub scan: &'a [[f32; 4]],
    /// Keep only detections that overlap a cluster, and (with `FuseParams::verify`) weigh
    /// their scores by the LiDAR's agreement.
    pub gate: bool,
    /// Objects from detections scoring below this after verification are dropped, their
    /// points left to other detections or obstacles.
    pub score_threshold: f32,
    /// Image size, pixels: a box touching the top or bottom edge is cut, and its height says
    /// nothing of the object's; a 3D box reaching past the sides is truncated.
    pub image: ImageSize,
    /// What is left of a partly claimed cluster stays an obstacle when it has this many
    /// points (segmentation's `min_points`).
    pub min_points: usize,
}

/// Output of fusion.
pub struct Fused {
    pub objects: Vec<Object>,
    pub labels: Vec<Class>,
}

/// A detection as fusion weighs it: its class may differ from its COCO class's (a bicycle
/// joined with its rider is a cyclist).
#[derive(Debug, Clone)]
struct Candidate {
    bbox: Box2,
    score: f32,
    coco: CocoClass,
    class: Class,
    /// Passed on the LiDAR's ground, not a cluster (`far`): it has no points to claim.
    far: bool,
}

impl Candidate {
    fn of(d: &RawDetection) -> Candidate {
        Candidate {
            bbox: d.bbox,
            score: d.score,
            coco: d.coco,
            class: d.class(),
            far: false,
        }
    }

    /// The object's `class` name: the COCO name for other classes.
    fn name(&self) -> &'static str {
        if self.class == self.coco.class() {
            self.coco.wire_name()
        } else {
            self.class.name()
        }
    }

    /// What set the candidate's class: a bicycle joined with its rider, or the detector.
    fn evidence(&self) -> ClassEvidence {
        if self.class == Class::Cyclist && self.coco == CocoClass::BICYCLE {
            ClassEvidence::RiderBox
        } else {
            ClassEvidence::Camera
        }
    }

    /// A bicycle no person box was joined with.
    fn lone_bicycle(&self) -> bool {
        self.coco == CocoClass::BICYCLE && self.class != Class::Cyclist
    }
}

/// An object as fusion finds it, before the stages that need every object (hidden sides) and
/// its visibility; it becomes an `Object` once, in `into_object`.
#[derive(Debug, Clone)]
pub(crate) struct Found {
    pub class: &'static str,
    pub class_id: Class,
    pub score: Option<f32>,
    pub camera_score: Option<f32>,
    pub source: Source,
    pub box_2d: Box2,
    pub clusters: Vec<ClusterId>,
    pub num_points: u32,
    pub box_3d: Option<Box3d>,
    pub distance_m: Option<f32>,
    pub class_evidence: ClassEvidence,
}

impl Found {
    /// A detection with no points of its own (it passed the gate, when on, by overlapping
    /// some cluster, or as a far road user): no 3D geometry.
    fn camera(d: &Candidate, score: f32) -> Found {
        Found {
            class: d.name(),
            class_id: d.class,
            score: Some(score),
            camera_score: Some(d.score),
            source: Source::Camera,
            box_2d: d.bbox,
            clusters: vec![],
            num_points: 0,
            box_3d: None,
            distance_m: None,
            class_evidence: d.evidence(),
        }
    }

    /// The object a detection makes with the points it claimed, as `class` at `score`; its
    /// 3D box from `shape` (the claimed points, or with a cut car's unseen returns added).
    fn fused(
        d: &Candidate,
        (class, class_evidence): (Class, ClassEvidence),
        score: f32,
        claim: claim::Claim,
        (geom, shape): (&shape::Geometry, &shape::Geometry),
        input: &FuseInput,
        p: &FuseParams,
    ) -> Found {
        Found {
            class: if class == d.class {
                d.name()
            } else {
                class.name()
            },
            class_id: class,
            score: Some(score),
            camera_score: Some(d.score),
            source: Source::Fused,
            box_2d: d.bbox,
            num_points: claim.points.len() as u32,
            clusters: claim.members,
            box_3d: Some(shape.box3d(class, input.calib, input.image.width, p, p.complete_boxes)),
            distance_m: Some(geom.distance),
            class_evidence,
        }
    }

    fn into_object(self, id: u32, seen: visibility::Seen) -> Object {
        Object {
            id,
            class: self.class.to_string(),
            class_id: self.class_id,
            score: self.score,
            camera_score: self.camera_score,
            source: self.source,
            box_2d: self.box_2d,
            clusters: self.clusters.iter().map(|c| c.0).collect(),
            num_points: self.num_points,
            box_3d: self.box_3d,
            distance_m: self.distance_m,
            truncation: seen.truncation,
            occlusion: seen.occlusion,
            class_evidence: self.class_evidence,
            track_id: None,
            velocity: None,
        }
    }
}

pub fn fuse(input: &FuseInput, p: &FuseParams) -> Fused {
    let dets = candidates(input, p);
    let seg = input.seg;
    let mut claims = claim::Claims::new(seg);
    let mut found: Vec<Found> = Vec::new();
    let mut labels = seg.base_labels(input.scan.len());
    let verify = input.gate && p.verify;
    let seen = visibility::Estimator::new(seg, input.calib, &input.image, p);
    let unseen = unseen::Unseen::new(input);
    for (k, d) in dets.iter().enumerate() {
        let claim = claim::claim(d, &dets[k + 1..], input, &claims, p);
        if claim.points.is_empty() {
            let score = verify::pointless_score(d, verify, p);
            if score >= input.score_threshold {
                found.push(Found::camera(d, score));
            }
            continue;
        }
        let clusters = claim.members.iter().map(|&i| seg.cluster(i));
        let geom = shape::Geometry::of(&claim.points, seg, claim::weighted_ground(clusters));
        let class = classify::classify(d, &dets, &geom, p);
        // A car the size rule made a truck is still weighed as the car it was detected as:
        // what contradicts a car (a building's height) contradicts this detection.
        let weighed_as = if class.1 == ClassEvidence::Size {
            d.class
        } else {
            class.0
        };
        let score = if verify {
            verify::verified_score(d, weighed_as, &geom, input, &seen, p)
        } else {
            d.score
        };
        if score < input.score_threshold {
            continue;
        }
        claims.take(&claim, class.0, seg, &mut labels);
        let whole = (p.unseen_parts
            && class.0 == Class::Car
            && input.cut_sideways(&d.bbox, p.side_edge_px))
        .then(|| unseen.extend(&geom, input, p))
        .flatten();
        let shape = whole.as_ref().unwrap_or(&geom);
        found.push(Found::fused(
            d,
            class,
            score,
            claim,
            (&geom, shape),
            input,
            p,
        ));
    }
    if p.hidden_sides && p.complete_boxes {
        hidden::extend_hidden_sides(&mut found, seg, input.calib, p);
    }
    found.extend(claim::leftover_obstacles(input, &claims, p));
    let objects = found
        .into_iter()
        .enumerate()
        .map(|(k, f)| {
            let s = seen.of(&f);
            f.into_object(k as u32, s)
        })
        .collect();
    Fused { objects, labels }
}

/// The detections fusion considers, best first: bicycles joined with their riders, and
/// (when gating) only those that pass the gate.
fn candidates(input: &FuseInput, p: &FuseParams) -> Vec<Candidate> {
    let mut dets: Vec<Candidate> = input.detections.iter().map(Candidate::of).collect();
    classify::join_bicycles_and_riders(&mut dets, p);
    if input.gate {
        dets.retain_mut(|d| gate::passes(d, input, p));
    }
    dets.sort_by(|a, b| b.score.total_cmp(&a.score));
    dets
}
