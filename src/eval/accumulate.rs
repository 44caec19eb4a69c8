//! What a run gathers frame by frame: the AP frames at both thresholds and the operating-point
//! accumulators (small objects, 3D boxes, visibility, point labels, cost, timings).

use super::kitti_ap::{EvalDet, EvalFrame, Evaluated};
use super::report::Visibility;
use super::{
    bev, confusion, explain, BEV_IOU, BOX_FLOOR_M, HEADING_MIN_POINTS, MATCH_IOU, OUTSIDE_MARGIN_M,
    SMALL_PX,
};
use crate::api::{Class, DetectResult};
use crate::frame::{Frame, LabelObject};
use crate::pipeline::Output;
use std::collections::BTreeMap;

/// The KITTI type an object is scored as, if its class is an evaluated one.
fn kitti_name(class: Class) -> Option<&'static str> {
    Evaluated::of(class).map(Evaluated::kitti_name)
}

/// The service class of an evaluated KITTI ground-truth type.
fn class_label(kind: &str) -> Option<Class> {
    Evaluated::of_kitti(kind).map(Evaluated::class)
}

/// The scored objects of a result as KITTI detections.
pub fn eval_dets(r: &DetectResult) -> Vec<EvalDet> {
    r.objects
        .iter()
        .filter_map(|o| {
            Some(EvalDet {
                name: kitti_name(o.class_id)?.to_string(),
                bbox: o.box_2d,
                score: o.score?,
            })
        })
        .collect()
}

/// Per-frame accumulators for the non-AP figures.
#[derive(Default)]
pub(super) struct Acc {
    pub small_gt: usize,
    pub small_found: usize,
    pub small_tp: usize,
    pub small_fp: usize,
    pub center_err: Vec<f32>,
    /// By class key.
    pub boxes: BTreeMap<&'static str, BoxTally>,
    pub visibility: Visibility,
    pub confusion: confusion::Confusion,
    pub truncation_errors: Vec<f32>,
    pub inside: usize,
    pub inside_ok: usize,
    pub outside: usize,
    pub outside_obj: usize,
    pub frames: usize,
    pub detector_pixels: u64,
    /// The frame whose regions held the most tensor pixels, and how many.
    pub costliest: Option<(String, u64)>,
    /// The frame whose whole pipeline took longest, and its milliseconds.
    pub slowest: Option<(String, f64)>,
    pub detector_runs: usize,
    pub timings: BTreeMap<String, Vec<f64>>,
}

/// One class's 3D boxes against their labels.
#[derive(Default)]
pub(super) struct BoxTally {
    pub matched: usize,
    pub bev: usize,
    /// Of the objects with `HEADING_MIN_POINTS`: the axis error (folded) ...
    pub axis: Vec<f32>,
    /// ... the direction error over the whole turn, and whether the object said its facing
    /// was known.
    pub direction: Vec<(f32, bool)>,
}

fn small_objects(acc: &mut Acc, gt: &[LabelObject], dets: &[EvalDet]) {
    let relevant = |k: &str| class_label(k).is_some();
    for g in gt
        .iter()
        .filter(|g| relevant(&g.kind) && g.bbox.height() < SMALL_PX)
    {
        acc.small_gt += 1;
        if dets
            .iter()
            .any(|d| d.name == g.kind && d.bbox.iou(&g.bbox) >= MATCH_IOU)
        {
            acc.small_found += 1;
        }
    }
    for d in dets.iter().filter(|d| d.bbox.height() < SMALL_PX) {
        if gt
            .iter()
            .any(|g| g.kind == d.name && d.bbox.iou(&g.bbox) >= MATCH_IOU)
        {
            acc.small_tp += 1;
            continue;
        }
        // Neighbouring classes, DontCare regions and unscored classes are not false positives,
        // as in the devkit.
        let neighbour = gt.iter().any(|g| {
            matches!(
                g.kind.as_str(),
                "Van" | "Person_sitting" | "Truck" | "Tram" | "Misc"
            ) && d.bbox.iou(&g.bbox) >= MATCH_IOU
        });
        let dontcare = gt
            .iter()
            .any(|g| g.kind == "DontCare" && d.bbox.covered_by(&g.bbox) > 0.5);
        if !neighbour && !dontcare {
            acc.small_fp += 1;
        }
    }
}

/// Centre error, bird's-eye-view IoU and heading of the 3D box of each labelled object's
/// best 2D match.
fn boxes_3d(acc: &mut Acc, gt: &[LabelObject], r: &DetectResult) {
    for g in gt.iter() {
        let Some(class) = Evaluated::of_kitti(&g.kind) else {
            continue;
        };
        let best = r
            .objects
            .iter()
            .filter(|o| kitti_name(o.class_id) == Some(g.kind.as_str()) && o.box_3d.is_some())
            .map(|o| (o.box_2d.iou(&g.bbox), o))
            .filter(|(v, _)| *v >= MATCH_IOU)
            .max_by(|a, b| a.0.total_cmp(&b.0));
        let Some((_, o)) = best else { continue };
        visibility(acc, g, o);
        let b = o.box_3d.as_ref().unwrap();
        let c = [
            b.location_cam[0],
            b.location_cam[1] - b.size[2] / 2.0,
            b.location_cam[2],
        ];
        let t = g.center_cam();
        let e = ((c[0] - t[0]).powi(2) + (c[1] - t[1]).powi(2) + (c[2] - t[2]).powi(2)).sqrt();
        acc.center_err.push(e);
        let [_, gw, gl] = g.dimensions;
        let truth = bev::footprint(g.location[0], g.location[2], gl, gw, g.rotation_y);
        let [x, _, z] = b.location_cam;
        let seen = bev::footprint(x, z, b.size[0], b.size[1], b.rotation_y);
        let entry = acc.boxes.entry(class.key()).or_default();
        entry.matched += 1;
        entry.bev += (bev::iou(&truth, &seen) >= BEV_IOU) as usize;
        if o.num_points >= HEADING_MIN_POINTS {
            entry
                .axis
                .push(bev::axis_error_deg(b.rotation_y, g.rotation_y));
            entry.direction.push((
                bev::direction_error_deg(b.rotation_y, g.rotation_y),
                b.facing_known,
            ));
        }
    }
}

/// An estimated truncation over this counts as truncated.
const TRUNCATED_ABOVE: f32 = 0.05;

/// The matched object's truncation and occlusion against the label's.
fn visibility(acc: &mut Acc, g: &LabelObject, o: &crate::api::Object) {
    // (agreeing, all)
    let tally = |count: &mut (usize, usize), agrees: bool| {
        count.0 += agrees as usize;
        count.1 += 1;
    };
    let v = &mut acc.visibility;
    if let Some(est) = o.occlusion {
        let visible = est == crate::api::Occlusion::Visible;
        match g.occluded {
            0 => tally(&mut v.visible, visible),
            1 | 2 => tally(&mut v.occluded, !visible),
            _ => {}
        }
    }
    if let Some(t) = o.truncation {
        if g.truncated > 0.0 {
            tally(&mut v.truncated, t > TRUNCATED_ABOVE);
            acc.truncation_errors.push((t - g.truncated).abs());
        } else {
            tally(&mut v.whole, t <= TRUNCATED_ABOVE);
        }
    }
}

/// A labelled box without its bottom `BOX_FLOOR_M` (the road under the object).
pub(super) fn above_floor(g: &LabelObject) -> LabelObject {
    let mut raised = g.clone();
    raised.location[1] -= BOX_FLOOR_M;
    raised.dimensions[0] -= BOX_FLOOR_M;
    raised
}

fn point_labels(acc: &mut Acc, gt: &[LabelObject], frame: &Frame, labels: &[Class]) {
    // Each box with its class (if evaluated) and its part above the floor, once per frame.
    let boxes: Vec<(&LabelObject, Option<Class>, LabelObject)> = gt
        .iter()
        .filter(|g| g.kind != "DontCare")
        .map(|g| (g, class_label(&g.kind), above_floor(g)))
        .collect();
    for (i, p) in frame.points.points.iter().enumerate() {
        let l = labels[i];
        if l == Class::None {
            continue; // not in view
        }
        let c = frame.calib.velo_to_cam([p[0], p[1], p[2]]);
        let mut near_any = false;
        let mut inside_class = None;
        for (g, class, raised) in &boxes {
            if g.contains_cam(c, OUTSIDE_MARGIN_M) {
                near_any = true;
                if let Some(cl) = class {
                    if raised.contains_cam(c, 0.0) {
                        inside_class = Some(*cl);
                    }
                }
            }
        }
        if let Some(cl) = inside_class {
            acc.inside += 1;
            acc.inside_ok += (l == cl) as usize;
        } else if !near_any {
            acc.outside += 1;
            acc.outside_obj += l.is_object() as usize;
        }
    }
}

/// What one run gathers over the frames: the AP frames at both thresholds and the
/// operating-point accumulators.
#[derive(Default)]
pub(super) struct Gathered {
    pub ap: Vec<EvalFrame>,
    pub operating: Vec<EvalFrame>,
    pub acc: Acc,
    pub explained: explain::Explanation,
}

impl Gathered {
    /// Adds frame `id`'s run at the operating threshold; `low`: its detections from the AP
    /// threshold, when that is another.
    pub fn add(
        &mut self,
        id: &str,
        gt: &[LabelObject],
        frame: &Frame,
        out: &Output,
        low: Option<Vec<EvalDet>>,
    ) {
        let dets = eval_dets(&out.result);
        let acc = &mut self.acc;
        small_objects(acc, gt, &dets);
        boxes_3d(acc, gt, &out.result);
        if acc.confusion.is_empty() {
            acc.confusion = confusion::empty();
        }
        confusion::add(&mut acc.confusion, gt, &out.result.objects);
        point_labels(acc, gt, frame, &out.labels);
        for (k, v) in out.result.timings_ms.stages() {
            acc.timings.entry(k.to_string()).or_default().push(v);
        }
        acc.frames += 1;
        let pixels = out.result.detector_pixels();
        acc.detector_pixels += pixels;
        if acc
            .costliest
            .as_ref()
            .is_none_or(|(_, most)| pixels > *most)
        {
            acc.costliest = Some((id.to_string(), pixels));
        }
        acc.detector_runs += out.result.detector_runs();
        let total = out.result.timings_ms.total;
        if acc.slowest.as_ref().is_none_or(|(_, most)| total > *most) {
            acc.slowest = Some((id.to_string(), total));
        }
        self.ap.push(EvalFrame {
            gt: gt.to_vec(),
            dets: low.unwrap_or_else(|| dets.clone()),
        });
        self.operating.push(EvalFrame {
            gt: gt.to_vec(),
            dets,
        });
    }
}
