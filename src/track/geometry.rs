//! 3D boxes in KITTI's rectified camera frame (x right, y down, z forward; `x y z` the bottom
//! centre, `ry` the rotation about y) and their overlaps: 3D IoU (the bird's-eye rectangles'
//! intersection times the vertical overlap) and 3D GIoU (less the share of the enclosing volume
//! that neither fills).

use std::f64::consts::PI;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Box3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub h: f64,
    pub w: f64,
    pub l: f64,
    pub ry: f64,
}

type Pt = (f64, f64);

/// An angle in (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let r = (a + PI).rem_euclid(2.0 * PI) - PI;
    if r <= -PI {
        r + 2.0 * PI
    } else {
        r
    }
}

impl Box3 {
    /// The 3D box a KITTI DontCare line carries (every size -1, the position -1000).
    pub const DONTCARE: Box3 = Box3 {
        x: -1000.0,
        y: -1000.0,
        z: -1000.0,
        h: -1.0,
        w: -1.0,
        l: -1.0,
        ry: -10.0,
    };

    /// A box with a size of zero or less (KITTI's DontCare areas carry -1) has no volume.
    fn degenerate(&self) -> bool {
        !(self.h > 0.0 && self.w > 0.0 && self.l > 0.0)
    }

    pub fn volume(&self) -> f64 {
        if self.degenerate() {
            0.0
        } else {
            self.h * self.w * self.l
        }
    }

    /// The footprint's corners in the x-z plane, counter-clockwise: the length lies along the
    /// heading (`ry` 0 faces +x).
    pub fn bev(&self) -> [Pt; 4] {
        let (s, c) = self.ry.sin_cos();
        let (dl, dw) = (self.l / 2.0, self.w / 2.0);
        let corner = |a: f64, b: f64| (self.x + c * a + s * b, self.z - s * a + c * b);
        let mut p = [
            corner(dl, dw),
            corner(-dl, dw),
            corner(-dl, -dw),
            corner(dl, -dw),
        ];
        if signed_area(&p) < 0.0 {
            p.reverse();
        }
        p
    }

    /// The vertical span (top, bottom): y points down, so the top is `y - h`.
    fn span(&self) -> (f64, f64) {
        (self.y - self.h, self.y)
    }
}

fn signed_area(p: &[Pt]) -> f64 {
    let n = p.len();
    (0..n)
        .map(|i| {
            let (a, b) = (p[i], p[(i + 1) % n]);
            a.0 * b.1 - b.0 * a.1
        })
        .sum::<f64>()
        / 2.0
}

fn cross(o: Pt, a: Pt, b: Pt) -> f64 {
    (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
}

/// At most this many corners come out of clipping one quadrilateral by another.
const MAX_CORNERS: usize = 16;

/// A small polygon kept on the stack (the tracker compares thousands of pairs a second).
#[derive(Clone, Copy)]
struct Poly {
    p: [Pt; MAX_CORNERS],
    n: usize,
}

impl Poly {
    fn of(points: &[Pt]) -> Poly {
        let mut p = [(0.0, 0.0); MAX_CORNERS];
        p[..points.len()].copy_from_slice(points);
        Poly { p, n: points.len() }
    }

    fn push(&mut self, q: Pt) {
        if self.n < MAX_CORNERS {
            self.p[self.n] = q;
            self.n += 1;
        }
    }

    fn points(&self) -> &[Pt] {
        &self.p[..self.n]
    }
}

/// `subject` clipped by the convex, counter-clockwise polygon `window` (Sutherland-Hodgman).
fn clip(subject: &[Pt], window: &[Pt]) -> Poly {
    let mut out = Poly::of(subject);
    for i in 0..window.len() {
        let (a, b) = (window[i], window[(i + 1) % window.len()]);
        let input = out;
        out.n = 0;
        let pts = input.points();
        for j in 0..pts.len() {
            let (p, q) = (pts[j], pts[(j + 1) % pts.len()]);
            let (cp, cq) = (cross(a, b, p), cross(a, b, q));
            if cp >= 0.0 {
                out.push(p);
            }
            if (cp >= 0.0) != (cq >= 0.0) {
                let t = cp / (cp - cq);
                out.push((p.0 + t * (q.0 - p.0), p.1 + t * (q.1 - p.1)));
            }
        }
        if out.n == 0 {
            break;
        }
    }
    out
}

/// The convex hull's area of `points` (Andrew's monotone chain).
fn hull_area(points: &mut [Pt]) -> f64 {
    points.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut hull = Poly::of(&[]);
    let chain = |p: Pt, start: usize, hull: &mut Poly| {
        while hull.n >= start + 2 && cross(hull.p[hull.n - 2], hull.p[hull.n - 1], p) <= 0.0 {
            hull.n -= 1;
        }
        hull.push(p);
    };
    for &p in points.iter() {
        chain(p, 0, &mut hull);
    }
    hull.n -= 1;
    let start = hull.n;
    for &p in points.iter().rev() {
        chain(p, start, &mut hull);
    }
    hull.n -= 1;
    signed_area(hull.points()).abs()
}

fn overlap_1d((a0, a1): (f64, f64), (b0, b1): (f64, f64)) -> f64 {
    (a1.min(b1) - a0.max(b0)).max(0.0)
}

/// The volume `a` and `b` share.
pub fn intersection(a: &Box3, b: &Box3) -> f64 {
    if a.degenerate() || b.degenerate() {
        return 0.0;
    }
    let dh = overlap_1d(a.span(), b.span());
    if dh <= 0.0 {
        return 0.0;
    }
    let shared = clip(&a.bev(), &b.bev());
    if shared.n < 3 {
        return 0.0;
    }
    signed_area(shared.points()).abs() * dh
}

pub fn iou_3d(a: &Box3, b: &Box3) -> f64 {
    let inter = intersection(a, b);
    let union = a.volume() + b.volume() - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// 3D generalised IoU in [-1, 1]: IoU less the share of the enclosing volume (the footprints'
/// convex hull times the joint height) outside both boxes. Unlike IoU it still ranks boxes that
/// do not touch by how far apart they are, which a tracker needs for small, fast objects.
pub fn giou_3d(a: &Box3, b: &Box3) -> f64 {
    if a.degenerate() || b.degenerate() {
        return -1.0;
    }
    let inter = intersection(a, b);
    let union = a.volume() + b.volume() - inter;
    let (ca, cb) = (a.bev(), b.bev());
    let mut corners = [ca[0], ca[1], ca[2], ca[3], cb[0], cb[1], cb[2], cb[3]];
    let (at, ab) = a.span();
    let (bt, bb) = b.span();
    let enclosing = hull_area(&mut corners) * (ab.max(bb) - at.min(bt));
    if union <= 0.0 || enclosing <= 0.0 {
        return -1.0;
    }
    inter / union - (enclosing - union) / enclosing
}

/// The overlap of two image boxes `[x1, y1, x2, y2]`: over their union, or over `a`'s area.
pub fn iou_2d(a: &[f64; 4], b: &[f64; 4], over_a: bool) -> f64 {
    let w = a[2].min(b[2]) - a[0].max(b[0]);
    let h = a[3].min(b[3]) - a[1].max(b[1]);
    if w <= 0.0 || h <= 0.0 {
        return 0.0;
    }
    let inter = w * h;
    let area = |r: &[f64; 4]| (r[2] - r[0]) * (r[3] - r[1]);
    let denom = if over_a {
        area(a)
    } else {
        area(a) + area(b) - inter
    };
    if denom > 0.0 {
        inter / denom
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x: f64, z: f64, l: f64, w: f64, ry: f64) -> Box3 {
        Box3 {
            x,
            y: 1.0,
            z,
            h: 2.0,
            w,
            l,
            ry,
        }
    }

    #[test]
    fn overlaps_match_hand_worked_boxes() {
        let a = b(0.0, 0.0, 4.0, 2.0, 0.0);
        assert!((iou_3d(&a, &a) - 1.0).abs() < 1e-12);
        // Shifted by half its length: 2 x 2 m of footprint shared, 8 of 16 + 16 - 8 m3.
        let shifted = b(2.0, 0.0, 4.0, 2.0, 0.0);
        assert!((iou_3d(&a, &shifted) - 4.0 / 12.0).abs() < 1e-12);
        // A half turn is the same box; a quarter turn of a 4 x 2 box shares a 2 x 2 square.
        assert!((iou_3d(&a, &b(0.0, 0.0, 4.0, 2.0, PI)) - 1.0).abs() < 1e-9);
        let turned = b(0.0, 0.0, 4.0, 2.0, PI / 2.0);
        assert!((iou_3d(&a, &turned) - 4.0 / 12.0).abs() < 1e-9);
        // Half the height apart: the shared volume halves.
        let mut up = a;
        up.y -= 1.0;
        assert!((iou_3d(&a, &up) - 8.0 / 24.0).abs() < 1e-12);
        // Apart: IoU 0; GIoU = -(gap share of the hull): hull 10 x 2 = 20 m2, union 16 m2.
        let apart = b(6.0, 0.0, 4.0, 2.0, 0.0);
        assert_eq!(iou_3d(&a, &apart), 0.0);
        assert!((giou_3d(&a, &apart) - (-(40.0 - 32.0) / 40.0)).abs() < 1e-12);
        assert!((giou_3d(&a, &a) - 1.0).abs() < 1e-12);
        // DontCare's degenerate box (its sizes -1) has no volume and overlaps nothing.
        let dc = Box3::DONTCARE;
        assert_eq!((dc.volume(), iou_3d(&a, &dc)), (0.0, 0.0));
    }

    #[test]
    fn image_overlap_and_angle_wrap() {
        let a = [0.0, 0.0, 10.0, 10.0];
        let c = [5.0, 0.0, 15.0, 10.0];
        assert!((iou_2d(&a, &c, false) - 50.0 / 150.0).abs() < 1e-12);
        assert!((iou_2d(&a, &c, true) - 0.5).abs() < 1e-12);
        assert!((wrap(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap(-PI) - PI).abs() < 1e-12);
        assert!((wrap(-3.90) - (-3.90 + 2.0 * PI)).abs() < 1e-12);
    }
}
