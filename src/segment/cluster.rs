//! Per-layer segmentation and the merging of segments across neighbouring layers.
//!
//! Each ring's non-ground returns, in azimuth order, are cut into segments wherever two
//! neighbours are farther apart than the link distance. Then each return is compared with the
//! returns of nearest azimuth one and two rings below (two, so one missing return on a dark
//! surface does not split an object); close pairs join their segments (union-find). Every
//! connected set of segments is a cluster.

use super::ground::GroundGrid;
use super::{Cluster, Params, ViewIdx, ViewPoint};
use crate::api::Box2;
use std::ops::Range;

struct UnionFind(Vec<u32>);

impl UnionFind {
    fn new(n: usize) -> Self {
        UnionFind((0..n as u32).collect())
    }
    fn find(&mut self, mut a: u32) -> u32 {
        while self.0[a as usize] != a {
            let up = self.0[self.0[a as usize] as usize];
            self.0[a as usize] = up;
            a = up;
        }
        a
    }
    fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            // Smaller id as root keeps the result independent of merge order.
            let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
            self.0[hi as usize] = lo;
        }
    }
}

/// A set of view returns grouped by ring, each ring in azimuth order: what the per-ring
/// segmentation and the cross-ring merge walk.
#[derive(Debug, Clone)]
pub struct RingOrder {
    /// View indices; ring r is `order[start[r]..start[r + 1]]`.
    order: Vec<u32>,
    start: Vec<usize>,
}

impl RingOrder {
    /// The view's non-ground returns. `crop_with_rings` gives a view sorted by ring and
    /// azimuth, so the counting sort keeps each ring in order and the per-ring check finds
    /// nothing to do; any other view is sorted here.
    pub fn non_ground(view: &[ViewPoint], n_rings: usize) -> RingOrder {
        let n_rings = n_rings.max(1);
        let ring_of = |vp: &ViewPoint| (vp.ring as usize).min(n_rings - 1);
        let mut start = vec![0usize; n_rings + 1];
        for vp in view {
            if !vp.ground {
                start[ring_of(vp) + 1] += 1;
            }
        }
        for r in 0..n_rings {
            start[r + 1] += start[r];
        }
        let mut fill = start.clone();
        let mut order = vec![0u32; start[n_rings]];
        for (i, vp) in view.iter().enumerate() {
            if !vp.ground {
                let r = ring_of(vp);
                order[fill[r]] = i as u32;
                fill[r] += 1;
            }
        }
        let az = |i: &u32| view[*i as usize].azimuth;
        for r in 0..n_rings {
            let ring = &mut order[start[r]..start[r + 1]];
            if !ring.is_sorted_by(|a, b| az(a) <= az(b)) {
                ring.sort_by(|a, b| az(a).total_cmp(&az(b)));
            }
        }
        RingOrder { order, start }
    }

    /// The members for which `keep[view index]` holds, in the same order.
    pub fn subset(&self, keep: &[bool]) -> RingOrder {
        let mut order = Vec::new();
        let mut start = Vec::with_capacity(self.start.len());
        start.push(0);
        for r in 0..self.start.len() - 1 {
            let ring = &self.order[self.start[r]..self.start[r + 1]];
            order.extend(ring.iter().filter(|&&i| keep[i as usize]));
            start.push(order.len());
        }
        RingOrder { order, start }
    }

    fn ring(&self, r: usize) -> Range<usize> {
        self.start[r]..self.start[r + 1]
    }

    fn n_rings(&self) -> usize {
        self.start.len() - 1
    }
}

/// Connected sets of view returns, stored flat: component c is
/// `members[start[c]..start[c + 1]]`.
#[derive(Debug, Clone, Default)]
pub struct Components {
    members: Vec<u32>,
    start: Vec<usize>,
}

impl Components {
    pub fn len(&self) -> usize {
        self.start.len().saturating_sub(1)
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn get(&self, c: usize) -> &[u32] {
        &self.members[self.start[c]..self.start[c + 1]]
    }
    pub fn iter(&self) -> impl Iterator<Item = &[u32]> {
        (0..self.len()).map(|c| self.get(c))
    }
}

/// Clusters the non-ground returns of the view.
pub fn cluster(view: &[ViewPoint], n_rings: usize, p: &Params) -> Components {
    components(view, &RingOrder::non_ground(view, n_rings), p)
}

/// What the link test needs of a return, packed in walk order so the walks read memory
/// straight through.
#[derive(Clone, Copy)]
struct Linkable {
    x: f32,
    y: f32,
    z: f32,
    azimuth: f32,
    /// The link distance at this return's range; a pair links within the smaller of its two
    /// (the distance grows with range, so that is the one at the nearer range).
    link: f32,
}

#[inline]
fn linked(a: &Linkable, b: &Linkable) -> bool {
    let thr = a.link.min(b.link);
    let (dx, dy, dz) = (a.x - b.x, a.y - b.y, a.z - b.z);
    dx * dx + dy * dy + dz * dz < thr * thr
}

/// Segments each ring, merges segments across rings, returns the connected sets.
pub fn components(view: &[ViewPoint], ro: &RingOrder, p: &Params) -> Components {
    let pts: Vec<Linkable> = ro
        .order
        .iter()
        .map(|&i| {
            let vp = &view[i as usize];
            Linkable {
                x: vp.x,
                y: vp.y,
                z: vp.z,
                azimuth: vp.azimuth,
                link: p.link_distance_m + p.link_distance_per_m * vp.range,
            }
        })
        .collect();
    let (seg, n_seg) = ring_segments(&pts, ro);
    let mut uf = UnionFind::new(n_seg as usize);
    for r in 0..ro.n_rings() {
        for r2 in [r + 1, r + 2] {
            if r2 < ro.n_rings() {
                merge_rings(&pts, &seg, ro.ring(r), ro.ring(r2), &mut uf);
            }
        }
    }
    grouped(&ro.order, &seg, n_seg, &mut uf)
}

/// Runs of linked consecutive returns within each ring: `seg[k]` for `order[k]`, and the count.
fn ring_segments(pts: &[Linkable], ro: &RingOrder) -> (Vec<u32>, u32) {
    let mut seg = vec![0u32; pts.len()];
    let mut n_seg = 0u32;
    for r in 0..ro.n_rings() {
        let ring = ro.ring(r);
        for k in ring.clone() {
            if k == ring.start || !linked(&pts[k - 1], &pts[k]) {
                n_seg += 1;
            }
            seg[k] = n_seg - 1;
        }
    }
    (seg, n_seg)
}

/// Joins the segments of ring `a` with those of ring `b` they link to, pairing each return of
/// `a` with its neighbours in azimuth in `b` (two pointers over rings sorted by azimuth).
fn merge_rings(
    pts: &[Linkable],
    seg: &[u32],
    a: Range<usize>,
    b: Range<usize>,
    uf: &mut UnionFind,
) {
    if a.is_empty() || b.is_empty() {
        return;
    }
    // Both rings as slices of their own: the walk indexes them without bounds checks.
    let (pb, sb) = (&pts[b.clone()], &seg[b]);
    let (pa, sa) = (&pts[a.clone()], &seg[a]);
    let last = pb.len() - 1;
    // Segments are long runs, so consecutive returns mostly test the same pair of segments:
    // once a pair is joined, its further pairs are skipped unmeasured.
    let mut joined = (u32::MAX, u32::MAX);
    let mut j = 0;
    for (p, &s) in pa.iter().zip(sa) {
        while j < last && pb[j + 1].azimuth <= p.azimuth {
            j += 1;
        }
        // Candidates: the last return at or left of `p` and the next one.
        for jj in [j, (j + 1).min(last)] {
            let t = sb[jj];
            if joined != (s, t) && linked(p, &pb[jj]) {
                uf.union(s, t);
                joined = (s, t);
            }
        }
    }
}

/// The joined segments' points as components, numbered by first appearance, in one flat list
/// (a counting sort). Segments are numbered in walk order, so a component's first segment is
/// where it first appears: the roots are found once per segment, not once per return.
fn grouped(order: &[u32], seg: &[u32], n_seg: u32, uf: &mut UnionFind) -> Components {
    let mut comp_of_root = vec![u32::MAX; n_seg as usize];
    let mut comp_of_seg = vec![0u32; n_seg as usize];
    let mut n_comp = 0u32;
    for s in 0..n_seg {
        let root = uf.find(s) as usize;
        if comp_of_root[root] == u32::MAX {
            comp_of_root[root] = n_comp;
            n_comp += 1;
        }
        comp_of_seg[s as usize] = comp_of_root[root];
    }
    let mut start = vec![0usize; n_comp as usize + 1];
    for &s in seg {
        start[comp_of_seg[s as usize] as usize + 1] += 1;
    }
    for c in 0..n_comp as usize {
        start[c + 1] += start[c];
    }
    let mut fill = start.clone();
    let mut members = vec![0u32; order.len()];
    for (&i, &s) in order.iter().zip(seg) {
        let c = comp_of_seg[s as usize] as usize;
        members[fill[c]] = i;
        fill[c] += 1;
    }
    Components { members, start }
}

/// What `filter` made of the components.
#[derive(Debug, Clone, Default)]
pub struct Filtered {
    /// Kept clusters, nearest first.
    pub kept: Vec<Cluster>,
    /// The points of components removed as background.
    pub background: Vec<ViewIdx>,
    /// The points of components removed only for their size: those may hold a road user
    /// standing against a wall or hedge.
    pub oversized: Vec<ViewIdx>,
    /// The points of components removed for too few returns or too little height (a part
    /// of `background`): a far road user's few returns, or clutter.
    pub sparse: Vec<ViewIdx>,
}

fn view_ids(members: &[u32]) -> impl Iterator<Item = ViewIdx> + '_ {
    members.iter().map(|&i| ViewIdx(i))
}

/// A component's extent, image box (clipped to `image`) and the ground under its centre.
fn extent(members: &[u32], view: &[ViewPoint], grid: &GroundGrid, image: (u32, u32)) -> Cluster {
    let mut min = [f32::INFINITY; 3];
    let mut max = [f32::NEG_INFINITY; 3];
    let mut ibox = Box2::empty();
    let mut dist = f32::INFINITY;
    let (mut sx, mut sy) = (0.0f32, 0.0f32);
    for &i in members {
        let vp = &view[i as usize];
        for (k, v) in [vp.x, vp.y, vp.z].into_iter().enumerate() {
            min[k] = min[k].min(v);
            max[k] = max[k].max(v);
        }
        ibox = ibox.add_pixel(vp.u, vp.v);
        dist = dist.min(vp.range);
        sx += vp.x;
        sy += vp.y;
    }
    let n = members.len() as f32;
    let ground_z = grid.height_at(sx / n, sy / n);
    Cluster {
        points: members.iter().map(|&i| view[i as usize].idx).collect(),
        view_points: view_ids(members).collect(),
        min,
        max,
        ground_z,
        distance: dist,
        image_box: ibox.clip(image.0, image.1),
    }
}

/// Computes each cluster's extent and drops background: too few points, too low, too tall,
/// floating, or too long to be a road user. `image` is the (width, height) its image boxes
/// are clipped to.
pub fn filter(
    found: &Components,
    view: &[ViewPoint],
    grid: &GroundGrid,
    image: (u32, u32),
    p: &Params,
) -> Filtered {
    let mut out = Filtered::default();
    for members in found.iter() {
        // Most components are a few stray returns: background, without computing an extent
        // or copying their indices (the same verdict the checks below would give).
        if members.len() < p.min_points {
            out.background.extend(view_ids(members));
            out.sparse.extend(view_ids(members));
            continue;
        }
        let c = extent(members, view, grid, image);
        let ground_z = c.ground_z;
        let keep = c.points.len() >= p.min_points
            && c.height_above_ground() >= p.min_height_m
            && c.height_above_ground() <= p.max_height_m
            && c.min[2] - ground_z <= p.max_floor_gap_m
            && c.length() <= p.max_length_m
            && c.length() >= p.min_footprint_m;
        let too_big = c.points.len() >= p.min_points
            && (c.length() > p.max_length_m || c.height_above_ground() > p.max_height_m);
        if keep {
            out.kept.push(c);
        } else if too_big {
            out.oversized.extend_from_slice(&c.view_points);
        } else {
            out.background.extend_from_slice(&c.view_points);
            if c.height_above_ground() < p.min_height_m {
                out.sparse.extend_from_slice(&c.view_points);
            }
        }
    }
    out.kept.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    out
}
