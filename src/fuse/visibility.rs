//! How much of each object the image shows: KITTI's `truncated` (the share of the object
//! outside the image) from its 3D box, and `occluded` from the LiDAR, which sees what stands
//! in front of it.

use super::{Found, FuseParams};
use crate::api::{ImageSize, Occlusion};
use crate::frame::Calib;
use crate::geom::Box2;
use crate::project::image_box_of;
use crate::segment::Segmentation;

/// How much of one object the image shows (`None`: no LiDAR geometry to tell).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Seen {
    pub truncation: Option<f32>,
    pub occlusion: Option<Occlusion>,
}

/// What the estimate of every object of a frame shares: the camera, the image's frame and
/// the returns bucketed by column.
pub(super) struct Estimator<'a> {
    rows: [[f32; 4]; 3],
    frame: Box2,
    returns: Returns,
    p: &'a FuseParams,
}

impl<'a> Estimator<'a> {
    pub fn new(seg: &Segmentation, calib: &Calib, image: &ImageSize, p: &'a FuseParams) -> Self {
        Estimator {
            rows: calib.image_rows(),
            frame: Box2::new(0.0, 0.0, image.width as f32, image.height as f32),
            returns: Returns::of(seg, image.width),
            p,
        }
    }

    /// Does something nearer hide a part of what `b` holds, for an object whose nearest point
    /// lies at `nearest` metres: would it be occluded by the measure of `of`?
    pub fn hidden_in_part(&self, b: &Box2, nearest: f32) -> bool {
        self.occluded_share(b, nearest)
            .is_some_and(|share| self.p.occlusion(share) != Occlusion::Visible)
    }

    /// Does something nearer stand right under `b` (most returns of a band under its bottom
    /// edge, half its height tall, lie `occluder_margin_m` nearer than `nearest`): is the box
    /// the part of the object that shows over an occluder?
    pub fn hidden_below(&self, b: &Box2, nearest: f32) -> bool {
        let band = Box2::new(b.x1, b.y2, b.x2, b.y2 + b.height() / 2.0);
        self.occluded_share(&band, nearest)
            .is_some_and(|share| share >= self.p.largely_occluded_share)
    }

    /// Of the returns inside `b`, the share at least `occluder_margin_m` nearer than `nearest`
    /// (an object's nearest point); `None` when the box holds none.
    fn occluded_share(&self, b: &Box2, nearest: f32) -> Option<f32> {
        self.returns
            .nearer_share(b, nearest - self.p.occluder_margin_m)
    }

    /// KITTI's truncation and occlusion of an object with LiDAR geometry.
    pub fn of(&self, o: &Found) -> Seen {
        let (Some(b3), Some(distance)) = (&o.box_3d, o.distance_m) else {
            return Seen::default();
        };
        Seen {
            truncation: image_box_of(&self.rows, b3)
                .filter(|whole| whole.area() > 0.0)
                .map(|whole| (1.0 - whole.covered_by(&self.frame)).clamp(0.0, 1.0)),
            occlusion: self
                .occluded_share(&o.box_2d, distance)
                .map(|share| self.p.occlusion(share)),
        }
    }
}

impl FuseParams {
    fn occlusion(&self, nearer_share: f32) -> Occlusion {
        if nearer_share >= self.largely_occluded_share {
            Occlusion::Largely
        } else if nearer_share >= self.partly_occluded_share {
            Occlusion::Partly
        } else {
            Occlusion::Visible
        }
    }
}

/// The non-ground returns in the image, bucketed by pixel column (a counting sort: the
/// view holds tens of thousands): `(u, v, range)`.
struct Returns {
    /// Where each column's returns begin in `points`; one more entry than columns.
    start: Vec<usize>,
    points: Vec<(f32, f32, f32)>,
}

impl Returns {
    fn of(seg: &Segmentation, width: u32) -> Returns {
        let columns = width as usize;
        let column = |u: f32| (u.max(0.0) as usize).min(columns.saturating_sub(1));
        let seen = || seg.view.iter().filter(|q| !q.ground);
        let mut start = vec![0usize; columns + 1];
        for q in seen() {
            start[column(q.u) + 1] += 1;
        }
        for c in 0..columns {
            start[c + 1] += start[c];
        }
        let mut next = start.clone();
        let mut points = vec![(0.0, 0.0, 0.0); start[columns]];
        for q in seen() {
            let c = column(q.u);
            points[next[c]] = (q.u, q.v, q.range);
            next[c] += 1;
        }
        Returns { start, points }
    }

    /// Of the returns inside `b`, the share with a range under `range`; `None` when the box
    /// holds none.
    fn nearer_share(&self, b: &Box2, range: f32) -> Option<f32> {
        let columns = self.start.len() - 1;
        let from = (b.x1.max(0.0) as usize).min(columns);
        let to = ((b.x2.max(0.0) as usize) + 1).min(columns);
        let (mut inside, mut nearer) = (0usize, 0usize);
        for &(u, v, r) in &self.points[self.start[from]..self.start[to.max(from)]] {
            if u >= b.x1 && u <= b.x2 && v >= b.y1 && v <= b.y2 {
                inside += 1;
                nearer += (r < range) as usize;
            }
        }
        (inside > 0).then(|| nearer as f32 / inside as f32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::class::Class;
    use crate::fuse::fixtures::fused;
    use crate::segment::synthetic::{camera, flat, scan, SceneBox, CAR};
    use crate::segment::{segment, Params};

    const IMAGE: ImageSize = ImageSize {
        width: 1242,
        height: 375,
    };

    /// A fused car on `car`'s own 3D box and image box, estimated against a scan of `scene`.
    fn estimated(car: SceneBox, scene: &[SceneBox]) -> Seen {
        let calib = camera();
        let seg = segment(
            &scan(flat, scene, 2000),
            &calib,
            1242,
            375,
            &Params::default(),
        );
        let o = fused(&car, Class::Car, car.image_box().clip(1242, 375));
        let p = FuseParams::default();
        Estimator::new(&seg, &calib, &IMAGE, &p).of(&o)
    }

    #[test]
    fn what_stands_in_front_of_a_car_sets_its_occlusion() {
        assert_eq!(estimated(CAR, &[CAR]).occlusion, Some(Occlusion::Visible));
        // A 0.5 m post at 7 m covering bearings 17-22 deg: the right part of the car's back.
        let post = SceneBox {
            cx: 7.0,
            cy: -2.5,
            l: 0.5,
            w: 0.5,
            h: 1.8,
            ..CAR
        };
        assert_eq!(
            estimated(CAR, &[CAR, post]).occlusion,
            Some(Occlusion::Partly)
        );
        // A 1.4 m wide, 1.8 m tall box at 7 m spans bearings 10.4-20.3 deg and stands over the
        // car's roof line: nearly all of the car is behind it.
        let van = SceneBox {
            cx: 7.0,
            cy: -1.95,
            l: 0.5,
            w: 1.4,
            h: 1.8,
            ..CAR
        };
        assert_eq!(
            estimated(CAR, &[CAR, van]).occlusion,
            Some(Occlusion::Largely)
        );
    }

    #[test]
    fn a_car_across_the_image_edge_is_truncated_by_its_share_outside() {
        assert_eq!(estimated(CAR, &[CAR]).truncation, Some(0.0));
        // Corners at x 8-12 m, y 6.2-7.8 m: u from 621 - 700 * 7.8 / 8 = -61.5 to
        // 621 - 700 * 6.2 / 12 = 259.3, v from 200.4 to 338.4 (inside): 61.5 of 320.8 px
        // wide lie left of the image, a share of 0.192.
        let left = SceneBox {
            cx: 10.0,
            cy: 7.0,
            ..CAR
        };
        let t = estimated(left, &[left]).truncation.unwrap();
        assert!((t - 0.192).abs() < 0.002, "{t}");
        // Reaching behind the camera: no estimate.
        let beside = SceneBox { cx: 1.0, ..left };
        assert_eq!(estimated(beside, &[]).truncation, None);
    }
}
