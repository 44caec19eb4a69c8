//! `ryolo eval`: the pipeline on every labelled frame of a KITTI folder, per mode, with the
//! official 2D AP, small-object recall and precision, 3D centre error, per-point label quality
//! and stage timings.
//!
//! The devkit samples 41 thresholds at recall steps of 1/40, so with fewer than 40 valid boxes
//! even a perfect detector scores (n-1)/40; `ap_curve` is the same 40-point interpolated AP
//! over the whole precision-recall curve, and `n_gt` tells how many boxes stand behind each
//! figure.

pub mod kitti_ap;

use crate::api::{Class, DetectResult, Mode, Options};
use crate::error::Result;
use crate::frame::{Frame, KittiPaths, LabelObject, Limits};
use crate::pipeline::{Output, Pipeline};
use kitti_ap::{average_precision, Difficulty, EvalDet, EvalFrame, Evaluated};
use serde::Serialize;
use std::collections::BTreeMap;

/// Objects under this box height (pixels) are "small", the paper's headline.
pub const SMALL_PX: f32 = 40.0;
/// IoU for the small-object and 3D matches (the AP uses the devkit's per-class values).
pub const MATCH_IOU: f32 = 0.5;
/// The road under an object is not the object: points in a labelled box count from this
/// height above its bottom.
pub const BOX_FLOOR_M: f32 = 0.1;
/// Points within this distance of any labelled box are not "outside".
pub const OUTSIDE_MARGIN_M: f32 = 0.3;

pub type Table = BTreeMap<String, BTreeMap<String, f32>>;

#[derive(Debug, Clone, Serialize, Default)]
pub struct SmallObjects {
    pub recall: f32,
    pub precision: f32,
    /// Small ground-truth objects.
    pub count: usize,
}

#[derive(Debug, Clone, Serialize, Default)]
pub struct Quantiles {
    pub median: f32,
    pub p90: f32,
    pub count: usize,
}

#[derive(Debug, Clone, Serialize, Default)]
pub struct PointLabels {
    /// Share of the points inside labelled Car/Pedestrian/Cyclist boxes that carry the class.
    pub inside_correct: f32,
    /// Share of the points in view outside every labelled box that carry an object class.
    pub outside_as_object: f32,
    pub inside_points: usize,
}

#[derive(Debug, Clone, Serialize, Default)]
pub struct ModeReport {
    pub ap: Table,
    pub ap11: Table,
    pub ap_curve: Table,
    pub n_gt: BTreeMap<String, BTreeMap<String, usize>>,
    pub small_objects: SmallObjects,
    pub center_error_m: Quantiles,
    pub point_labels: PointLabels,
    pub timings_ms: BTreeMap<String, f64>,
}

#[derive(Debug, Clone, Serialize, Default)]
pub struct Report {
    pub frames: usize,
    pub modes: BTreeMap<String, ModeReport>,
}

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
struct Acc {
    small_gt: usize,
    small_found: usize,
    small_tp: usize,
    small_fp: usize,
    center_err: Vec<f32>,
    inside: usize,
    inside_ok: usize,
    outside: usize,
    outside_obj: usize,
    timings: BTreeMap<String, Vec<f64>>,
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

fn center_errors(acc: &mut Acc, gt: &[LabelObject], r: &DetectResult) {
    for g in gt.iter().filter(|g| class_label(&g.kind).is_some()) {
        let best = r
            .objects
            .iter()
            .filter(|o| kitti_name(o.class_id) == Some(g.kind.as_str()) && o.box_3d.is_some())
            .map(|o| (o.box_2d.iou(&g.bbox), o))
            .filter(|(v, _)| *v >= MATCH_IOU)
            .max_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((_, o)) = best {
            let b = o.box_3d.as_ref().unwrap();
            let c = [
                b.location_cam[0],
                b.location_cam[1] - b.size[2] / 2.0,
                b.location_cam[2],
            ];
            let t = g.center_cam();
            let e = ((c[0] - t[0]).powi(2) + (c[1] - t[1]).powi(2) + (c[2] - t[2]).powi(2)).sqrt();
            acc.center_err.push(e);
        }
    }
}

fn point_labels(acc: &mut Acc, gt: &[LabelObject], frame: &Frame, labels: &[Class]) {
    let boxes: Vec<&LabelObject> = gt.iter().filter(|g| g.kind != "DontCare").collect();
    for (i, p) in frame.points.points.iter().enumerate() {
        let l = labels[i];
        if l == Class::None {
            continue; // not in view
        }
        let c = frame.calib.velo_to_cam([p[0], p[1], p[2]]);
        let mut near_any = false;
        let mut inside_class = None;
        for g in &boxes {
            if g.contains_cam(c, OUTSIDE_MARGIN_M) {
                near_any = true;
                if let Some(cl) = class_label(&g.kind) {
                    let mut raised = (*g).clone();
                    raised.location[1] -= BOX_FLOOR_M;
                    raised.dimensions[0] -= BOX_FLOOR_M;
                    if raised.contains_cam(c, 0.0) {
                        inside_class = Some(cl);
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

fn quantile(v: &mut [f32], q: f32) -> f32 {
    if v.is_empty() {
        return f32::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let k = ((v.len() - 1) as f32 * q).round() as usize;
    v[k]
}

fn median_f64(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// Evaluates `modes` over the given frames of a KITTI folder (every frame with a label file).
pub fn evaluate(
    pipeline: &mut Pipeline,
    dir: &std::path::Path,
    frames: &[String],
    modes: &[Mode],
    base: &Options,
    limits: &Limits,
    mut progress: impl FnMut(&str, Mode, &Output),
) -> Result<Report> {
    let mut evals: BTreeMap<Mode, (Vec<EvalFrame>, Acc)> = BTreeMap::new();
    let mut n = 0;
    for id in frames {
        let paths = KittiPaths::new(dir, id)?;
        if !paths.label.exists() {
            continue;
        }
        let gt = paths.labels()?;
        let frame = paths.load(limits)?;
        n += 1;
        for &mode in modes {
            let opts = Options {
                mode,
                ..base.clone()
            };
            let out = pipeline.run(&frame, &opts)?;
            progress(id, mode, &out);
            let (frames, acc) = evals.entry(mode).or_default();
            let dets = eval_dets(&out.result);
            small_objects(acc, &gt, &dets);
            center_errors(acc, &gt, &out.result);
            point_labels(acc, &gt, &frame, &out.labels);
            for (k, v) in out.result.timings_ms.stages() {
                acc.timings.entry(k.to_string()).or_default().push(v);
            }
            frames.push(EvalFrame {
                gt: gt.clone(),
                dets,
            });
        }
    }
    let mut report = Report {
        frames: n,
        modes: BTreeMap::new(),
    };
    for (mode, (frames, mut acc)) in evals {
        let mut m = ModeReport::default();
        for class in Evaluated::ALL {
            for diff in Difficulty::ALL {
                let r = average_precision(&frames, class, diff);
                let put = |t: &mut Table, v: f32| {
                    t.entry(class.key().into())
                        .or_default()
                        .insert(diff.key().into(), v);
                };
                put(&mut m.ap, r.ap40);
                put(&mut m.ap11, r.ap11);
                put(&mut m.ap_curve, r.ap_curve);
                m.n_gt
                    .entry(class.key().into())
                    .or_default()
                    .insert(diff.key().into(), r.n_gt);
            }
        }
        let ratio = |a: usize, b: usize| {
            if b == 0 {
                f32::NAN
            } else {
                a as f32 / b as f32
            }
        };
        m.small_objects = SmallObjects {
            recall: 100.0 * ratio(acc.small_found, acc.small_gt),
            precision: 100.0 * ratio(acc.small_tp, acc.small_tp + acc.small_fp),
            count: acc.small_gt,
        };
        m.center_error_m = Quantiles {
            median: quantile(&mut acc.center_err, 0.5),
            p90: quantile(&mut acc.center_err, 0.9),
            count: acc.center_err.len(),
        };
        m.point_labels = PointLabels {
            inside_correct: 100.0 * ratio(acc.inside_ok, acc.inside),
            outside_as_object: 100.0 * ratio(acc.outside_obj, acc.outside),
            inside_points: acc.inside,
        };
        for (k, mut v) in acc.timings {
            m.timings_ms.insert(k, median_f64(&mut v));
        }
        report.modes.insert(mode.as_str().to_string(), m);
    }
    Ok(report)
}

/// The report as markdown tables, modes side by side.
pub fn markdown(r: &Report) -> String {
    let modes: Vec<&String> = r.modes.keys().collect();
    let mut s = format!("KITTI 2D AP on {} frames (percent; R40 = devkit 40-point, curve = 40-point over the whole PR curve)\n\n", r.frames);
    s.push_str("| metric |");
    for m in &modes {
        s.push_str(&format!(" {m} |"));
    }
    s.push_str(" n_gt |\n|---|");
    for _ in &modes {
        s.push_str("---|");
    }
    s.push_str("---|\n");
    for class in Evaluated::ALL {
        for diff in Difficulty::ALL {
            for (name, get) in [("R40", 0), ("curve", 1)] {
                s.push_str(&format!(
                    "| {} {} AP {} |",
                    class.kitti_name(),
                    diff.key(),
                    name
                ));
                let mut ngt = 0;
                for m in &modes {
                    let mr = &r.modes[*m];
                    let t = if get == 0 { &mr.ap } else { &mr.ap_curve };
                    s.push_str(&format!(" {:.1} |", t[class.key()][diff.key()]));
                    ngt = mr.n_gt[class.key()][diff.key()];
                }
                s.push_str(&format!(" {ngt} |\n"));
            }
        }
    }
    let row = |s: &mut String, name: &str, f: &dyn Fn(&ModeReport) -> String| {
        s.push_str(&format!("| {name} |"));
        for m in &modes {
            s.push_str(&format!(" {} |", f(&r.modes[*m])));
        }
        s.push_str(" |\n");
    };
    row(&mut s, "small objects recall %", &|m| {
        format!("{:.1}", m.small_objects.recall)
    });
    row(&mut s, "small objects precision %", &|m| {
        format!("{:.1}", m.small_objects.precision)
    });
    row(&mut s, "small objects (count)", &|m| {
        m.small_objects.count.to_string()
    });
    row(&mut s, "3D centre error median m", &|m| {
        format!("{:.2}", m.center_error_m.median)
    });
    row(&mut s, "3D centre error p90 m", &|m| {
        format!("{:.2}", m.center_error_m.p90)
    });
    row(&mut s, "3D matches (count)", &|m| {
        m.center_error_m.count.to_string()
    });
    row(&mut s, "points in boxes with right class %", &|m| {
        format!("{:.1}", m.point_labels.inside_correct)
    });
    row(&mut s, "points outside boxes labelled object %", &|m| {
        format!("{:.2}", m.point_labels.outside_as_object)
    });
    for stage in [
        "segmentation",
        "regions",
        "preprocess",
        "inference",
        "detection",
        "fusion",
        "total",
    ] {
        row(&mut s, &format!("median {stage} ms"), &|m| {
            format!(
                "{:.2}",
                m.timings_ms.get(stage).copied().unwrap_or(f64::NAN)
            )
        });
    }
    s
}
