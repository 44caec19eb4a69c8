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

/// A monotonic stand-in for the counter-clockwise angle in [0, 4) ("diamond angle"): the ring
/// test needs only its order, and it costs one division instead of an atan2.
#[inline]
pub fn diamond_angle(y: f32, x: f32) -> f32 {
    if y >= 0.0 {
        if x >= 0.0 {
            y / (x + y)
        } else {
            1.0 - x / (y - x)
        }
    } else if x < 0.0 {
        2.0 - y / (-x - y)
    } else {
        3.0 + x / (x - y)
    }
}

/// A ring holds at least this many returns (an HDL-64E laser gives ~2000 a sweep).
const MIN_RING_POINTS: usize = 64;

/// The ring-change rule, fed one azimuth stand-in (`diamond_angle`) per return in scan order.
#[derive(Debug, Clone, Copy)]
pub struct RingTracker {
    current: u16,
    start: usize,
    prev: f32,
}

impl Default for RingTracker {
    fn default() -> Self {
        RingTracker {
            current: 0,
            start: 0,
            prev: f32::NAN,
        }
    }
}

impl RingTracker {
    /// The ring of return `i` whose azimuth stand-in is `a`.
    #[inline]
    pub fn step(&mut self, i: usize, a: f32) -> u16 {
        // A fall-back sooner than MIN_RING_POINTS after the last seam is jitter at the seam
        // (a return just either side of straight ahead): a few seam returns may land in the
        // neighbouring ring, which is harmless, where a spurious ring would not be.
        if self.prev - a > 2.0 && i - self.start >= MIN_RING_POINTS {
            self.current = self.current.saturating_add(1);
            self.start = i;
        }
        self.prev = a;
        self.current
    }

    /// The ring of the last return (returns at the origin take it without moving the sweep).
    pub fn current(&self) -> u16 {
        self.current
    }
}

pub fn recover_rings(points: &[[f32; 4]]) -> Rings {
    let mut ring = vec![0u16; points.len()];
    let mut tracker = RingTracker::default();
    for (i, p) in points.iter().enumerate() {
        ring[i] = if p[0] == 0.0 && p[1] == 0.0 {
            tracker.current()
        } else {
            tracker.step(i, diamond_angle(p[1], p[0]))
        };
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

    #[test]
    fn diamond_angle_is_monotonic() {
        let mut last = -1.0;
        for i in 0..3600 {
            let a = (i as f32 / 10.0).to_radians();
            let d = diamond_angle(a.sin(), a.cos());
            assert!(d >= last - 1e-6, "{i}: {d} < {last}");
            assert!((0.0..4.0).contains(&d));
            last = d;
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
