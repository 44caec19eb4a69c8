//! Each labelled object's first losing stage and each false positive's support, from the
//! run's clusters, regions and detections.

use super::*;

/// Which kept cluster owns each view point (`None`: ground, background or unclustered).
pub(super) fn owners(out: &Output) -> Vec<Option<u32>> {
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
pub(super) struct Returns {
    pub points: usize,
    pub ground: usize,
    pub clustered: usize,
    /// The kept cluster holding most of them.
    pub cluster: Option<u32>,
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
    region_holding(out, &out.segmentation.clusters[cluster as usize].image_box)
}

/// The first detector region holding half of `b`: its index and scale.
fn region_holding(out: &Output, b: &crate::api::Box2) -> Option<(usize, f32)> {
    out.result
        .regions
        .iter()
        .enumerate()
        .find(|(_, reg)| b.covered_by(&reg.box_2d) >= 0.5)
        .map(|(i, reg)| (i, reg.scale))
}

/// What the detector and fusion made of a labelled box.
pub(super) struct Seeing<'a> {
    /// The detection of any class overlapping it most, with its IoU.
    pub best: Option<(f32, &'a crate::api::Detection)>,
    /// The best IoU of a detection of its class (a cyclist's: a person or a bicycle).
    pub class_iou: f32,
    /// An object of its class overlaps it by the class's KITTI overlap ...
    pub found: bool,
    /// ... or one of another road-user class does (a class rule changed it, or the detector).
    pub written_other: bool,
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
pub(super) fn stage(n: &Returns, region: Option<(usize, f32)>, s: &Seeing, overlap: f32) -> Stage {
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

pub(super) fn labelled(
    id: &str,
    g: &LabelObject,
    class: Evaluated,
    frame: &Frame,
    out: &Output,
    owner: &[Option<u32>],
    seg_params: &Params,
) -> Labelled {
    let n = returns_in(g, frame, out, owner);
    // Without a cluster, the region that holds its box (the far band's) saw it.
    let region = match n.cluster {
        Some(c) => region_of(out, c),
        None => region_holding(out, &g.bbox),
    };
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

pub(super) fn false_positive(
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
