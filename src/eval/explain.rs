//! `ryolo eval --explain`: where each labelled Car, Pedestrian and Cyclist was lost or found,
//! and what each false positive sat on, from one run's output at the operating threshold.

use super::accumulate::above_floor;
use super::kitti_ap::Evaluated;
use super::SMALL_PX;
use crate::api::{Class, Object, Source};
use crate::frame::{Frame, LabelObject};
use crate::pipeline::Output;
use crate::segment::{Params, Priority};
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
    /// The region that saw it (index, scale).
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

/// Which kept cluster owns each view point (`None`: ground, background or unclustered).
fn owners(out: &Output) -> Vec<Option<u32>> {
    let seg = &out.segmentation;
    let mut owner = vec![None; seg.view.len()];
    for (i, c) in seg.clusters.iter().enumerate() {
        for vi in &c.view_points {
            owner[vi.get()] = Some(i as u32);
        }
    }
    owner
}

/// The view returns inside a labelled object's 3D box (above its floor), and where they went.
struct Returns {
    points: usize,
    ground: usize,
    clustered: usize,
    /// The kept cluster holding most of them.
    cluster: Option<u32>,
}

fn returns_in(g: &LabelObject, frame: &Frame, out: &Output, owner: &[Option<u32>]) -> Returns {
    let floor = above_floor(g);
    let (mut points, mut ground) = (0, 0);
    let mut by_cluster: BTreeMap<u32, usize> = BTreeMap::new();
    for (k, vp) in out.segmentation.view.iter().enumerate() {
        let p = frame.points.points[vp.idx.get()];
        if !floor.contains_cam(frame.calib.velo_to_cam([p[0], p[1], p[2]]), 0.0) {
            continue;
        }
        points += 1;
        if vp.ground {
            ground += 1;
        } else if let Some(c) = owner[k] {
            *by_cluster.entry(c).or_default() += 1;
        }
    }
    Returns {
        points,
        ground,
        clustered: by_cluster.values().sum(),
        cluster: by_cluster.iter().max_by_key(|(_, &n)| n).map(|(&c, _)| c),
    }
}

/// The first detector region holding half of the cluster's box: its index and scale.
fn region_of(out: &Output, cluster: u32) -> Option<(usize, f32)> {
    let b = out.segmentation.clusters[cluster as usize].image_box;
    out.result
        .regions
        .iter()
        .enumerate()
        .find(|(_, reg)| b.covered_by(&reg.box_2d) >= 0.5)
        .map(|(i, reg)| (i, reg.scale))
}

/// What the detector and fusion made of a labelled box.
struct Seeing<'a> {
    /// The detection of any class overlapping it most, with its IoU.
    best: Option<(f32, &'a crate::api::Detection)>,
    /// The best IoU of a detection of its class (a cyclist's: a person or a bicycle).
    class_iou: f32,
    /// An object of its class overlaps it by the class's KITTI overlap ...
    found: bool,
    /// ... or one of another road-user class does (a class rule changed it, or the detector).
    written_other: bool,
}

fn seeing<'a>(g: &LabelObject, class: Evaluated, out: &'a Output) -> Seeing<'a> {
    let r = &out.result;
    let wanted = class.class();
    let of_class = |c: &str| c == wanted.name() || (wanted == Class::Cyclist && c == "bicycle");
    Seeing {
        best: r
            .detections
            .iter()
            .map(|d| (d.box_2d.iou(&g.bbox), d))
            .max_by(|a, b| a.0.total_cmp(&b.0)),
        class_iou: r
            .detections
            .iter()
            .filter(|d| of_class(&d.class))
            .map(|d| d.box_2d.iou(&g.bbox))
            .fold(0.0f32, f32::max),
        found: r
            .objects
            .iter()
            .any(|o| o.class_id == wanted && o.box_2d.iou(&g.bbox) >= class.min_overlap()),
        written_other: r.objects.iter().any(|o| {
            o.class_id != wanted
                && o.class_id.kitti_type().is_some()
                && o.box_2d.iou(&g.bbox) >= class.min_overlap()
        }),
    }
}

/// The first stage, in pipeline order, that lost the object.
fn stage(n: &Returns, region: Option<(usize, f32)>, s: &Seeing, overlap: f32) -> Stage {
    if s.found {
        Stage::Found
    } else if n.points == 0 {
        Stage::NoPoints
    } else if n.clustered == 0 && n.ground * 2 >= n.points {
        Stage::Ground
    } else if n.clustered == 0 {
        Stage::NoCluster
    } else if region.is_none() {
        Stage::NotInRegion
    } else if s.written_other {
        Stage::WrongClass
    } else if s.class_iou >= overlap {
        Stage::DroppedInFusion
    } else if s.best.is_some_and(|(iou, _)| iou >= overlap) {
        Stage::WrongClass
    } else if s.class_iou >= LOOSE_IOU {
        Stage::LooseBox
    } else {
        Stage::NoDetection
    }
}

fn labelled(
    id: &str,
    g: &LabelObject,
    class: Evaluated,
    frame: &Frame,
    out: &Output,
    owner: &[Option<u32>],
    seg_params: &Params,
) -> Labelled {
    let n = returns_in(g, frame, out, owner);
    let region = n.cluster.and_then(|c| region_of(out, c));
    let seen = seeing(g, class, out);
    let clusters = &out.segmentation.clusters;
    Labelled {
        frame: id.to_string(),
        kind: g.kind.clone(),
        box_height_px: g.bbox.height(),
        small: g.bbox.height() < SMALL_PX,
        points: n.points,
        ground_points: n.ground,
        clustered_points: n.clustered,
        cluster: n.cluster,
        priority: n
            .cluster
            .map(|c| format!("{:?}", clusters[c as usize].priority(seg_params))),
        region,
        best_detection: seen
            .best
            .filter(|(iou, _)| *iou > 0.0)
            .map(|(iou, d)| Seen {
                class: d.class.clone(),
                score: d.score,
                iou,
            }),
        stage: stage(&n, region, &seen, class.min_overlap()),
    }
}

fn false_positive(
    id: &str,
    o: &Object,
    gt: &[LabelObject],
    out: &Output,
    seg_params: &Params,
    threshold: f32,
) -> Option<FalsePositive> {
    let class = Evaluated::of(o.class_id)?;
    let score = o.score?;
    if score < threshold {
        return None;
    }
    let overlap = class.min_overlap();
    if gt
        .iter()
        .any(|g| g.kind == class.kitti_name() && o.box_2d.iou(&g.bbox) >= overlap)
    {
        return None;
    }
    let on = match (o.source, o.clusters.first()) {
        (Source::Fused, Some(&c)) => {
            match out.segmentation.clusters[c as usize].priority(seg_params) {
                Priority::Tall => Support::TallCluster,
                Priority::Fragment => Support::Fragment,
                Priority::RoadUser => Support::RoadUser,
            }
        }
        _ => Support::NoCluster,
    };
    let over_label = gt
        .iter()
        .filter(|g| g.kind != class.kitti_name())
        .map(|g| {
            let v = if g.kind == "DontCare" {
                o.box_2d.covered_by(&g.bbox)
            } else {
                o.box_2d.iou(&g.bbox)
            };
            (v, g)
        })
        .filter(|(v, _)| *v >= 0.5)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, g)| g.kind.clone());
    Some(FalsePositive {
        frame: id.to_string(),
        class: o.class.clone(),
        score,
        box_height_px: o.box_2d.height(),
        small: o.box_2d.height() < SMALL_PX,
        on,
        over_label,
    })
}

/// Counts by row key: (all, small).
type Counts = BTreeMap<String, (usize, usize)>;

/// The explanation of every run as markdown: counts per stage and per support, runs side by
/// side, then the lost small objects of each run.
pub fn markdown(runs: &BTreeMap<String, Explanation>) -> String {
    let names: Vec<&String> = runs.keys().collect();
    let mut s = String::new();
    let mut table =
        |title: &str, first: &str, rows: &[&'static str], get: &dyn Fn(&Explanation) -> &Counts| {
            s.push_str(&format!("\n{title}\n\n| {first} |"));
            for n in &names {
                s.push_str(&format!(" {n} |"));
            }
            s.push_str(&format!("\n|---|{}\n", "---|".repeat(names.len())));
            for row in rows {
                s.push_str(&format!("| {row} |"));
                for n in &names {
                    let (a, b) = get(&runs[*n]).get(*row).copied().unwrap_or_default();
                    s.push_str(&format!(" {a} / {b} |"));
                }
                s.push('\n');
            }
        };
    table(
        "Where labelled objects were lost (all / small; first failing stage)",
        "stage",
        &Stage::ALL.map(Stage::key),
        &|e| &e.stages,
    );
    table(
        "What false positives sat on (all / small; score at or above the operating threshold)",
        "support",
        &Support::ALL.map(Support::key),
        &|e| &e.false_positives,
    );
    s.push_str("| of them over a label of another type (Van, DontCare, ...) |");
    for n in &names {
        let k = runs[*n]
            .false_positive_list
            .iter()
            .filter(|f| f.over_label.is_some())
            .count();
        s.push_str(&format!(" {k} |"));
    }
    s.push('\n');
    for n in &names {
        s.push_str(&lost_small(n, &runs[*n]));
    }
    s
}

/// The small labelled objects a run lost, as a markdown table (empty when none).
fn lost_small(run: &str, e: &Explanation) -> String {
    let lost: Vec<&Labelled> = e
        .labelled
        .iter()
        .filter(|l| l.small && l.stage != Stage::Found)
        .collect();
    if lost.is_empty() {
        return String::new();
    }
    let mut s = format!("\nSmall objects lost by {run}:\n\n| frame | type | px | points | stage | best detection |\n|---|---|---|---|---|---|\n");
    for l in lost {
        let best = l.best_detection.as_ref().map_or("-".to_string(), |d| {
            format!("{} {:.2} (IoU {:.2})", d.class, d.score, d.iou)
        });
        s.push_str(&format!(
            "| {} | {} | {:.0} | {} | {} | {} |\n",
            l.frame,
            l.kind,
            l.box_height_px,
            l.points,
            l.stage.key(),
            best
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::{Mode, Options};
    use crate::detect::Canned;
    use crate::frame::PointCloud;
    use crate::pipeline::{Config, Pipeline};
    use crate::segment::synthetic::{camera, flat, scan, SceneBox};

    /// A label for a box of the scene (axis-aligned: rotation_y pi/2), its 2D box from the
    /// projection of its corners (`frame` is shot with `camera()`).
    fn label(kind: &str, b: &SceneBox, frame: &Frame) -> LabelObject {
        LabelObject {
            kind: kind.into(),
            truncated: 0.0,
            occluded: 0,
            alpha: 0.0,
            bbox: b.image_box(),
            dimensions: [b.h, b.w, b.l],
            location: frame.calib.velo_to_cam([b.cx, b.cy, b.bottom]),
            rotation_y: std::f32::consts::FRAC_PI_2,
            score: None,
        }
    }

    #[test]
    fn each_loss_is_told_at_its_stage() {
        let bx = |cx, cy, l, w, h| SceneBox {
            cx,
            cy,
            l,
            w,
            h,
            bottom: -1.73,
        };
        let car = bx(12.0, 2.0, 4.0, 1.7, 1.5);
        // A person against a 2.6 m post: one cluster too tall for a road user, the first
        // ROI the planner leaves out when pixels are short.
        let tall = bx(10.0, -4.0, 0.6, 0.6, 2.6);
        // A "person" 0.3 m high: too low to be kept as a cluster.
        let low = bx(8.0, -1.5, 0.4, 0.4, 0.3);
        // A person with nothing there.
        let empty = bx(15.0, 5.0, 0.6, 0.6, 1.7);
        let frame = Frame {
            points: PointCloud::from_points(scan(flat, &[car, tall, low], 2000)),
            image: image::RgbImage::new(1242, 375),
            calib: camera(),
        };
        let gt = vec![
            label("Car", &car, &frame),
            label("Pedestrian", &tall, &frame),
            label("Pedestrian", &low, &frame),
            label("Pedestrian", &empty, &frame),
        ];
        let mut config = Config::default();
        // Pixels for one region only, and no coarse look: the tall cluster's ROI is left out.
        config.regions.pixel_budget = 0.08;
        config.regions.coarse_pixel_budget = 0.0;
        let seg_params = config.segment.clone();
        let mut p = Pipeline::new(Box::new(Canned(Vec::new())), config);
        let out = p
            .run(
                &frame,
                &Options {
                    mode: Mode::Ryolo,
                    ..Options::default()
                },
            )
            .unwrap();
        let mut e = Explanation::default();
        e.add("synthetic", &gt, &frame, &out, &seg_params, 0.3);
        let stages: Vec<Stage> = e.labelled.iter().map(|l| l.stage).collect();
        assert_eq!(
            stages,
            [
                Stage::NoDetection,
                Stage::NotInRegion,
                Stage::NoCluster,
                Stage::NoPoints
            ],
            "{:#?}\nregions {:?}",
            e.labelled,
            out.result.regions
        );
        assert_eq!(e.labelled[1].priority.as_deref(), Some("Tall"));
        assert!(e.labelled[0].region.is_some());
        assert!(e.labelled[2].points > 0 && e.labelled[2].clustered_points == 0);
        assert_eq!(e.stages["no_points"], (1, 0));
        assert!(e.false_positive_list.is_empty());
    }

    #[test]
    fn a_label_written_as_another_class_is_wrong_class_not_dropped() {
        // A walker whose person detection fits (IoU 0.8) but whose object a class rule made a
        // cyclist: the class is what was lost, not the detection.
        let n = Returns {
            points: 40,
            ground: 0,
            clustered: 40,
            cluster: Some(0),
        };
        let seen = |written_other| Seeing {
            best: None,
            class_iou: 0.8,
            found: false,
            written_other,
        };
        assert_eq!(
            stage(&n, Some((0, 1.0)), &seen(true), 0.5),
            Stage::WrongClass
        );
        assert_eq!(
            stage(&n, Some((0, 1.0)), &seen(false), 0.5),
            Stage::DroppedInFusion
        );
    }
}
