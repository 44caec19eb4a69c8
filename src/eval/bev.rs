//! Bird's-eye-view footprints in KITTI's camera frame (x right, z forward) and their IoU, for
//! judging 3D boxes the way a labeller would.

/// The four corners (x, z) of a box with bottom centre (x, z), length `l` along its heading,
/// width `w`, and KITTI `rotation_y`.
pub fn footprint(x: f32, z: f32, l: f32, w: f32, ry: f32) -> [[f32; 2]; 4] {
    let (s, c) = ry.sin_cos();
    // The inverse of `LabelObject::contains_cam`'s object frame.
    let at = |lx: f32, lz: f32| [x + c * lx + s * lz, z - s * lx + c * lz];
    let (hl, hw) = (l / 2.0, w / 2.0);
    [at(hl, hw), at(-hl, hw), at(-hl, -hw), at(hl, -hw)]
}

fn area(poly: &[[f32; 2]]) -> f32 {
    let n = poly.len();
    let mut a = 0.0;
    for i in 0..n {
        let (p, q) = (poly[i], poly[(i + 1) % n]);
        a += p[0] * q[1] - q[0] * p[1];
    }
    (a / 2.0).abs()
}

/// The polygon's corners in counter-clockwise order.
fn ccw(mut poly: Vec<[f32; 2]>) -> Vec<[f32; 2]> {
    let n = poly.len();
    let signed: f32 = (0..n)
        .map(|i| {
            let (p, q) = (poly[i], poly[(i + 1) % n]);
            p[0] * q[1] - q[0] * p[1]
        })
        .sum();
    if signed < 0.0 {
        poly.reverse();
    }
    poly
}

/// Intersection of two convex polygons (Sutherland-Hodgman: clip `a` by each edge of `b`).
fn clip(a: &[[f32; 2]], b: &[[f32; 2]]) -> Vec<[f32; 2]> {
    let mut out = ccw(a.to_vec());
    let b = ccw(b.to_vec());
    for i in 0..b.len() {
        let (e0, e1) = (b[i], b[(i + 1) % b.len()]);
        let side =
            |p: [f32; 2]| (e1[0] - e0[0]) * (p[1] - e0[1]) - (e1[1] - e0[1]) * (p[0] - e0[0]);
        let input = std::mem::take(&mut out);
        for j in 0..input.len() {
            let (p, q) = (input[j], input[(j + 1) % input.len()]);
            let (sp, sq) = (side(p), side(q));
            if sp >= 0.0 {
                out.push(p);
            }
            if (sp >= 0.0) != (sq >= 0.0) {
                let t = sp / (sp - sq);
                out.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
            }
        }
        if out.is_empty() {
            break;
        }
    }
    out
}

/// Intersection over union of two footprints.
pub fn iou(a: &[[f32; 2]; 4], b: &[[f32; 2]; 4]) -> f32 {
    let inter = area(&clip(a, b));
    let union = area(a) + area(b) - inter;
    if union <= 0.0 {
        0.0
    } else {
        inter / union
    }
}

/// The smallest angle between two headings' axes, degrees (0..=90): the LiDAR tells the
/// length axis, not which end is the front.
pub fn axis_error_deg(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(std::f32::consts::PI);
    d.min(std::f32::consts::PI - d).to_degrees()
}

/// The angle between two facing directions over the whole turn, degrees (0..=180): a box
/// pi off its label faces backwards.
pub fn direction_error_deg(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(std::f32::consts::TAU);
    d.min(std::f32::consts::TAU - d).to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_worked_by_hand() {
        let a = footprint(0.0, 0.0, 2.0, 2.0, 0.0);
        assert!((iou(&a, &a) - 1.0).abs() < 1e-5);
        // Shifted by half a side: overlap 1 x 2 = 2, union 4 + 4 - 2 = 6.
        let b = footprint(1.0, 0.0, 2.0, 2.0, 0.0);
        assert!((iou(&a, &b) - 1.0 / 3.0).abs() < 1e-5);
        // A 4 x 2 box turned a quarter turn about the same centre: overlap 2 x 2 = 4 of
        // union 8 + 8 - 4.
        let c = footprint(0.0, 0.0, 4.0, 2.0, 0.0);
        let d = footprint(0.0, 0.0, 4.0, 2.0, std::f32::consts::FRAC_PI_2);
        assert!((iou(&c, &d) - 4.0 / 12.0).abs() < 1e-5);
        // Far apart.
        assert_eq!(iou(&a, &footprint(10.0, 0.0, 2.0, 2.0, 0.3)), 0.0);
        // A square turned 45 degrees inside a larger square: its whole area.
        let big = footprint(0.0, 0.0, 4.0, 4.0, 0.0);
        let diamond = footprint(0.0, 0.0, 2.0, 2.0, std::f32::consts::FRAC_PI_4);
        assert!((iou(&big, &diamond) - 4.0 / 16.0).abs() < 1e-4);
    }

    #[test]
    fn axis_errors_fold_front_and_back() {
        assert!((axis_error_deg(0.1, 0.1 + std::f32::consts::PI) - 0.0).abs() < 1e-3);
        // 000008's car at 32 m: labelled 1.95 rad, a fit of 0.10 rad is 74 degrees off.
        assert!((axis_error_deg(1.95, 0.10) - 74.0).abs() < 0.01);
        assert!((axis_error_deg(0.0, std::f32::consts::FRAC_PI_2) - 90.0).abs() < 1e-3);
        assert!((axis_error_deg(-0.2, 0.2) - 0.4f32.to_degrees()).abs() < 1e-3);
    }

    #[test]
    fn direction_errors_span_the_whole_turn() {
        let pi = std::f32::consts::PI;
        assert!((direction_error_deg(0.1, 0.1 + pi) - 180.0).abs() < 1e-3);
        // Across the wrap: -170 and +170 degrees are 20 apart.
        let (a, b) = (-170f32.to_radians(), 170f32.to_radians());
        assert!((direction_error_deg(a, b) - 20.0).abs() < 1e-3);
        assert!((direction_error_deg(-0.2, 0.2) - 0.4f32.to_degrees()).abs() < 1e-3);
    }
}
