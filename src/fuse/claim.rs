//! Who owns which points. Detections claim, best first, the clusters they explain and the
//! free points inside their boxes; what no detection explains stays an obstacle.
//!
//! Whole candidates: clusters mostly inside the detection (over-segmented parts of it).
//! Partial candidates: clusters the detection lies mostly inside (two people in one cluster,
//! a person against a hedge); they give only their points inside the box. The candidate with
//! most free points inside the box sets the depth; the others join within the class's depth
//! tolerance behind it (the paper's Fig. 5 -> Fig. 6).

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

/// The clusters a detection explains and the free points it takes from them.
pub(super) fn claim(d: &Candidate, seg: &Segmentation, claims: &Claims, p: &FuseParams) -> Claim {
    let cands = candidates(d, seg, claims, p);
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
    let Some((_, primary)) = cands
        .iter()
        .map(|&(i, _)| (free_inside(i).count(), i))
        .filter(|&(n, _)| n > 0)
        .max()
    else {
        return out;
    };
    let base = free_inside(primary)
        .map(|&vi| seg.at(vi).range)
        .fold(f32::INFINITY, f32::min);
    let tol = p.depth_tolerance(d.class);
    let near = |r: f32| r >= base - p.depth_slack_m && r <= base + tol;
    for &(i, is_whole) in &cands {
        let c = seg.cluster(i);
        let before = out.points.len();
        if is_whole && near(c.distance) {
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
            box_3d: Some(geom.box3d(Class::Obstacle, input.calib, p, false)),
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
