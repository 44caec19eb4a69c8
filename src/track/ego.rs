//! The sensor's own motion over a drive from its scans, where no OXTS poses exist: each scan's
//! static structure (returns above the ground and below a building's eaves, not on a road
//! user) registered onto the previous scan's by 2D ICP (point to point, trimmed, from the
//! last motion as the first guess), as LiDAR odometry does (KISS-ICP, in 3D). KITTI's sensor
//! rides a car on a road: between two scans 0.1 s apart the motion is a planar turn and
//! shift, so the yaw and the ground-plane shift are what is estimated.

use std::collections::HashMap;

/// A planar rigid motion (Velodyne x, y, yaw about z): where a frame's origin and axes lie in
/// the drive's first frame.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Pose2 {
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        [c * p[0] - s * p[1] + self.x, s * p[0] + c * p[1] + self.y]
    }

    /// `self` after `then` (a motion in `self`'s axes).
    pub fn compose(&self, then: &Pose2) -> Pose2 {
        let [x, y] = self.apply([then.x, then.y]);
        Pose2 {
            x,
            y,
            yaw: self.yaw + then.yaw,
        }
    }

    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.yaw.sin_cos();
        Pose2 {
            x: -(c * self.x + s * self.y),
            y: s * self.x - c * self.y,
            yaw: -self.yaw,
        }
    }

    /// A direction (not a point) turned by the pose.
    pub fn turn(&self, d: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        [c * d[0] - s * d[1], s * d[0] + c * d[1]]
    }
}

/// The registration's settings.
#[derive(Clone, Debug)]
pub struct EgoParams {
    /// Returns this high above the sensor's ground plane and higher are structure (Velodyne z
    /// of KITTI's ground is -1.73 m) ...
    pub min_z_m: f32,
    /// ... up to this high (eaves, treetops are sparse and sway).
    pub max_z_m: f32,
    /// Returns within this range (nearer than it: the car's own body and mirrors excluded by
    /// `min_range_m`).
    pub max_range_m: f32,
    pub min_range_m: f32,
    /// One point per cell of this size (metres): a wall near the sensor does not outweigh
    /// everything else.
    pub voxel_m: f64,
    /// Pairs farther apart than this are no pair, in the first iterations ...
    pub max_pair_m: f64,
    /// ... shrinking to this in the last.
    pub min_pair_m: f64,
    /// The share of the closest pairs kept in each step of the second half (the rest: things
    /// that moved).
    pub keep_share: f64,
    pub iterations: usize,
}

impl Default for EgoParams {
    fn default() -> Self {
        EgoParams {
            min_z_m: -1.2,
            max_z_m: 1.5,
            max_range_m: 50.0,
            min_range_m: 3.0,
            voxel_m: 0.3,
            max_pair_m: 1.5,
            min_pair_m: 0.3,
            keep_share: 0.8,
            iterations: 30,
        }
    }
}

/// One scan's structure points, one per voxel: `points` are KITTI `x y z reflectance`;
/// `skip(i)` says a return lies on a road user (from the labeller's per-point labels).
pub fn structure(
    points: &[[f32; 4]],
    skip: impl Fn(usize) -> bool,
    p: &EgoParams,
) -> Vec<[f64; 2]> {
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::new();
    for (i, q) in points.iter().enumerate() {
        let r = q[0].hypot(q[1]);
        if q[2] < p.min_z_m || q[2] > p.max_z_m || r < p.min_range_m || r > p.max_range_m {
            continue;
        }
        if skip(i) {
            continue;
        }
        let cell = (
            (q[0] as f64 / p.voxel_m).floor() as i64,
            (q[1] as f64 / p.voxel_m).floor() as i64,
        );
        if seen.insert(cell) {
            out.push([q[0] as f64, q[1] as f64]);
        }
    }
    out
}

/// Points hashed by 1 m cells, for nearest-neighbour look-ups within a metre or two, each
/// with the normal of the wall it lies on (none for a post or a lone return).
struct Grid {
    cells: HashMap<(i64, i64), Vec<usize>>,
    points: Vec<[f64; 2]>,
    normals: Vec<Option<[f64; 2]>>,
    cell: f64,
}

/// Neighbours within this of a point set its normal ...
const NORMAL_RADIUS_M: f64 = 0.6;
/// ... when they lie along a line: the spread across it under this share of the spread along.
const LINE_RATIO: f64 = 0.2;

impl Grid {
    fn new(points: &[[f64; 2]], cell: f64) -> Grid {
        let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (i, q) in points.iter().enumerate() {
            cells.entry(Self::key(*q, cell)).or_default().push(i);
        }
        let mut g = Grid {
            cells,
            points: points.to_vec(),
            normals: Vec::new(),
            cell,
        };
        g.normals = points.iter().map(|q| g.normal(*q)).collect();
        g
    }

    fn key(q: [f64; 2], cell: f64) -> (i64, i64) {
        ((q[0] / cell).floor() as i64, (q[1] / cell).floor() as i64)
    }

    fn within(&self, q: [f64; 2], max: f64) -> impl Iterator<Item = (usize, f64)> + '_ {
        let (kx, ky) = Self::key(q, self.cell);
        let reach = (max / self.cell).ceil() as i64;
        (-reach..=reach)
            .flat_map(move |dx| (-reach..=reach).map(move |dy| (kx + dx, ky + dy)))
            .flat_map(|k| self.cells.get(&k).into_iter().flatten())
            .map(move |&i| {
                let p = self.points[i];
                (i, (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2))
            })
            .filter(move |(_, d)| *d <= max * max)
    }

    /// The normal of the line the neighbours of `q` lie on (the principal axes of their
    /// scatter), if they lie on one.
    fn normal(&self, q: [f64; 2]) -> Option<[f64; 2]> {
        let near: Vec<[f64; 2]> = self
            .within(q, NORMAL_RADIUS_M)
            .map(|(i, _)| self.points[i])
            .collect();
        if near.len() < 3 {
            return None;
        }
        let n = near.len() as f64;
        let c = near
            .iter()
            .fold([0.0; 2], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
        let (mut xx, mut xy, mut yy) = (0.0, 0.0, 0.0);
        for p in &near {
            let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
            xx += dx * dx;
            xy += dx * dy;
            yy += dy * dy;
        }
        let mean = (xx + yy) / 2.0;
        let half = (((xx - yy) / 2.0).powi(2) + xy * xy).sqrt();
        let (big, small) = (mean + half, mean - half);
        if big <= 0.0 || small > LINE_RATIO * LINE_RATIO * big {
            return None;
        }
        // The axis of the smaller spread.
        let th = 0.5 * (2.0 * xy).atan2(xx - yy) + std::f64::consts::FRAC_PI_2;
        Some([th.cos(), th.sin()])
    }

    /// The nearest point within `max` of `q`: its index and squared distance.
    fn nearest(&self, q: [f64; 2], max: f64) -> Option<(usize, f64)> {
        self.within(q, max).min_by(|a, b| a.1.total_cmp(&b.1))
    }
}

/// How one registration went.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Fit {
    /// The motion of the new scan in the previous one's axes.
    pub step: Pose2,
    /// Root mean square distance of the kept pairs, metres.
    pub rms_m: f64,
    /// Pairs kept in the last iteration.
    pub pairs: usize,
}

/// A moved point, its pair, the pair's normal (none on a post) and their squared distance.
type Pair = ([f64; 2], [f64; 2], Option<[f64; 2]>, f64);

/// Registers `cur` onto `prev` from the guess `guess` (the new scan's pose in the previous
/// one's axes).
pub fn register(prev: &[[f64; 2]], cur: &[[f64; 2]], guess: Pose2, p: &EgoParams) -> Fit {
    let grid = Grid::new(prev, 1.0);
    let mut t = guess;
    let mut fit = Fit {
        step: t,
        ..Fit::default()
    };
    let mut pairs: Vec<Pair> = Vec::new();
    for it in 0..p.iterations {
        let share = it as f64 / (p.iterations.max(2) - 1) as f64;
        let max = p.max_pair_m + (p.min_pair_m - p.max_pair_m) * share;
        pairs.clear();
        for q in cur {
            let moved = t.apply(*q);
            if let Some((i, d)) = grid.nearest(moved, max) {
                pairs.push((moved, grid.points[i], grid.normals[i], d));
            }
        }
        if pairs.len() < 3 {
            break;
        }
        // Trimmed only once near: far off, the farthest pairs are the ones that say most.
        if share >= 0.5 {
            pairs.sort_by(|a, b| a.3.total_cmp(&b.3));
            pairs.truncate(((pairs.len() as f64 * p.keep_share) as usize).max(3));
        }
        // Point to line where the pair lies on a wall (a shift along a wall says nothing),
        // point to point on posts: least squares in (shift x, shift y, small turn).
        let mut ata = nalgebra::Matrix3::<f64>::zeros();
        let mut atb = nalgebra::Vector3::<f64>::zeros();
        for (a, b, n, _) in &pairs {
            let rows: &[[f64; 2]] = match n {
                Some(n) => &[*n][..],
                None => &[[1.0, 0.0], [0.0, 1.0]][..],
            };
            for n in rows {
                let j = nalgebra::Vector3::new(n[0], n[1], n[1] * a[0] - n[0] * a[1]);
                let r = n[0] * (b[0] - a[0]) + n[1] * (b[1] - a[1]);
                ata += j * j.transpose();
                atb += j * r;
            }
        }
        let Some(x) = ata.lu().solve(&atb) else { break };
        let delta = Pose2 {
            x: x[0],
            y: x[1],
            yaw: x[2],
        };
        t = delta.compose(&t);
        let ms = pairs.iter().map(|x| x.3).sum::<f64>() / pairs.len() as f64;
        fit = Fit {
            step: t,
            rms_m: ms.sqrt(),
            pairs: pairs.len(),
        };
        if delta.x.hypot(delta.y) < 1e-4 && delta.yaw.abs() < 1e-5 && share > 0.5 {
            break;
        }
    }
    fit
}

/// The pose of every scan in the first one's axes, and each registration (the first scan's is
/// the identity, with no pairs).
pub fn odometry(scans: &[Vec<[f64; 2]>], p: &EgoParams) -> Vec<(Pose2, Fit)> {
    let mut out = Vec::with_capacity(scans.len());
    let mut pose = Pose2::default();
    let mut last = Pose2::default();
    for (k, cur) in scans.iter().enumerate() {
        if k == 0 {
            out.push((pose, Fit::default()));
            continue;
        }
        let fit = register(&scans[k - 1], cur, last, p);
        last = fit.step;
        pose = pose.compose(&fit.step);
        out.push((pose, fit));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A street as wall segments: two long sides, a cross wall and posts.
    fn street() -> Vec<([f64; 2], [f64; 2])> {
        let mut walls = vec![
            ([-10.0, 6.0], [40.0, 6.0]),
            ([-10.0, -7.5], [40.0, -7.0]),
            ([30.0, -7.0], [30.0, 6.0]),
        ];
        for (x, y) in [
            (5.0, 3.0),
            (12.0, -4.0),
            (20.0, 2.5),
            (-3.0, -2.0),
            (8.0, -5.0),
        ] {
            let c = [
                [x - 0.15, y - 0.15],
                [x + 0.15, y - 0.15],
                [x + 0.15, y + 0.15],
                [x - 0.15, y + 0.15],
            ];
            for k in 0..4 {
                walls.push((c[k], c[(k + 1) % 4]));
            }
        }
        walls
    }

    /// The street as a scanner at `pose` sees it: the nearest wall along each of 1,440 rays,
    /// in the scanner's axes.
    fn scan_from(pose: Pose2) -> Vec<[f64; 2]> {
        let walls = street();
        let mut out = Vec::new();
        for k in 0..1440 {
            let a = pose.yaw + k as f64 * std::f64::consts::TAU / 1440.0;
            let d = [a.cos(), a.sin()];
            let mut best = f64::INFINITY;
            for (p, q) in &walls {
                // pose + t d = p + u (q - p), t > 0, 0 <= u <= 1.
                let e = [q[0] - p[0], q[1] - p[1]];
                let den = d[0] * e[1] - d[1] * e[0];
                if den.abs() < 1e-12 {
                    continue;
                }
                let w = [p[0] - pose.x, p[1] - pose.y];
                let t = (w[0] * e[1] - w[1] * e[0]) / den;
                let u = (w[0] * d[1] - w[1] * d[0]) / den;
                if t > 0.0 && (0.0..=1.0).contains(&u) {
                    best = best.min(t);
                }
            }
            if best.is_finite() {
                out.push(
                    pose.inverse()
                        .apply([pose.x + best * d[0], pose.y + best * d[1]]),
                );
            }
        }
        out
    }

    #[test]
    fn a_known_motion_is_recovered() {
        // The sensor moved 1.1 m ahead, 0.05 m left and turned 2 degrees: the same world seen
        // from there is the world moved by the inverse.
        let motion = Pose2 {
            x: 1.1,
            y: 0.05,
            yaw: 2f64.to_radians(),
        };
        let world = scan_from(Pose2::default());
        let seen = scan_from(motion);
        let p = EgoParams::default();
        let fit = register(&world, &seen, Pose2::default(), &p);
        assert!((fit.step.x - motion.x).abs() < 0.02, "{fit:?}");
        assert!((fit.step.y - motion.y).abs() < 0.02, "{fit:?}");
        assert!(
            (fit.step.yaw - motion.yaw).abs() < 0.1f64.to_radians(),
            "{fit:?}"
        );
        assert!(fit.rms_m < 0.1, "{fit:?}");
        // Over three scans the steps add up.
        let second = scan_from(motion.compose(&motion));
        let poses = odometry(&[world, seen, second], &p);
        let end = poses[2].0;
        let want = motion.compose(&motion);
        assert!(
            (end.x - want.x).abs() < 0.04 && (end.y - want.y).abs() < 0.04,
            "{end:?}"
        );
    }

    #[test]
    fn poses_compose_and_invert() {
        let a = Pose2 {
            x: 2.0,
            y: -1.0,
            yaw: 0.3,
        };
        let id = a.compose(&a.inverse());
        assert!(id.x.abs() < 1e-12 && id.y.abs() < 1e-12 && id.yaw.abs() < 1e-12);
        // A quarter turn about the origin, then 1 m along the new x: at (0, 1).
        let q = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let [x, y] = q.apply([1.0, 0.0]);
        assert!(x.abs() < 1e-12 && (y - 1.0).abs() < 1e-12);
    }
}
