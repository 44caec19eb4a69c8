//! Image-plane geometry: the one 2D box type of the whole crate. Serde-only, so the client SDK
//! and the load tester share it; on the wire a box is `[x1, y1, x2, y2]`.

use serde::{Deserialize, Serialize};

/// An axis-aligned image box in pixels of the full input image: x to the right, y down,
/// `x1 <= x2` and `y1 <= y2` for a non-empty box.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(from = "[f32; 4]", into = "[f32; 4]")]
pub struct Box2 {
    pub x1: f32,
    pub y1: f32,
    pub x2: f32,
    pub y2: f32,
}

impl From<[f32; 4]> for Box2 {
    fn from(b: [f32; 4]) -> Box2 {
        Box2::new(b[0], b[1], b[2], b[3])
    }
}

impl From<Box2> for [f32; 4] {
    fn from(b: Box2) -> [f32; 4] {
        b.to_array()
    }
}

impl Box2 {
    pub const fn new(x1: f32, y1: f32, x2: f32, y2: f32) -> Box2 {
        Box2 { x1, y1, x2, y2 }
    }

    /// The identity of `union`: contains nothing, and `empty().union(b) == b`.
    pub const fn empty() -> Box2 {
        Box2::new(
            f32::INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
        )
    }

    pub fn to_array(self) -> [f32; 4] {
        [self.x1, self.y1, self.x2, self.y2]
    }

    pub fn width(&self) -> f32 {
        self.x2 - self.x1
    }

    pub fn height(&self) -> f32 {
        self.y2 - self.y1
    }

    /// True when the box holds some area.
    pub fn is_proper(&self) -> bool {
        self.x2 > self.x1 && self.y2 > self.y1
    }

    pub fn area(&self) -> f32 {
        self.width().max(0.0) * self.height().max(0.0)
    }

    pub fn intersection(&self, o: &Box2) -> f32 {
        let w = (self.x2.min(o.x2) - self.x1.max(o.x1)).max(0.0);
        let h = (self.y2.min(o.y2) - self.y1.max(o.y1)).max(0.0);
        w * h
    }

    pub fn iou(&self, o: &Box2) -> f32 {
        let inter = self.intersection(o);
        let union = self.area() + o.area() - inter;
        if union <= 0.0 {
            0.0
        } else {
            inter / union
        }
    }

    /// Intersection over the smaller of the two areas.
    pub fn ios(&self, o: &Box2) -> f32 {
        let m = self.area().min(o.area());
        if m <= 0.0 {
            0.0
        } else {
            self.intersection(o) / m
        }
    }

    /// The share of this box's area that lies inside `o`.
    pub fn covered_by(&self, o: &Box2) -> f32 {
        self.intersection(o) / self.area().max(1e-6)
    }

    /// The smallest box holding both.
    pub fn union(&self, o: &Box2) -> Box2 {
        Box2::new(
            self.x1.min(o.x1),
            self.y1.min(o.y1),
            self.x2.max(o.x2),
            self.y2.max(o.y2),
        )
    }

    /// Grown to hold the pixel whose top-left corner is `(u, v)`.
    pub fn add_pixel(&self, u: f32, v: f32) -> Box2 {
        Box2::new(
            self.x1.min(u),
            self.y1.min(v),
            self.x2.max(u + 1.0),
            self.y2.max(v + 1.0),
        )
    }

    /// Clamped into a `width x height` image.
    pub fn clip(&self, width: u32, height: u32) -> Box2 {
        let (w, h) = (width as f32, height as f32);
        Box2::new(
            self.x1.clamp(0.0, w),
            self.y1.clamp(0.0, h),
            self.x2.clamp(0.0, w),
            self.y2.clamp(0.0, h),
        )
    }

    /// Grown by `left, top, right, bottom` pixels.
    pub fn expand(&self, left: f32, top: f32, right: f32, bottom: f32) -> Box2 {
        Box2::new(
            self.x1 - left,
            self.y1 - top,
            self.x2 + right,
            self.y2 + bottom,
        )
    }

    /// Does `(u, v)` lie inside, with `tol` pixels of slack on every side?
    pub fn contains(&self, u: f32, v: f32, tol: f32) -> bool {
        u >= self.x1 - tol && u <= self.x2 + tol && v >= self.y1 - tol && v <= self.y2 + tol
    }

    /// Divided by `scale`, then moved by `(dx, dy)`: tensor pixels back to image pixels.
    pub fn unscale(&self, scale: f32, dx: f32, dy: f32) -> Box2 {
        Box2::new(
            self.x1 / scale + dx,
            self.y1 / scale + dy,
            self.x2 / scale + dx,
            self.y2 / scale + dy,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_worked_overlaps() {
        let a = Box2::new(0.0, 0.0, 10.0, 10.0);
        let b = Box2::new(5.0, 0.0, 15.0, 10.0);
        // 50 shared of 150 in all.
        assert_eq!(a.intersection(&b), 50.0);
        assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-6);
        // A 2x2 box inside a 10x10 one: IoU 0.04, but all of the small one is covered.
        let s = Box2::new(1.0, 1.0, 3.0, 3.0);
        assert!((a.iou(&s) - 0.04).abs() < 1e-6);
        assert_eq!(a.ios(&s), 1.0);
        assert_eq!(s.covered_by(&a), 1.0);
        assert!((a.covered_by(&s) - 0.04).abs() < 1e-6);
        assert_eq!(a.union(&b), Box2::new(0.0, 0.0, 15.0, 10.0));
        assert_eq!(Box2::empty().union(&b), b);
        assert_eq!(Box2::empty().area(), 0.0);
        // Disjoint and degenerate boxes.
        let far = Box2::new(20.0, 20.0, 30.0, 30.0);
        assert_eq!(a.iou(&far), 0.0);
        assert_eq!(Box2::default().iou(&Box2::default()), 0.0);
        assert!(!Box2::new(3.0, 0.0, 3.0, 5.0).is_proper());
        assert_eq!(
            Box2::new(-5.0, 10.0, 2000.0, 400.0).clip(1242, 375),
            Box2::new(0.0, 10.0, 1242.0, 375.0)
        );
        assert_eq!(
            Box2::empty().add_pixel(4.0, 7.0).add_pixel(2.0, 9.0),
            Box2::new(2.0, 7.0, 5.0, 10.0)
        );
        assert_eq!(
            Box2::new(0.0, 0.0, 4.0, 8.0).unscale(2.0, 10.0, 20.0),
            Box2::new(10.0, 20.0, 12.0, 24.0)
        );
        assert!(a.contains(10.5, 5.0, 1.0) && !a.contains(11.5, 5.0, 1.0));
    }

    #[test]
    fn wire_form_is_an_array() {
        let b = Box2::new(1.0, 2.0, 3.5, 4.0);
        assert_eq!(serde_json::to_string(&b).unwrap(), "[1.0,2.0,3.5,4.0]");
        assert_eq!(serde_json::from_str::<Box2>("[1,2,3.5,4]").unwrap(), b);
    }
}
