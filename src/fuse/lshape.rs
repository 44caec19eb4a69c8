//! The footprint's rectangle: Zhang et al.'s search-based L-shape fit ("Efficient L-Shape
//! Fitting for Vehicle Detection Using Laser Scanners", 2017) with their closeness criterion.

/// A footprint's rectangle: its centre, the lengths of its sides a and b, and side a's angle
/// (radians, within a few degrees of [0, pi/2)).
pub(super) type Rectangle = ([f32; 2], [f32; 2], f32);

/// Headings tried over a quarter turn by the L-shape search (3 degrees apart) ...
const L_SHAPE_STEPS: usize = 30;
/// ... then in steps this many times finer either side of the best (0.5 degrees).
const L_SHAPE_REFINE: usize = 6;
/// Points nearer an edge than this count as on it (beam noise), in the closeness criterion.
const L_SHAPE_MIN_DIST_M: f32 = 0.01;

/// Zhang et al.'s closeness of points (`a`, `b`: their coordinates in a rectangle's axes,
/// `lo` and `hi` their extent) to the rectangle: on each axis the nearer of its two edges for
/// the set as a whole, then per point the nearer of those two edges; the sum of inverse
/// distances. Sums run in `LANES` partial sums, so the loops vectorize.
fn closeness(a: &[f32], b: &[f32], lo: [f32; 2], hi: [f32; 2]) -> f32 {
    let (mut to_lo, mut to_hi) = ([[0.0f32; LANES]; 2], [[0.0f32; LANES]; 2]);
    for (k, v) in [a, b].into_iter().enumerate() {
        let (ca, cb) = (v.chunks_exact(LANES), v.chunks_exact(LANES).remainder());
        for c in ca {
            for l in 0..LANES {
                to_lo[k][l] += (c[l] - lo[k]) * (c[l] - lo[k]);
                to_hi[k][l] += (hi[k] - c[l]) * (hi[k] - c[l]);
            }
        }
        for (l, &x) in cb.iter().enumerate() {
            to_lo[k][l] += (x - lo[k]) * (x - lo[k]);
            to_hi[k][l] += (hi[k] - x) * (hi[k] - x);
        }
    }
    // Per axis: the edge the points lie along (its coordinate and which way is inside).
    let edge = |k: usize| {
        if to_lo[k].iter().sum::<f32>() <= to_hi[k].iter().sum::<f32>() {
            (lo[k], 1.0)
        } else {
            (hi[k], -1.0)
        }
    };
    let (e0, e1) = (edge(0), edge(1));
    let inverse = |x: f32, y: f32| {
        let d0 = (x - e0.0) * e0.1;
        let d1 = (y - e1.0) * e1.1;
        1.0 / d0.min(d1).max(L_SHAPE_MIN_DIST_M)
    };
    let mut sum = [0.0f32; LANES];
    let n = a.len() - a.len() % LANES;
    for (ca, cb) in a[..n].chunks_exact(LANES).zip(b[..n].chunks_exact(LANES)) {
        for l in 0..LANES {
            sum[l] += inverse(ca[l], cb[l]);
        }
    }
    for (l, (&x, &y)) in a[n..].iter().zip(&b[n..]).enumerate() {
        sum[l] += inverse(x, y);
    }
    sum.iter().sum()
}

/// Partial sums in `closeness`.
const LANES: usize = 8;

/// The least and the greatest of `v` (infinite when empty), in `LANES` partial ones. The
/// points are finite (the scan parser refuses others), so plain comparisons do, and they
/// compile to vector min and max where `f32::min`'s NaN rule does not.
fn span(v: &[f32]) -> (f32, f32) {
    let (mut lo, mut hi) = ([f32::INFINITY; LANES], [f32::NEG_INFINITY; LANES]);
    let chunks = v.chunks_exact(LANES);
    let mut take = |l: usize, x: f32| {
        lo[l] = if x < lo[l] { x } else { lo[l] };
        hi[l] = if x > hi[l] { x } else { hi[l] };
    };
    for (l, &x) in chunks.remainder().iter().enumerate() {
        take(l, x);
    }
    for c in chunks {
        for (l, &x) in c.iter().enumerate() {
            take(l, x);
        }
    }
    let lo = lo.iter().fold(f32::INFINITY, |m, &x| m.min(x));
    let hi = hi.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x));
    (lo, hi)
}

/// The rectangle the points `xy` hug: the heading of best closeness over a quarter turn, in
/// coarse steps then fine ones around the best (at most 511 points are scored: a larger
/// footprint is thinned evenly), and the points' extent along it.
pub(super) fn fit(xy: &[[f32; 2]]) -> Rectangle {
    let step = (xy.len() / 256).max(1);
    let (xs, ys): (Vec<f32>, Vec<f32>) = xy.iter().step_by(step).map(|q| (q[0], q[1])).unzip();
    let (mut a, mut b) = (vec![0.0f32; xs.len()], vec![0.0f32; xs.len()]);
    let mut score_at = |th: f32| {
        let (s, c) = th.sin_cos();
        for (((u, v), &x), &y) in a.iter_mut().zip(b.iter_mut()).zip(&xs).zip(&ys) {
            *u = c * x + s * y;
            *v = -s * x + c * y;
        }
        let ((alo, ahi), (blo, bhi)) = (span(&a), span(&b));
        let (lo, hi) = ([alo, blo], [ahi, bhi]);
        closeness(&a, &b, lo, hi)
    };
    // Coarse steps over the quarter turn, then fine ones around the best.
    let coarse = std::f32::consts::FRAC_PI_2 / L_SHAPE_STEPS as f32;
    let mut best = (f32::NEG_INFINITY, 0.0f32);
    for k in 0..L_SHAPE_STEPS {
        let th = k as f32 * coarse;
        let score = score_at(th);
        if score > best.0 {
            best = (score, th);
        }
    }
    let fine = coarse / L_SHAPE_REFINE as f32;
    let around = best.1;
    for k in 1..L_SHAPE_REFINE {
        for th in [around - k as f32 * fine, around + k as f32 * fine] {
            let score = score_at(th);
            if score > best.0 {
                best = (score, th);
            }
        }
    }
    let th = best.1;
    let (s, c) = th.sin_cos();
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for q in xy {
        let a = c * q[0] + s * q[1];
        let b = -s * q[0] + c * q[1];
        lo = [lo[0].min(a), lo[1].min(b)];
        hi = [hi[0].max(a), hi[1].max(b)];
    }
    let (ca, cb) = ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0);
    let ext = [hi[0] - lo[0], hi[1] - lo[1]];
    ([c * ca - s * cb, s * ca + c * cb], ext, th)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// By hand: five points on the edges x = 0 and y = 0 (each 0.01 m or nearer: 100 each) and
    /// one at (1, 1) (1 m from both: 1); the extent [0, 2] x [0, 1.5]. Twice over, the lanes'
    /// path and the remainder's both run.
    #[test]
    fn closeness_sums_inverse_distances_to_the_edges_the_points_hug() {
        let pts = [
            [0.0, 0.5],
            [0.0, 1.0],
            [0.0, 1.5],
            [1.0, 0.0],
            [2.0, 0.0],
            [1.0, 1.0],
        ];
        for copies in [1, 2] {
            let (a, b): (Vec<f32>, Vec<f32>) = (0..copies)
                .flat_map(|_| pts.iter().map(|p: &[f32; 2]| (p[0], p[1])))
                .unzip();
            let ((alo, ahi), (blo, bhi)) = (span(&a), span(&b));
            assert_eq!((alo, ahi, blo, bhi), (0.0, 2.0, 0.0, 1.5));
            let c = closeness(&a, &b, [alo, blo], [ahi, bhi]);
            assert!((c - 501.0 * copies as f32).abs() < 1e-2, "{c}");
        }
        assert_eq!(span(&[]), (f32::INFINITY, f32::NEG_INFINITY));
    }
}
