//! Who owns which points. Detections claim, best first, the clusters they explain and the
//! free points inside their boxes; what no detection explains stays an obstacle.
//!
//! Whole candidates: clusters mostly inside the detection (over-segmented parts of it), unless
//! another person box still to claim is centred on them (two walkers, one half hidden behind
//! the other). Partial candidates: clusters the detection lies mostly inside (two people in
//! one cluster, a person against a hedge); they give only their points inside the box. The
//! candidate whose image box best fits the detection's sets the depth; the others join within
//! the class's depth tolerance behind it (the paper's Fig. 5 -> Fig. 6).

use super::lshape;
use super::shape::Geometry;
use super::{Candidate, Found, FuseInput, FuseParams};
use crate::api::{Box2, Class, Source};
use crate::segment::{Cluster, ClusterId, Segmentation, ViewIdx};

/// Which points and clusters objects have taken so far.
pub(super) struct Claims {
    /// Per view point (`ViewIdx`).
    used: Vec<bool>,
    /// Per cluster (`ClusterId`): taken whole by an object.
    whole: Vec<bool>,
}

/// The clusters and points one detection takes.
pub(super) struct Claim {
    pub members: Vec<ClusterId>,
    /// The members taken whole.
    pub whole: Vec<ClusterId>,
    pub points: Vec<ViewIdx>,
}

impl Claims {
    /// Nothing taken yet.
    pub fn new(seg: &Segmentation) -> Claims {
        Claims {
            used: vec![false; seg.view.len()],
            whole: vec![false; seg.clusters.len()],
        }
    }

    fn is_used(&self, vi: ViewIdx) -> bool {
        self.used[vi.get()]
    }

    fn is_whole(&self, c: ClusterId) -> bool {
        self.whole[c.get()]
    }

    /// Marks the claim's points and whole clusters taken, and labels its points `class`.
    pub fn take(&mut self, claim: &Claim, class: Class, seg: &Segmentation, labels: &mut [Class]) {
        for &vi in &claim.points {
            self.used[vi.get()] = true;
            labels[seg.at(vi).idx.get()] = class;
        }
        for &c in &claim.whole {
            self.whole[c.get()] = true;
        }
    }
}

/// The clusters a detection explains and the free points it takes from them; `pending` are
/// the detections ranked below it, still to claim.
pub(super) fn claim(
    d: &Candidate,
    pending: &[Candidate],
    input: &FuseInput,
    claims: &Claims,
    p: &FuseParams,
) -> Claim {
    let seg = input.seg;
    let mut cands = candidates(d, seg, claims, p);
    if p.share_people_clusters {
        let people = pending
            .iter()
            .filter(|e| matches!(e.class, Class::Pedestrian | Class::Cyclist))
            .filter(|e| e.score >= input.score_threshold);
        for (i, whole) in &mut cands {
            *whole &= !holds_another_person(d, seg.cluster(*i), people.clone());
        }
    }
    let free = |vi: &&ViewIdx| !claims.is_used(**vi);
    let inside = |vi: &&ViewIdx| p.in_box(seg.at(**vi), &d.bbox);
    let free_inside = |i: ClusterId| {
        seg.cluster(i)
            .view_points
            .iter()
            .filter(free)
            .filter(inside)
    };
    let mut out = Claim {
        members: Vec::new(),
        whole: Vec::new(),
        points: Vec::new(),
    };
    // The depth is set by the cluster that best fits the box (a far car's few returns, not
    // the pole or hedge half in front of it), or by the one with most free points inside.
    let fit = |i: ClusterId| {
        if p.primary_best_fit {
            seg.cluster(i).image_box.iou(&d.bbox)
        } else {
            0.0
        }
    };
    let Some((_, _, primary)) = cands
        .iter()
        .map(|&(i, _)| (fit(i), free_inside(i).count(), i))
        .filter(|&(_, n, _)| n > 0)
        .max_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))))
    else {
        return out;
    };
    let base = free_inside(primary)
        .map(|&vi| seg.at(vi).range)
        .fold(f32::INFINITY, f32::min);
    let tol = p.depth_tolerance(d.class);
    let near = |r: f32| r >= base - p.depth_slack_m && r <= base + tol;
    let mut chained = chain(&cands, primary, seg, near, p);
    if d.class == Class::Car {
        keep_car_narrow(&mut chained, primary, seg, claims, p);
    }
    for &(i, is_whole) in &cands {
        let c = seg.cluster(i);
        let before = out.points.len();
        if chained.contains(&i) {
            out.points.extend(c.view_points.iter().filter(free));
            out.whole.push(i);
        } else if !is_whole || i == primary {
            out.points
                .extend(free_inside(i).copied().filter(|&vi| near(seg.at(vi).range)));
        }
        if out.points.len() > before {
            out.members.push(i);
        }
    }
    out.members.sort_unstable();
    out
}

/// The whole candidates within depth that join the object (all the whole claims the caller
/// makes: `near` their distance and chained): in order of distance, each one
/// starting within `fuse.chain_gap_m` of the farthest return of the primary cluster and those
/// joined before it (a truck's cab and trailer follow on; the car queued behind it does not).
fn chain(
    cands: &[(ClusterId, bool)],
    primary: ClusterId,
    seg: &Segmentation,
    near: impl Fn(f32) -> bool,
    p: &FuseParams,
) -> Vec<ClusterId> {
    let far_end = |i: ClusterId| {
        seg.cluster(i)
            .view_points
            .iter()
            .map(|&vi| seg.at(vi).range)
            .fold(f32::NEG_INFINITY, f32::max)
    };
    let mut whole: Vec<ClusterId> = cands
        .iter()
        .filter(|&&(i, w)| w && near(seg.cluster(i).distance))
        .map(|&(i, _)| i)
        .collect();
    if p.chain_gap_m <= 0.0 {
        return whole;
    }
    whole.sort_by(|&a, &b| seg.cluster(a).distance.total_cmp(&seg.cluster(b).distance));
    let mut reach = far_end(primary).max(seg.cluster(primary).distance);
    let mut out = Vec::with_capacity(whole.len());
    for i in whole {
        if i == primary || seg.cluster(i).distance <= reach + p.chain_gap_m {
            reach = reach.max(far_end(i));
            out.push(i);
        }
    }
    out
}

/// Drops from `chained` (in joining order) each cluster that would make the car's footprint
/// wider than any car (`FuseParams::wider_than_a_car`, on the L-shape fit's sides):
/// over-segmented parts of a car lie within its width, a cluster beside it does not. A
/// primary cluster already wider (a car with the hedge behind it in one cluster) says
/// nothing, and all stay.
fn keep_car_narrow(
    chained: &mut Vec<ClusterId>,
    primary: ClusterId,
    seg: &Segmentation,
    claims: &Claims,
    p: &FuseParams,
) {
    if chained.len() < 2 || p.join_max_car_width_m <= 0.0 {
        return;
    }
    // The footprint only: the fit reads x and y.
    let free_xy = |i: ClusterId| {
        seg.cluster(i)
            .view_points
            .iter()
            .filter(|&&vi| !claims.is_used(vi))
            .map(|&vi| [seg.at(vi).x, seg.at(vi).y])
    };
    let narrow = |xy: &[[f32; 2]]| !p.wider_than_a_car(lshape::fit(xy).1);
    let mut xy: Vec<[f32; 2]> = free_xy(primary).collect();
    if !narrow(&xy) {
        return;
    }
    chained.retain(|&i| {
        if i == primary {
            return true;
        }
        let before = xy.len();
        xy.extend(free_xy(i));
        let fits = narrow(&xy);
        if !fits {
            xy.truncate(before);
        }
        fits
    });
}

/// The clusters a detection may claim from: `true` for a whole candidate (mostly inside its
/// box), `false` for a partial one (the box mostly inside it, or, when no box matches, one
/// with the gate's share of its points inside the box).
fn candidates(
    d: &Candidate,
    seg: &Segmentation,
    claims: &Claims,
    p: &FuseParams,
) -> Vec<(ClusterId, bool)> {
    let mut cands: Vec<(ClusterId, bool)> = Vec::new();
    for (i, c) in seg.clusters_by_id() {
        let b = &c.image_box;
        if claims.is_whole(i) || b.intersection(&d.bbox) <= 0.0 {
            continue;
        }
        if b.covered_by(&d.bbox) >= p.cover {
            cands.push((i, true));
        } else if d.bbox.covered_by(b) >= p.cover {
            cands.push((i, false));
        }
    }
    if cands.is_empty() && p.gate_point_share > 0.0 && !holds_claimed_points(d, seg, claims, p) {
        let matches = p.point_share_matches(&d.bbox, seg);
        cands.extend(matches.filter(|&i| !claims.is_whole(i)).map(|i| (i, false)));
    }
    cands
}

/// Is one of `people` centred on the cluster's image box but off `d`'s box: a second person
/// in the same cluster, not a duplicate of `d`?
fn holds_another_person<'a>(
    d: &Candidate,
    c: &Cluster,
    mut people: impl Iterator<Item = &'a Candidate>,
) -> bool {
    people.any(|e| {
        let (u, v) = ((e.bbox.x1 + e.bbox.x2) / 2.0, (e.bbox.y1 + e.bbox.y2) / 2.0);
        c.image_box.contains(u, v, 0.0) && !d.bbox.contains(u, v, 0.0)
    })
}

/// Does the detection's box hold a point a better-ranked object took (it is a duplicate or
/// a part of that object)? Objects take only clusters' points, so only those are looked at.
fn holds_claimed_points(
    d: &Candidate,
    seg: &Segmentation,
    claims: &Claims,
    p: &FuseParams,
) -> bool {
    seg.clusters.iter().flat_map(|c| &c.view_points).any(|&vi| {
        let vp = seg.at(vi);
        claims.is_used(vi) && !vp.ground && p.in_box(vp, &d.bbox)
    })
}

/// What no detection explained stays an obstacle: whole clusters, and what is left of partly
/// claimed ones when it is still an object's worth of points.
pub(super) fn leftover_obstacles<'a>(
    input: &'a FuseInput,
    claims: &'a Claims,
    p: &'a FuseParams,
) -> impl Iterator<Item = Found> + 'a {
    let seg = input.seg;
    seg.clusters_by_id().filter_map(move |(i, c)| {
        if claims.is_whole(i) {
            return None;
        }
        let rest: Vec<ViewIdx> = c
            .view_points
            .iter()
            .copied()
            .filter(|&vi| !claims.is_used(vi))
            .collect();
        let partly = rest.len() < c.view_points.len();
        if rest.is_empty() || (partly && rest.len() < input.min_points) {
            return None;
        }
        let geom = Geometry::of(&rest, seg, c.ground_z);
        let box_2d = if partly {
            rest.iter()
                .map(|&vi| seg.at(vi))
                .fold(Box2::empty(), |b, vp| b.add_pixel(vp.u, vp.v))
        } else {
            c.image_box
        };
        Some(Found {
            class: Class::Obstacle.name(),
            class_id: Class::Obstacle,
            score: None,
            camera_score: None,
            source: Source::Lidar,
            box_2d,
            clusters: vec![i],
            num_points: rest.len() as u32,
            box_3d: Some(geom.box3d(Class::Obstacle, input.calib, input.image.width, p, false)),
            distance_m: Some(geom.distance),
            class_evidence: Default::default(),
        })
    })
}

/// The clusters' ground height, weighted by their points.
pub(super) fn weighted_ground<'a>(clusters: impl Iterator<Item = &'a Cluster>) -> f32 {
    let (mut s, mut n) = (0.0f32, 0usize);
    for c in clusters {
        s += c.ground_z * c.points.len() as f32;
        n += c.points.len();
    }
    s / n.max(1) as f32
}

#[cfg(test)]
#[path = "claim_tests.rs"]
mod tests;
