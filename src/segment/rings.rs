//! Ring (laser layer) recovery for scans without a ring field, such as KITTI's `.bin`.
//!
//! A KITTI scan is stored laser by laser, top laser first; each laser's returns are in firing
//! order, sweeping the azimuth once around from just left of straight ahead. So the ring
//! changes exactly where the azimuth, read as a counter-clockwise angle in [0, 360), falls
//! back by more than half a turn. Elevation alone fails on the HDL-64E: its two laser blocks
//! interleave and each laser's elevation varies along the sweep.

/// Ring id per input point and the number of rings.
#[derive(Debug, Clone)]
pub struct Rings {
    pub ring: Vec<u16>,
    pub count: usize,
    /// True when the scan order did not look like a sweep and rings came from elevation bins.
    pub from_elevation: bool,
}

/// A return's place on the sweep, as far as the ring-change rule needs it. The rule is
/// "the counter-clockwise angle in [0, 360) falls back by more than half a turn"; on quarter
/// turns Q1 (front left) .. Q4 (front right), with the back half read as 135 deg (left) and
/// 225 deg (right), that fall-back happens exactly for the pairs in `RING_CHANGE`, and the two
/// half-quarter tests it needs are sign comparisons: no division or atan2 per return.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
enum Sweep {
    /// No return yet, or one at the origin (no azimuth).
    None = 0,
    /// Front left, under 45 deg (y < x).
    Q1Low = 1,
    /// Front left, 45-90 deg.
    Q1High = 2,
    /// Back left (x <= 0, y >= 0).
    Q2 = 3,
    /// Back right (x <= 0, y < 0).
    Q3 = 4,
    /// Front right, 270-315 deg.
    Q4Early = 5,
    /// Front right, past 315 deg (x > -y).
    Q4Late = 6,
}

/// `Sweep` as a number, computed without branches (so a block of returns vectorises); 0 for a
/// return at the origin, which has no azimuth.
#[inline]
pub fn sweep_code(x: f32, y: f32) -> u8 {
    let front = (x > 0.0) as u8;
    let right = (y < 0.0) as u8;
    let origin = (x == 0.0) & (y == 0.0);
    // Front: Q1Low 1 / Q1High 2 (y >= x) on the left, Q4Early 5 / Q4Late 6 (x > -y) on the
    // right. Back: Q2 3 on the left, Q3 4 on the right.
    let front_code = (1 + (y >= x) as u8) * (1 - right) + (5 + (x > -y) as u8) * right;
    let back_code = 3 + right;
    let code = front_code * front + back_code * (1 - front);
    code * (!origin) as u8
}

/// `RING_CHANGE[prev] >> next & 1`: the angle falls back by more than 180 deg from `prev` to
/// `next`. Q4 -> Q1 always does; Q4 past 315 -> back left (135) does; back right (225) -> Q1
/// under 45 does. Everything else is the sweep moving on (or jitter within a quarter).
const RING_CHANGE: [u8; 7] = {
    const fn bit(s: Sweep) -> u8 {
        1 << s as u8
    }
    let q1 = bit(Sweep::Q1Low) | bit(Sweep::Q1High);
    let mut t = [0u8; 7];
    t[Sweep::Q3 as usize] = bit(Sweep::Q1Low);
    t[Sweep::Q4Early as usize] = q1;
    t[Sweep::Q4Late as usize] = q1 | bit(Sweep::Q2);
    t
};

/// A ring holds at least this many returns (an HDL-64E laser gives ~2000 a sweep).
const MIN_RING_POINTS: usize = 64;

/// The ring-change rule, fed the (x, y) of each return in scan order.
#[derive(Debug, Clone, Copy)]
pub struct RingTracker {
    current: u16,
    start: usize,
    /// `sweep_code` of the last return (0 before the first).
    prev: u8,
}

impl Default for RingTracker {
    fn default() -> Self {
        RingTracker {
            current: 0,
            start: 0,
            prev: Sweep::None as u8,
        }
    }
}

impl RingTracker {
    /// The ring of return `i` at (x, y); a return at the origin (x = y = 0) has no azimuth
    /// and takes the current ring without moving the sweep.
    #[inline]
    pub fn step(&mut self, i: usize, x: f32, y: f32) -> u16 {
        let code = sweep_code(x, y);
        if code == 0 {
            return self.current;
        }
        // A fall-back sooner than MIN_RING_POINTS after the last seam is jitter at the seam
        // (a return just either side of straight ahead): a few seam returns may land in the
        // neighbouring ring, which is harmless, where a spurious ring would not be.
        if RING_CHANGE[self.prev as usize] >> code & 1 != 0 && i - self.start >= MIN_RING_POINTS {
            self.current = self.current.saturating_add(1);
            self.start = i;
        }
        self.prev = code;
        self.current
    }

    /// For a group of returns that follow the last one stepped: when no ring change can
    /// happen within them, moves the sweep past them and returns true; otherwise returns false
    /// and leaves them to `step`. Every change in `RING_CHANGE` goes from a right-hand code
    /// (y < 0) to a left-hand one (y >= 0), so the test needs only the signs of y; a return at
    /// the origin (no azimuth) also sends the group to `step`.
    #[inline]
    pub fn pass_quiet<const N: usize>(&mut self, x: &[f32; N], y: &[f32; N]) -> bool {
        const { assert!(N <= 64, "one bit per return in a u64") };
        if N == 0 {
            return false;
        }
        // Bit k: return k is right-hand; bit 0 of `before` is the last return stepped.
        let (mut right, mut origin) = (0u64, false);
        for k in 0..N {
            right |= ((y[k] < 0.0) as u64) << k;
            origin |= (x[k] == 0.0) & (y[k] == 0.0);
        }
        let before = (right << 1) | (self.prev >= Sweep::Q3 as u8) as u64;
        let right_to_left = before & !right & (u64::MAX >> (64 - N));
        if right_to_left != 0 || origin {
            return false;
        }
        self.prev = sweep_code(x[N - 1], y[N - 1]);
        true
    }

    /// The ring of the last return.
    pub fn current(&self) -> u16 {
        self.current
    }
}

pub fn recover_rings(points: &[[f32; 4]]) -> Rings {
    let mut ring = vec![0u16; points.len()];
    let mut tracker = RingTracker::default();
    for (i, p) in points.iter().enumerate() {
        ring[i] = tracker.step(i, p[0], p[1]);
    }
    let current = tracker.current();
    let count = if points.is_empty() {
        0
    } else {
        current as usize + 1
    };
    if (8..=256).contains(&count) {
        return Rings {
            ring,
            count,
            from_elevation: false,
        };
    }
    elevation_rings(points)
}

/// Fallback for clouds that are not in sweep order (shuffled, or merged from several scans):
/// 64 equal elevation bins, top first, as on the HDL-64E.
fn elevation_rings(points: &[[f32; 4]]) -> Rings {
    const N: usize = 64;
    let el: Vec<f32> = points
        .iter()
        .map(|p| p[2].atan2((p[0] * p[0] + p[1] * p[1]).sqrt()))
        .collect();
    let (lo, hi) = el
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &e| (a.min(e), b.max(e)));
    let span = (hi - lo).max(1e-6);
    let ring = el
        .iter()
        .map(|&e| ((hi - e) / span * (N as f32 - 1.0)).round() as u16)
        .collect();
    Rings {
        ring,
        count: N,
        from_elevation: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic sweep: `n_rings` lasers, each firing `per_ring` times around from azimuth
    /// +0.05 deg (as KITTI does), at 10 m.
    fn sweep(n_rings: usize, per_ring: usize) -> Vec<[f32; 4]> {
        let mut pts = Vec::new();
        for r in 0..n_rings {
            let el = (2.0 - r as f32 * 0.4).to_radians();
            for k in 0..per_ring {
                let az = (0.05 + k as f32 * 360.0 / per_ring as f32).to_radians();
                pts.push([10.0 * az.cos(), 10.0 * az.sin(), 10.0 * el.tan(), 0.0]);
            }
        }
        pts
    }

    /// The table equals "the counter-clockwise angle falls back by more than 180 deg", with the
    /// back half read as 135 / 225 deg, for every pair of directions a degree apart.
    #[test]
    fn ring_change_table_is_the_angle_rule() {
        let stand_in = |a: f32| {
            let (x, y) = (a.to_radians().cos(), a.to_radians().sin());
            if x > 0.0 {
                a.rem_euclid(360.0)
            } else if y >= 0.0 {
                135.0
            } else {
                225.0
            }
        };
        for i in 0..360 {
            for j in 0..360 {
                let (a, b) = (i as f32 + 0.5, j as f32 + 0.5);
                let (pa, pb) = (a.to_radians(), b.to_radians());
                let want = stand_in(a) - stand_in(b) > 180.0;
                let prev = sweep_code(pa.cos(), pa.sin());
                let next = sweep_code(pb.cos(), pb.sin());
                let got = RING_CHANGE[prev as usize] >> next & 1 != 0;
                assert_eq!(got, want, "{a} -> {b}");
            }
        }
    }

    #[test]
    fn recovers_every_ring_exactly() {
        let pts = sweep(64, 2000);
        let r = recover_rings(&pts);
        assert_eq!(r.count, 64);
        assert!(!r.from_elevation);
        for (i, ring) in r.ring.iter().enumerate() {
            assert_eq!(*ring as usize, i / 2000, "point {i}");
        }
    }

    #[test]
    fn seam_jitter_does_not_split_a_ring() {
        let mut pts = sweep(16, 1000);
        // In ring 3, the third return lies just right of straight ahead (azimuth -0.01 deg).
        let a = (-0.01f32).to_radians();
        pts[3 * 1000 + 2] = [10.0 * a.cos(), 10.0 * a.sin(), 0.0, 0.0];
        let r = recover_rings(&pts);
        assert_eq!(r.count, 16);
        assert_eq!(r.ring[3 * 1000 + 10], 3);
        assert_eq!(r.ring[4 * 1000 + 10], 4);
        assert_eq!(r.ring[15 * 1000 + 999], 15);
    }

    #[test]
    fn shuffled_cloud_falls_back_to_elevation() {
        let mut pts = sweep(64, 100);
        // Reverse the sweep direction: every step is a fall-back, far too many rings.
        pts.reverse();
        let r = recover_rings(&pts);
        assert!(r.from_elevation);
        assert_eq!(r.count, 64);
        // Top laser (last after reversing) gets ring 0.
        assert_eq!(r.ring[pts.len() - 1], 0);
        assert_eq!(r.ring[0], 63);
    }
}
