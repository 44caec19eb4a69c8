//! Ground removal without a flat-world assumption.
//!
//! The view is split into a polar grid (azimuth sectors x range bins that grow with range, as
//! the beams spread). In each sector the ground is followed outwards from the sensor, seeded at
//! `-sensor_height`: a cell's lowest return is accepted as ground when it rises or falls from
//! the last accepted ground by no more than the steepest road grade allows over the distance
//! between them (plus a little noise). That follows slopes and crests; a car's bumper, seen
//! where no ground return lies before it, is too steep a step and is refused. Cells with no
//! accepted ground borrow it from their neighbouring sectors, else carry the last one forward.
//! Points up to `ground_thickness` above their cell's ground are ground.

use super::{fast_atan2, Params, ViewPoint};
use std::f32::consts::FRAC_PI_2;
use std::ops::Range;

/// The estimated ground height over the view.
#[derive(Debug, Clone, Default)]
pub struct GroundGrid {
    /// Sectors per radian (1 / sector width): the per-point lookup multiplies.
    per_rad: f32,
    n_sectors: usize,
    /// Range bin edges (metres), ascending.
    edges: Vec<f32>,
    /// Range (0.25 m steps) -> bin index, so lookups need no search.
    bin_lut: Vec<u16>,
    /// Ground height per (sector, bin), row-major by sector.
    height: Vec<f32>,
    sensor_height: f32,
}

impl GroundGrid {
    fn new(p: &Params) -> GroundGrid {
        let mut edges = vec![0.0f32];
        let mut r = 0.0f32;
        let max_range = p.max_range_m.min(super::MAX_RANGE_M);
        while r < max_range {
            // Ring spacing on the ground grows roughly with range: 0.5 m cells near, 4 m far.
            r += (r * 0.08).clamp(0.5, 4.0);
            edges.push(r);
        }
        let n_lut = (max_range * 4.0).ceil() as usize + 2;
        let mut bin_lut = Vec::with_capacity(n_lut);
        let mut b = 0usize;
        for k in 0..n_lut {
            let r = k as f32 * 0.25;
            while b + 2 < edges.len() && edges[b + 1] <= r {
                b += 1;
            }
            bin_lut.push(b as u16);
        }
        let sector_rad = p.ground_sector_deg.max(0.25).to_radians();
        let n_sectors = (std::f32::consts::PI / sector_rad).ceil() as usize;
        let n_bins = edges.len() - 1;
        GroundGrid {
            per_rad: 1.0 / sector_rad,
            n_sectors,
            edges,
            bin_lut,
            height: vec![-p.sensor_height_m; n_sectors * n_bins],
            sensor_height: p.sensor_height_m,
        }
    }

    fn n_bins(&self) -> usize {
        self.edges.len() - 1
    }

    #[inline]
    fn cell(&self, azimuth: f32, range: f32) -> usize {
        // u32 casts: the float-to-int conversion saturates (no UB, NaN -> 0) and is cheaper
        // than to usize; the mins keep the index in the grid.
        let s = (((azimuth + FRAC_PI_2) * self.per_rad) as u32).min(self.n_sectors as u32 - 1);
        let k = ((range * 4.0) as u32).min(self.bin_lut.len() as u32 - 1);
        s as usize * self.n_bins() + self.bin_lut[k as usize] as usize
    }

    /// The cells two sectors either side of sector `s`'s bin `b` (same range), within the grid.
    fn beside(&self, s: usize, b: usize) -> impl Iterator<Item = usize> {
        let (n_sectors, n_bins) = (self.n_sectors as i32, self.n_bins());
        [-2i32, -1, 1, 2].into_iter().filter_map(move |ds| {
            let t = s as i32 + ds;
            (t >= 0 && t < n_sectors).then(|| t as usize * n_bins + b)
        })
    }

    /// Ground height (z, Velodyne frame) under the point (x, y).
    pub fn height_at(&self, x: f32, y: f32) -> f32 {
        if self.height.is_empty() || x <= 0.0 {
            return -self.sensor_height;
        }
        self.height[self.cell(fast_atan2(y, x), (x * x + y * y).sqrt())]
    }
}

/// Flags each view point that is ground (`ViewPoint::ground`) and returns the ground model.
pub fn remove_ground(view: &mut [ViewPoint], p: &Params) -> GroundGrid {
    let mut grid = GroundGrid::new(p);
    let (low, cells) = lowest_returns(view, &grid);
    let face = face_heights(view, &cells, &low, p);
    let sectors = sectors_in_view(&cells, grid.n_bins());
    let (mut accepted, slope) = follow_the_grade(&mut grid, sectors.clone(), &low, &face, p);
    refuse_steps(&grid, sectors.clone(), &mut accepted, p);
    fill_from_beside(&mut grid, sectors, &accepted);
    for (vp, &c) in view.iter_mut().zip(&cells) {
        let c = c as usize;
        let dr = if accepted[c] {
            vp.range - low[c].1
        } else {
            0.0
        };
        vp.ground = vp.z <= grid.height[c] + slope[c] * dr + p.ground_thickness_m;
    }
    grid
}

/// The lowest return of each cell, with its range, and each view point's cell. Consecutive
/// returns of a ring mostly share a cell: the run's lowest is kept and stored once.
fn lowest_returns(view: &[ViewPoint], grid: &GroundGrid) -> (Vec<(f32, f32)>, Vec<u32>) {
    let mut low = vec![(f32::INFINITY, 0.0f32); grid.height.len()];
    let mut cells = Vec::with_capacity(view.len());
    let mut run = (usize::MAX, (f32::INFINITY, 0.0f32));
    let store = |(c, m): (usize, (f32, f32)), low: &mut [(f32, f32)]| {
        if c != usize::MAX && m.0 < low[c].0 {
            low[c] = m;
        }
    };
    for vp in view {
        let c = grid.cell(vp.azimuth, vp.range);
        cells.push(c as u32);
        if c != run.0 {
            store(run, &mut low);
            run = (c, (f32::INFINITY, 0.0));
        }
        if vp.z < run.1 .0 {
            run.1 = (vp.z, vp.range);
        }
    }
    store(run, &mut low);
    (low, cells)
}

/// How far above its lowest return a cell reaches at the same range: a vertical face (wall,
/// bumper) there means the lowest return is the face's foot, which may sit up to a ring
/// spacing above the road.
fn face_heights(view: &[ViewPoint], cells: &[u32], low: &[(f32, f32)], p: &Params) -> Vec<f32> {
    let mut face = vec![0.0f32; low.len()];
    for (vp, &c) in view.iter().zip(cells) {
        let (z0, r0) = low[c as usize];
        if (vp.range - r0).abs() < p.ground_face_range_m {
            face[c as usize] = face[c as usize].max(vp.z - z0);
        }
    }
    face
}

/// Only the sectors the view covers (a camera sees about half of them). Cells are numbered
/// sector by sector, so the extreme cells give the extreme sectors.
fn sectors_in_view(cells: &[u32], n_bins: usize) -> Range<usize> {
    let (lo, hi) = cells
        .iter()
        .fold((u32::MAX, 0), |(lo, hi), &c| (lo.min(c), hi.max(c)));
    if lo <= hi {
        lo as usize / n_bins..hi as usize / n_bins + 1
    } else {
        0..0
    }
}

/// Follows the ground outwards along each sector: which cells' lowest returns are ground, and
/// the observed grade at each cell (from the accepted ground before it), so that points far
/// into a cell on a slope are compared with the ground under them, not at the cell's start.
fn follow_the_grade(
    grid: &mut GroundGrid,
    sectors: Range<usize>,
    low: &[(f32, f32)],
    face: &[f32],
    p: &Params,
) -> (Vec<bool>, Vec<f32>) {
    let n_bins = grid.n_bins();
    // Out-of-range settings (refused by `Config::check`) must not panic the clamps below.
    let grade = p.max_ground_slope_deg.clamp(0.0, 89.0).to_radians().tan();
    let grade = if grade.is_nan() { 0.0 } else { grade };
    let mut accepted = vec![false; low.len()];
    let mut slope = vec![0.0f32; low.len()];
    for s in sectors {
        let (mut g, mut r) = (-p.sensor_height_m, 0.0f32);
        let mut last_slope = 0.0f32;
        for b in 0..n_bins {
            let c = s * n_bins + b;
            let (z, rz) = low[c];
            // The grade is followed over at most `ground_max_gap_m`: behind an occluder the next
            // return may be a wall's upper part far away, which a long gap would let pass as a
            // climb. Until a return is accepted the ground is the seed, known only under the
            // sensor (range 0: every return in view lies further out).
            let max_gap = if r > 0.0 {
                p.ground_max_gap_m
            } else {
                p.ground_seed_gap_m.min(p.ground_max_gap_m)
            };
            let slack = if face[c] > p.ground_face_height_m {
                p.ground_face_step_m
            } else {
                grade * (rz - r).min(max_gap).max(0.0) + p.ground_noise_m
            };
            if z.is_finite() && (z - g).abs() <= slack {
                if rz - r > 0.5 {
                    last_slope = ((z - g) / (rz - r)).clamp(-grade, grade);
                }
                g = z;
                r = rz;
                accepted[c] = true;
            }
            grid.height[c] = g;
            slope[c] = last_slope;
        }
    }
    (accepted, slope)
}

/// A cell far above its neighbours at the same range is no ground: the foot of a wall seen
/// over an occluder's shadow, or a bumper, where the sectors beside it see the road.
fn refuse_steps(grid: &GroundGrid, sectors: Range<usize>, accepted: &mut [bool], p: &Params) {
    let n_bins = grid.n_bins();
    let was_accepted = accepted.to_vec();
    for s in sectors {
        for b in 0..n_bins {
            let c = s * n_bins + b;
            if !was_accepted[c] {
                continue;
            }
            // The lowest accepted neighbour: a shadow may span several sectors, the road
            // beside it not.
            let (mut n, mut low) = (0, f32::INFINITY);
            for cc in grid.beside(s, b).filter(|&cc| was_accepted[cc]) {
                n += 1;
                low = low.min(grid.height[cc]);
            }
            if n >= 2 && grid.height[c] - low > p.ground_step_m {
                accepted[c] = false;
            }
        }
    }
}

/// Cells without accepted ground of their own take the mean of accepted neighbours at the
/// same range (two sectors either side): beside a car the road is usually visible. Only
/// cells not accepted change, and only accepted ones are read.
fn fill_from_beside(grid: &mut GroundGrid, sectors: Range<usize>, accepted: &[bool]) {
    let n_bins = grid.n_bins();
    for s in sectors {
        for b in 0..n_bins {
            let c = s * n_bins + b;
            if accepted[c] {
                continue;
            }
            let (mut sum, mut n) = (0.0f32, 0);
            for cc in grid.beside(s, b).filter(|&cc| accepted[cc]) {
                sum += grid.height[cc];
                n += 1;
            }
            if n > 0 {
                grid.height[c] = sum / n as f32;
            }
        }
    }
}
