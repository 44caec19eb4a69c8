//! What the camera does not see of a car the image's side cuts. The scan is whole where the
//! view crop is not: a car parked beside the sensor shows the camera a sliver of its bonnet,
//! but the LiDAR its whole side. Its 3D box (heading, length, which end is the front) is read
//! from the sliver joined with the scan's returns outside the view that touch it; the class,
//! the score and the point labels stay with what the camera saw.

use super::shape::Geometry;
use super::{FuseInput, FuseParams};
use std::cell::OnceCell;

/// Returns nearer the sensor than this (horizontally) are its own vehicle's, as in the view
/// crop (`segment.min_range_m`).
const MIN_RANGE_M: f32 = 2.0;

/// Most returns the join may compare before it gives up (the seen box stays): a real car's
/// out-of-view side takes well under a million; a scan built to stack returns in one cell
/// would otherwise cost the square of their number.
const MAX_COMPARISONS: usize = 1 << 23;

/// Most cells the join's grid may hold (a link wide, over the seen extent and the reach round
/// it): a car's takes about 45 x 45 at the defaults, and seen points, all within the view's
/// 80 m, at most 382 x 382. A grid past it (a link far under the defaults) keeps the seen box.
const MAX_CELLS: usize = 1 << 18;

/// Out-of-view returns by cell, a link wide, over the box the join can reach: an index per
/// cell, not a hash, so no scan can make a lookup slow.
struct Cells {
    origin: (i32, i32),
    nx: usize,
    ny: usize,
    members: Vec<Vec<u32>>,
}

impl Cells {
    /// The cells from `lo` to `hi` (cell indices, inclusive), empty; `None` past `MAX_CELLS`.
    fn new(lo: (i32, i32), hi: (i32, i32)) -> Option<Cells> {
        let nx = usize::try_from(i64::from(hi.0) - i64::from(lo.0) + 1).ok()?;
        let ny = usize::try_from(i64::from(hi.1) - i64::from(lo.1) + 1).ok()?;
        (nx.checked_mul(ny)? <= MAX_CELLS).then(|| Cells {
            origin: lo,
            nx,
            ny,
            members: vec![Vec::new(); nx * ny],
        })
    }

    fn get_mut(&mut self, (cx, cy): (i32, i32)) -> Option<&mut Vec<u32>> {
        let i = usize::try_from(i64::from(cx) - i64::from(self.origin.0)).ok()?;
        let j = usize::try_from(i64::from(cy) - i64::from(self.origin.1)).ok()?;
        (i < self.nx && j < self.ny).then(|| &mut self.members[j * self.nx + i])
    }
}

/// The scan's returns outside the camera's view, found once a frame when a cut car asks.
pub(super) struct Unseen<'a> {
    scan: &'a [[f32; 4]],
    in_view: OnceCell<Vec<bool>>,
}

impl<'a> Unseen<'a> {
    pub fn new(input: &FuseInput<'a>) -> Unseen<'a> {
        Unseen {
            scan: input.scan,
            in_view: OnceCell::new(),
        }
    }

    fn in_view(&self, input: &FuseInput) -> &[bool] {
        self.in_view.get_or_init(|| {
            let mut v = vec![false; self.scan.len()];
            for vp in &input.seg.view {
                if let Some(m) = v.get_mut(vp.idx.get()) {
                    *m = true;
                }
            }
            v
        })
    }

    /// `geom` with the out-of-view returns joined to it: each within `unseen_link_m` of a
    /// point already in, between `unseen_min_height_m` and `unseen_max_height_m` above its
    /// ground, within `unseen_reach_m` of its points' extent. `None` when none joins, or when
    /// the whole spans more than `unseen_max_length_m` (a wall or a hedge joined it: then the
    /// seen part is all that is known of the car).
    pub fn extend(&self, geom: &Geometry, input: &FuseInput, p: &FuseParams) -> Option<Geometry> {
        if geom.xy.is_empty() || p.unseen_link_m <= 0.0 {
            return None;
        }
        let (lo, hi) = extent(&geom.xy);
        let reach = p.unseen_reach_m;
        let (zlo, zhi) = (
            geom.ground_z + p.unseen_min_height_m,
            geom.ground_z + p.unseen_max_height_m,
        );
        let in_view = self.in_view(input);
        let link = p.unseen_link_m;
        let cell = |x: f32, y: f32| ((x / link).floor() as i32, (y / link).floor() as i32);
        let mut grid = Cells::new(
            cell(lo[0] - reach, lo[1] - reach),
            cell(hi[0] + reach, hi[1] + reach),
        )?;
        let mut filed = 0usize;
        for (i, q) in self.scan.iter().enumerate() {
            let inside = q[0] >= lo[0] - reach
                && q[0] <= hi[0] + reach
                && q[1] >= lo[1] - reach
                && q[1] <= hi[1] + reach
                && q[2] >= zlo
                && q[2] <= zhi
                && q[0] * q[0] + q[1] * q[1] >= MIN_RANGE_M * MIN_RANGE_M;
            if inside && !in_view.get(i).copied().unwrap_or(true) {
                if let Some(members) = grid.get_mut(cell(q[0], q[1])) {
                    members.push(i as u32);
                    filed += 1;
                }
            }
        }
        if filed == 0 {
            return None;
        }
        let mut frontier: Vec<[f32; 3]> = geom
            .xy
            .iter()
            .zip(&geom.z)
            .map(|(q, &z)| [q[0], q[1], z])
            .collect();
        let mut joined: Vec<[f32; 4]> = Vec::new();
        let link2 = link * link;
        let mut compared = 0usize;
        // The footprint's rectangle holds every point, so a whole that `extend` keeps spans
        // at most this diagonal in any direction: once the points' bounding box is wider on
        // either axis, the join can only end refused (a wall or hedge is being walked).
        let widest = {
            let long = p.unseen_max_length_m;
            let short = if p.join_max_car_width_m > 0.0 {
                long.min(p.join_max_car_width_m)
            } else {
                long
            };
            long.hypot(short) * (1.0 + 1e-4) + 1e-3
        };
        let (mut blo, mut bhi) = (lo, hi);
        while let Some(a) = frontier.pop() {
            let (cx, cy) = cell(a[0], a[1]);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    let Some(members) = grid.get_mut((cx + dx, cy + dy)) else {
                        continue;
                    };
                    compared += members.len();
                    if compared > MAX_COMPARISONS {
                        return None;
                    }
                    members.retain(|&i| {
                        let q = self.scan[i as usize];
                        let d2 =
                            (q[0] - a[0]).powi(2) + (q[1] - a[1]).powi(2) + (q[2] - a[2]).powi(2);
                        if d2 < link2 {
                            joined.push(q);
                            frontier.push([q[0], q[1], q[2]]);
                            blo = [blo[0].min(q[0]), blo[1].min(q[1])];
                            bhi = [bhi[0].max(q[0]), bhi[1].max(q[1])];
                            false
                        } else {
                            true
                        }
                    });
                }
            }
            if (bhi[0] - blo[0]).max(bhi[1] - blo[1]) > widest {
                return None;
            }
        }
        if joined.is_empty() {
            return None;
        }
        let grown = geom.with_points(&joined);
        let (_, ext, _) = grown.rectangle();
        (ext[0].max(ext[1]) <= p.unseen_max_length_m && !p.wider_than_a_car(ext)).then_some(grown)
    }
}

/// The points' bounding box in x, y.
fn extent(xy: &[[f32; 2]]) -> ([f32; 2], [f32; 2]) {
    xy.iter().fold(
        ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]),
        |(lo, hi), q| {
            (
                [lo[0].min(q[0]), lo[1].min(q[1])],
                [hi[0].max(q[0]), hi[1].max(q[1])],
            )
        },
    )
}

#[cfg(test)]
mod tests {
    use crate::api::{Class, Object};
    use crate::class::CocoClass;
    use crate::fuse::fixtures::{fuse_segmented, one};
    use crate::fuse::FuseParams;
    use crate::segment::synthetic::{flat, scan, SceneBox};

    /// A car parked beside the sensor, 4.5 m long along x, its near side 3.6 m to the left:
    /// `camera()` sees left to y / x = 621 / 700, so of its side only the 1.2 m from x = 4.05
    /// on, and its front; the rest is out of view.
    fn beside() -> SceneBox {
        SceneBox {
            cx: 3.0,
            cy: 4.5,
            l: 4.5,
            w: 1.8,
            h: 1.5,
            bottom: -1.73,
        }
    }

    /// The car detected on what the camera sees of it (its box at the image's left edge),
    /// with `more` in the scan.
    fn car(more: &[SceneBox], p: &FuseParams) -> Object {
        let mut boxes = vec![beside()];
        boxes.extend_from_slice(more);
        car_in(&scan(flat, &boxes, 2000), p)
    }

    /// `car` in the scan `pts`: the one car fused.
    fn car_in(pts: &[[f32; 4]], p: &FuseParams) -> Object {
        let objects = fuse_segmented(pts, false, 0.3, p, |seg| {
            let c = seg
                .clusters
                .iter()
                .find(|c| c.min[1] > 3.0 && c.max[0] > 4.5)
                .expect("the car's seen part is a cluster");
            let mut b = c.image_box;
            b.x1 = 0.0;
            one(CocoClass::CAR, b, 0.8)
        });
        let cars: Vec<Object> = objects
            .into_iter()
            .filter(|o| o.class_id == Class::Car)
            .collect();
        assert_eq!(cars.len(), 1, "{cars:?}");
        cars[0].clone()
    }

    /// The heading's error from the car's axis (x), over half a turn, degrees.
    fn axis_error(o: &Object) -> f32 {
        let yaw = o
            .box_3d
            .as_ref()
            .unwrap()
            .yaw
            .to_degrees()
            .rem_euclid(180.0);
        yaw.min(180.0 - yaw)
    }

    #[test]
    fn a_car_the_image_cuts_gets_its_box_from_the_whole_scan() {
        let on = car(&[], &FuseParams::default());
        let b = on.box_3d.as_ref().unwrap();
        assert!(axis_error(&on) < 5.0, "{b:?}");
        assert!((b.size[0] - 4.5).abs() < 0.3, "the whole length: {b:?}");
        assert!(
            (b.center[0] - 3.0).abs() < 0.3 && (b.center[1] - 4.5).abs() < 0.3,
            "{b:?}"
        );
        // The class, score and points stay what the camera saw.
        let off = car(
            &[],
            &FuseParams {
                unseen_parts: false,
                ..FuseParams::default()
            },
        );
        assert_eq!((on.score, on.num_points), (off.score, off.num_points));
        // Seen alone, the sliver of side is shorter than a car is wide: the length axis is a
        // guess and the length the prior's, the box completed from the seen end.
        let seen = off.box_3d.as_ref().unwrap();
        assert!(!b.heading_ambiguous && seen.heading_ambiguous, "{seen:?}");
        assert!((seen.size[0] - 3.9).abs() < 0.01, "{seen:?}");
    }

    #[test]
    fn a_long_van_the_image_cuts_is_joined_whole_under_the_early_stop() {
        // A van 5.8 m long where the car stood, its front at the same place: under
        // `unseen_max_length_m` (6 m), so the join keeps it whole; the walk stops early only
        // once the points span more than any kept whole can (6.5 m here).
        let van = SceneBox {
            cx: 2.35,
            l: 5.8,
            ..beside()
        };
        let o = car_in(&scan(flat, &[van], 2000), &FuseParams::default());
        let b = o.box_3d.as_ref().unwrap();
        assert!((b.size[0] - 5.8).abs() < 0.3, "the whole length: {b:?}");
        assert!(!b.heading_ambiguous, "{b:?}");
    }

    #[test]
    fn returns_stacked_in_one_place_out_of_view_cost_bounded_work() {
        // Out of view on the cut car's roof, 100,000 returns stacked at one place, and 0.75 m
        // above them in the same cell another 100,000 that join nothing: each return joined
        // would be compared with all of those, 10^10 times.
        let car_alone = car(&[], &FuseParams::default());
        let mut pts = scan(flat, &[beside()], 2000);
        for z in [-0.25, 0.5] {
            pts.extend((0..100_000).map(|k| [1.0 + k as f32 * 1e-7, 4.6, z, 0.5]));
        }
        let t = std::time::Instant::now();
        let stacked = car_in(&pts, &FuseParams::default());
        assert!(t.elapsed().as_secs() < 10, "{:?}", t.elapsed());
        assert_eq!(stacked.score, car_alone.score);
    }

    #[test]
    fn a_link_too_fine_for_the_grid_keeps_the_seen_box() {
        // At 1 mm a link, the seen 1.2 m and the 6 m reach round it would take some 10^8
        // cells: the join gives up and the box is what the camera's part gives, at once.
        let fine = FuseParams {
            unseen_link_m: 0.001,
            ..FuseParams::default()
        };
        let off = FuseParams {
            unseen_parts: false,
            ..FuseParams::default()
        };
        let t = std::time::Instant::now();
        let o = car(&[], &fine);
        assert!(t.elapsed().as_secs() < 10, "{:?}", t.elapsed());
        assert_eq!(o.box_3d, car(&[], &off).box_3d);
    }

    #[test]
    fn a_cut_car_against_a_wall_keeps_the_box_of_what_was_seen() {
        // A wall along the car's far side, out of view, 12 m long: joined to the car it is
        // longer than any car, so the box is what the camera's part gives.
        let wall = SceneBox {
            cx: -2.0,
            cy: 5.6,
            l: 12.0,
            w: 0.3,
            h: 1.4,
            bottom: -1.73,
        };
        let off = FuseParams {
            unseen_parts: false,
            ..FuseParams::default()
        };
        let with_wall = car(&[wall], &FuseParams::default());
        let seen = car(&[wall], &off);
        assert_eq!(with_wall.box_3d, seen.box_3d);
        assert_ne!(with_wall.box_3d, car(&[], &FuseParams::default()).box_3d);
    }

    #[test]
    fn a_cut_car_beside_another_keeps_the_box_of_what_was_seen() {
        // A second parked car 0.3 m past the cut car's far side, out of view and within the
        // link: joined, the footprint is 3.9 m wide, as no car is, so the box is what the
        // camera's part gives; without the width limit the join widens it.
        let next = SceneBox {
            cy: 6.6,
            ..beside()
        };
        let on = FuseParams {
            join_max_car_width_m: 2.5,
            ..FuseParams::default()
        };
        let off = FuseParams {
            unseen_parts: false,
            ..on.clone()
        };
        let with_next = car(&[next], &on);
        assert_eq!(with_next.box_3d, car(&[next], &off).box_3d);
        let unlimited = car(
            &[next],
            &FuseParams {
                join_max_car_width_m: 0.0,
                ..FuseParams::default()
            },
        );
        let width = unlimited.box_3d.as_ref().unwrap().size[1];
        assert!(width > 2.5, "{unlimited:?}");
    }
}
