//! Per-layer segmentation and the merging of segments across neighbouring layers.
//!
//! Each ring's non-ground returns, in azimuth order, are cut into segments wherever two
//! neighbours are farther apart than the link distance. Then each return is compared with the
//! returns of nearest azimuth one and two rings below (two, so one missing return on a dark
//! surface does not split an object); close pairs join their segments (union-find). Every
//! connected set of segments is a cluster.

use super::ground::GroundGrid;
use super::{Cluster, Params, ViewPoint};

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

#[inline]
fn close(a: &ViewPoint, b: &ViewPoint, p: &Params) -> bool {
    let thr = p.link_distance_m + p.link_distance_per_m * a.range.min(b.range);
    let (dx, dy, dz) = (a.x - b.x, a.y - b.y, a.z - b.z);
    dx * dx + dy * dy + dz * dz < thr * thr
}

/// Returns the clusters as lists of view-point indices.
pub fn cluster(view: &[ViewPoint], ground: &[bool], n_rings: usize, p: &Params) -> Vec<Vec<u32>> {
    let n_rings = n_rings.max(1);
    // Counting sort of the non-ground returns by ring.
    let mut start = vec![0usize; n_rings + 1];
    for (vp, g) in view.iter().zip(ground) {
        if !g {
            start[(vp.ring as usize).min(n_rings - 1) + 1] += 1;
        }
    }
    for r in 0..n_rings {
        start[r + 1] += start[r];
    }
    let mut fill = start.clone();
    let mut order = vec![0u32; start[n_rings]];
    for (i, (vp, g)) in view.iter().zip(ground).enumerate() {
        if !g {
            let r = (vp.ring as usize).min(n_rings - 1);
            order[fill[r]] = i as u32;
            fill[r] += 1;
        }
    }
    // Azimuth order within each ring. The scan order is nearly that already (the seam straight
    // ahead splits it in two runs), which the sort detects and merges cheaply.
    for r in 0..n_rings {
        order[start[r]..start[r + 1]].sort_unstable_by(|&a, &b| {
            view[a as usize]
                .azimuth
                .total_cmp(&view[b as usize].azimuth)
        });
    }

    // Segments within each ring: `seg[k]` for `order[k]`.
    let mut seg = vec![0u32; order.len()];
    let mut n_seg = 0u32;
    for r in 0..n_rings {
        for k in start[r]..start[r + 1] {
            if k == start[r] || !close(&view[order[k - 1] as usize], &view[order[k] as usize], p) {
                n_seg += 1;
            }
            seg[k] = n_seg - 1;
        }
    }

    // Merge across rings r -> r+1 and r+2 by nearest azimuth (two pointers over sorted rings).
    let mut uf = UnionFind::new(n_seg as usize);
    for r in 0..n_rings {
        for dr in 1..=2 {
            let r2 = r + dr;
            if r2 >= n_rings {
                continue;
            }
            let (a0, a1) = (start[r], start[r + 1]);
            let (b0, b1) = (start[r2], start[r2 + 1]);
            if a0 == a1 || b0 == b1 {
                continue;
            }
            let mut j = b0;
            for k in a0..a1 {
                let a = &view[order[k] as usize];
                while j + 1 < b1 && view[order[j + 1] as usize].azimuth <= a.azimuth {
                    j += 1;
                }
                // Candidates: the last return at or left of `a` and the next one.
                for jj in [j, j + 1] {
                    if jj < b1 && seg_root_differs(&mut uf, seg[k], seg[jj]) {
                        let b = &view[order[jj] as usize];
                        if close(a, b, p) {
                            uf.union(seg[k], seg[jj]);
                        }
                    }
                }
            }
        }
    }

    // Components -> clusters.
    let mut comp_of_root = vec![u32::MAX; n_seg as usize];
    let mut clusters: Vec<Vec<u32>> = Vec::new();
    for k in 0..order.len() {
        let root = uf.find(seg[k]) as usize;
        if comp_of_root[root] == u32::MAX {
            comp_of_root[root] = clusters.len() as u32;
            clusters.push(Vec::new());
        }
        clusters[comp_of_root[root] as usize].push(order[k]);
    }
    clusters
}

#[inline]
fn seg_root_differs(uf: &mut UnionFind, a: u32, b: u32) -> bool {
    uf.find(a) != uf.find(b)
}

/// Computes each cluster's extent and drops background: too few points, too low, too tall,
/// floating, or too long to be a road user. Returns (kept clusters sorted by distance, view
/// indices of the removed clusters' points, view indices of the clusters removed only for
/// their size: those may hold a road user standing against a wall or hedge).
pub fn filter(
    found: Vec<Vec<u32>>,
    view: &[ViewPoint],
    grid: &GroundGrid,
    p: &Params,
) -> (Vec<Cluster>, Vec<u32>, Vec<u32>) {
    let mut kept = Vec::new();
    let mut background = Vec::new();
    let mut oversized = Vec::new();
    for members in found {
        // Most components are a few stray returns: background, without computing an extent
        // or copying their indices (the same verdict the checks below would give).
        if members.len() < p.min_points {
            background.extend_from_slice(&members);
            continue;
        }
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        let mut ibox = [
            f32::INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
        ];
        let mut dist = f32::INFINITY;
        let (mut sx, mut sy) = (0.0f32, 0.0f32);
        for &i in &members {
            let vp = &view[i as usize];
            for (k, v) in [vp.x, vp.y, vp.z].into_iter().enumerate() {
                min[k] = min[k].min(v);
                max[k] = max[k].max(v);
            }
            ibox = [
                ibox[0].min(vp.u),
                ibox[1].min(vp.v),
                ibox[2].max(vp.u),
                ibox[3].max(vp.v),
            ];
            dist = dist.min(vp.range);
            sx += vp.x;
            sy += vp.y;
        }
        let n = members.len() as f32;
        let ground_z = grid.height_at(sx / n, sy / n);
        let c = Cluster {
            points: members.iter().map(|&i| view[i as usize].idx).collect(),
            view_points: members,
            min,
            max,
            ground_z,
            distance: dist,
            image_box: ibox,
        };
        let keep = c.points.len() >= p.min_points
            && c.height_above_ground() >= p.min_height_m
            && c.height_above_ground() <= p.max_height_m
            && c.min[2] - ground_z <= p.max_floor_gap_m
            && c.length() <= p.max_length_m
            && c.length() >= p.min_footprint_m;
        let too_big = c.points.len() >= p.min_points
            && (c.length() > p.max_length_m || c.height_above_ground() > p.max_height_m);
        if keep {
            kept.push(c);
        } else if too_big {
            oversized.extend_from_slice(&c.view_points);
        } else {
            background.extend_from_slice(&c.view_points);
        }
    }
    kept.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    (kept, background, oversized)
}
