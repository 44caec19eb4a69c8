//! The region planner on hand-made ROIs.

use super::merge::{merge, merge_cost, Item, Wanted};
use super::*;
use crate::api::Look;
use crate::detect::TensorShape;

/// A KITTI image under YOLOX's stride.
const KITTI: Canvas = Canvas {
    width: 1242,
    height: 375,
    stride: 32,
};

#[test]
fn merges_to_at_most_n_on_the_stride_grid() {
    let p = RegionParams::default();
    let rois = [
        Box2::new(100.0, 150.0, 300.0, 300.0),
        Box2::new(310.0, 160.0, 420.0, 290.0),
        Box2::new(900.0, 170.0, 930.0, 200.0),
        Box2::new(950.0, 165.0, 980.0, 195.0),
        Box2::new(600.0, 140.0, 700.0, 320.0),
    ];
    let heights = [150.0, 130.0, 25.0, 25.0, 150.0];
    let inputs: Vec<RoiInput> = rois
        .iter()
        .zip(heights)
        .map(|(b, h)| RoiInput {
            ctx: *b,
            height: h,
            priority: Priority::RoadUser,
            footprint_m: 2.0,
        })
        .collect();
    let r = plan(&inputs, &KITTI, 2, &p);
    assert_eq!(r.len(), 2);
    for reg in &r {
        let g = (32.0 / reg.scale) as u32;
        assert_eq!(reg.x0 % g, 0);
        assert_eq!(reg.y0 % g, 0);
        assert_eq!(reg.tensor.width % 32, 0);
        assert_eq!(reg.tensor.height % 32, 0);
        assert!(reg.x1 <= 1242 && reg.y1 <= 375);
    }
    // Every ROI lies inside some region.
    for b in &rois {
        assert!(
            r.iter().any(|g| g.crop_box().union(b) == g.crop_box()),
            "{b:?}"
        );
    }
    // The two far, short ROIs got their own upscaled region.
    let far = r
        .iter()
        .find(|g| g.x0 as f32 <= 900.0 && g.x1 as f32 >= 980.0)
        .unwrap();
    assert_eq!(far.scale, 2.0);
    let total: usize = r.iter().map(|g| g.pixels()).sum();
    assert!(total as f32 <= 0.4 * 1242.0 * 375.0, "{total}");
    assert!(plan(&[], &KITTI, 2, &p).is_empty());
    assert_eq!(plan(&inputs, &KITTI, 1, &p).len(), 1);
}

#[test]
fn budget_drops_the_upscale() {
    let p = RegionParams {
        pixel_budget: 0.2,
        ..Default::default()
    };
    // One wide band of short ROIs across the image: 2x would cost far too much.
    let rois = [
        Box2::new(0.0, 150.0, 600.0, 200.0),
        Box2::new(620.0, 150.0, 1240.0, 200.0),
    ];
    let inputs: Vec<RoiInput> = rois
        .iter()
        .map(|b| RoiInput {
            ctx: *b,
            height: 30.0,
            priority: Priority::RoadUser,
            footprint_m: 2.0,
        })
        .collect();
    let r = plan(&inputs, &KITTI, 1, &p);
    assert_eq!(r.len(), 1);
    assert_eq!(r[0].scale, 1.0);
    let r = PlannedRegion::new(32, 64, 96, 128, 2.0, 32);
    assert_eq!(
        r.to_image(&Box2::new(0.0, 0.0, 4.0, 8.0)),
        Box2::new(32.0, 64.0, 34.0, 68.0)
    );
    let lb = PlannedRegion::letterbox(
        1242,
        375,
        TensorShape {
            width: 416,
            height: 416,
        },
    );
    assert_eq!(lb.resized(), (416, 126));
}

/// Over budget, the lowest priority goes first, level by level; within budget nothing
/// is left out.
#[test]
fn budget_leaves_out_the_lowest_priority_first() {
    let roi = |x0: f32, x1: f32, priority: Priority| RoiInput {
        ctx: Box2::new(x0, 120.0, x1, 300.0),
        height: 150.0,
        priority,
        footprint_m: 2.0,
    };
    // A road user in the middle, a fragment left of it, a tall hedge at the right edge.
    let inputs = [
        roi(500.0, 700.0, Priority::RoadUser),
        roi(300.0, 400.0, Priority::Fragment),
        roi(1000.0, 1240.0, Priority::Tall),
    ];
    let covers = |r: &[PlannedRegion], x0: f32, x1: f32| {
        r.iter().any(|g| g.x0 as f32 <= x0 && g.x1 as f32 >= x1)
    };
    let plan_at = |budget: f32| {
        let p = RegionParams {
            pixel_budget: budget,
            coarse_pixel_budget: 0.0,
            ..Default::default()
        };
        plan(&inputs, &KITTI, 2, &p)
    };
    // Enough pixels: all three are looked at.
    let r = plan_at(1.0);
    assert!(covers(&r, 500.0, 700.0) && covers(&r, 300.0, 400.0) && covers(&r, 1000.0, 1240.0));
    // Short: the tall one is left out, the fragment stays.
    let r = plan_at(0.25);
    assert!(covers(&r, 500.0, 700.0) && covers(&r, 300.0, 400.0));
    assert!(!covers(&r, 1000.0, 1240.0), "{r:?}");
    // Shorter: only the road user is left.
    let r = plan_at(0.12);
    assert!(covers(&r, 500.0, 700.0));
    assert!(
        !covers(&r, 300.0, 400.0) && !covers(&r, 1000.0, 1240.0),
        "{r:?}"
    );
    // Never below one level: with only road users over budget, they all stay.
    let r = plan_at(0.01);
    assert!(covers(&r, 500.0, 700.0), "{r:?}");
}

/// A near van the budget leaves out is seen at `downscale` within the coarse budget; a
/// short one left out stays unseen (at half scale the detector would not find it).
#[test]
fn left_out_large_rois_get_a_coarse_region() {
    let roi = |x0: f32, x1: f32, y0: f32, y1: f32, priority: Priority| RoiInput {
        ctx: Box2::new(x0, y0, x1, y1),
        height: y1 - y0,
        priority,
        footprint_m: 2.0,
    };
    // A far car (2x), a near van taller than any car, a short post far off to the right.
    let inputs = [
        roi(600.0, 640.0, 170.0, 200.0, Priority::RoadUser),
        roi(20.0, 320.0, 110.0, 310.0, Priority::Tall),
        roi(1150.0, 1160.0, 160.0, 220.0, Priority::Tall),
    ];
    let at = |coarse: f32| {
        let p = RegionParams {
            pixel_budget: 0.05,
            coarse_pixel_budget: coarse,
            ..Default::default()
        };
        plan(&inputs, &KITTI, 2, &p)
    };
    let holds = |r: &[PlannedRegion], b: &RoiInput| r.iter().any(|g| g.holds(&b.ctx));
    let off = at(0.0);
    assert!(
        holds(&off, &inputs[0]) && !holds(&off, &inputs[1]),
        "{off:?}"
    );
    let on = at(0.1);
    let van: Vec<_> = on.iter().filter(|g| g.holds(&inputs[1].ctx)).collect();
    assert_eq!(van.len(), 1, "{on:?}");
    assert_eq!(van[0].scale, 0.5);
    assert!(!holds(&on, &inputs[2]), "{on:?}");
    // The response tells the coarse look from the regions made for the ROIs.
    assert_eq!(van[0].look, Look::Coarse);
    assert!(off.iter().all(|g| g.look == Look::Rois), "{off:?}");
    // The fine regions are as they were; the coarse one costs at most its budget.
    assert!(off.iter().all(|g| on.contains(g)));
    assert!(van[0].pixels() as f32 <= 0.1 * 1242.0 * 375.0);
    // A tighter coarse budget shrinks the look, it does not drop it.
    let tight = at(0.03);
    let van: Vec<_> = tight.iter().filter(|g| g.holds(&inputs[1].ctx)).collect();
    assert!(van.len() == 1 && van[0].scale < 0.5, "{tight:?}");
    assert_eq!(van[0].look, Look::Coarse);
    assert!(van[0].pixels() as f32 <= 0.03 * 1242.0 * 375.0);
}

/// Over budget, a region holding a near car and a far one gives the near car to the
/// coarse look at `downscale` (a car 200 px tall is 100 px there), and the far car, alone,
/// gets back the 2x it asked for; with `split_mixed` off they share one region at 1x.
#[test]
fn a_mixed_region_gives_its_near_rois_to_the_coarse_look() {
    let roi = |x0: f32, x1: f32, y0: f32, y1: f32| RoiInput {
        ctx: Box2::new(x0, y0, x1, y1),
        height: y1 - y0,
        priority: Priority::RoadUser,
        footprint_m: 2.0,
    };
    let near = roi(0.0, 420.0, 170.0, 375.0);
    let far = roi(1100.0, 1140.0, 170.0, 200.0);
    let plan_with = |split_mixed: bool| {
        let p = RegionParams {
            split_mixed,
            ..Default::default()
        };
        plan(&[near, far], &KITTI, 1, &p)
    };
    let total = |r: &[PlannedRegion]| r.iter().map(|g| g.pixels()).sum::<usize>();
    let off = plan_with(false);
    assert_eq!(off.len(), 1, "{off:?}");
    assert_eq!(off[0].scale, 1.0);
    assert!(off[0].holds(&near.ctx) && off[0].holds(&far.ctx));
    let on = plan_with(true);
    assert_eq!(on.len(), 2, "{on:?}");
    let coarse: Vec<_> = on.iter().filter(|g| g.look == Look::Coarse).collect();
    assert_eq!(coarse.len(), 1, "{on:?}");
    assert!(
        coarse[0].holds(&near.ctx) && coarse[0].scale == 0.5,
        "{on:?}"
    );
    let fine: Vec<_> = on.iter().filter(|g| g.look == Look::Rois).collect();
    assert!(fine[0].holds(&far.ctx) && fine[0].scale == 2.0, "{on:?}");
    assert!(!fine[0].holds(&near.ctx));
    assert!(total(&on) < total(&off), "{on:?} {off:?}");
    // Within budget, nothing is split.
    let both_near = plan(
        &[near, roi(440.0, 860.0, 170.0, 375.0)],
        &KITTI,
        1,
        &Default::default(),
    );
    assert!(
        both_near.iter().all(|g| g.look == Look::Rois),
        "{both_near:?}"
    );
}

/// The cached pair costs pick the same merges, in the same order, as costing every pair
/// again after each merge (the plain algorithm, written out here).
#[test]
fn cached_merging_matches_costing_every_pair_again() {
    fn plain(rois: &[Wanted], max_regions: usize, p: &RegionParams) -> Vec<Item> {
        let mut items: Vec<Item> = (0..rois.len())
            .map(|i| Item {
                b: rois[i].roi.ctx,
                scale: rois[i].scale,
                members: vec![i],
            })
            .collect();
        while items.len() > 1 {
            let mut best = (f32::INFINITY, 0, 0);
            for i in 0..items.len() {
                for j in i + 1..items.len() {
                    let d = merge_cost(&items[i], &items[j], p);
                    if d < best.0 {
                        best = (d, i, j);
                    }
                }
            }
            if items.len() <= max_regions && best.0 > 0.0 {
                break;
            }
            let b = items.swap_remove(best.2);
            let a = &mut items[best.1];
            a.b = a.b.union(&b.b);
            a.scale = a.scale.max(b.scale);
            a.members.extend(b.members);
        }
        items
    }
    // A fixed pseudo-random street: 90 ROIs of every height, then 20 repeated or nested, then
    // 12 equal ones in a row.
    let mut state = 0x2545_f491_u32;
    let mut next = |n: u32| {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        (state % n) as f32
    };
    let p = RegionParams::default();
    let mut rois: Vec<Wanted> = (0..90)
        .map(|_| {
            let (x, y, w, h) = (
                next(1100),
                100.0 + next(150),
                8.0 + next(300),
                8.0 + next(200),
            );
            let roi = RoiInput {
                ctx: Box2::new(x, y, (x + w).min(1242.0), (y + h).min(375.0)),
                height: h,
                priority: Priority::RoadUser,
                footprint_m: 2.0,
            };
            Wanted {
                roi,
                scale: p.desired_scale(h),
            }
        })
        .collect();
    // Ties: the same box twice, and boxes inside others, cost alike to merge.
    for k in 0..20 {
        let mut w = rois[k * 3];
        if k % 2 == 1 {
            let b = w.roi.ctx;
            w.roi.ctx = Box2::new(
                b.x1 + 1.0,
                b.y1 + 1.0,
                b.x2.max(b.x1 + 3.0) - 1.0,
                b.y2.max(b.y1 + 3.0) - 1.0,
            );
        }
        rois.push(w);
    }
    // A row of equal cars a stride apart: many merges cost exactly alike.
    for k in 0..12 {
        let x = 32.0 * k as f32;
        rois.push(Wanted {
            roi: RoiInput {
                ctx: Box2::new(x, 160.0, x + 30.0, 190.0),
                height: 30.0,
                priority: Priority::RoadUser,
                footprint_m: 2.0,
            },
            scale: 1.0,
        });
    }
    for max_regions in [1, 2, 4] {
        let (a, b) = (merge(&rois, max_regions, &p), plain(&rois, max_regions, &p));
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert_eq!((x.b, x.scale, &x.members), (y.b, y.scale, &y.members));
        }
    }
}

#[test]
fn fit_caps_the_detector_pixels() {
    // A 4000 x 3999 image at native scale: 4000 x 4000 tensor pixels, 8x the cap.
    let whole = PlannedRegion::whole(4000, 3999, 32);
    assert_eq!(whole.pixels(), 4000 * 4000);
    let fitted = fit(vec![whole], 2_000_000, 32);
    assert!(fitted[0].pixels() <= 2_000_000, "{:?}", fitted[0]);
    // Shrunk by about sqrt(8), not more than the stride rounding needs.
    assert!(fitted[0].pixels() >= 1_800_000, "{:?}", fitted[0]);
    assert_eq!(
        (fitted[0].x1, fitted[0].y1),
        (4000, 3999),
        "the whole image is seen"
    );
    // Within the cap, nothing changes.
    let small = PlannedRegion::whole(1242, 375, 32);
    assert_eq!(fit(vec![small], 2_000_000, 32), vec![small]);
}

#[test]
fn cuts_only_at_crop_edges_inside_the_image() {
    let r = PlannedRegion::new(320, 64, 960, 375, 1.0, 32);
    // Reaches the crop's left edge at x = 320, inside the image: may be cut.
    assert!(r.cuts(&Box2::new(321.0, 150.0, 400.0, 250.0), 1242, 375, 2.0));
    // Reaches the right edge at 960.
    assert!(r.cuts(&Box2::new(900.0, 150.0, 959.0, 250.0), 1242, 375, 2.0));
    // Reaches the top at 64.
    assert!(r.cuts(&Box2::new(400.0, 65.0, 500.0, 250.0), 1242, 375, 2.0));
    // Reaches the bottom, which is the image's own edge: not cut.
    assert!(!r.cuts(&Box2::new(400.0, 150.0, 500.0, 375.0), 1242, 375, 2.0));
    // Well inside.
    assert!(!r.cuts(&Box2::new(400.0, 150.0, 500.0, 250.0), 1242, 375, 2.0));
    // The whole image has no inner edges.
    let w = PlannedRegion::whole(1242, 375, 32);
    assert!(!w.cuts(&Box2::new(0.0, 0.0, 1242.0, 375.0), 1242, 375, 2.0));
}

/// A crowded frame with nothing near to split (all short ROIs of one priority across the
/// width) cannot reach the budget by any step; `max_share` (here 0.6) then scales every region
/// down alike to that share of the whole image's 1x tensor (1248 x 384 for KITTI).
#[test]
fn max_share_caps_a_frame_no_step_brings_within_budget() {
    let inputs: Vec<RoiInput> = (0..12)
        .map(|k| RoiInput {
            ctx: Box2::new(k as f32 * 103.0, 120.0, k as f32 * 103.0 + 100.0, 360.0),
            height: 60.0,
            priority: Priority::RoadUser,
            footprint_m: 2.0,
        })
        .collect();
    let total = |r: &[PlannedRegion]| r.iter().map(|g| g.pixels()).sum::<usize>();
    let whole = (1248 * 384) as f32;
    let at = |max_share: f32| {
        let p = RegionParams {
            max_share,
            ..Default::default()
        };
        let (regions, capped) = plan_capped(&inputs, &KITTI, 2, &p);
        // `plan_capped` says when the cap shrank the regions (for the far band).
        assert_eq!(capped, max_share > 0.0, "{regions:?}");
        regions
    };
    let uncapped = at(0.0);
    // 1x over the width and 240+ rows: over 0.6 of the whole image's tensor.
    assert!(total(&uncapped) as f32 > 0.6 * whole, "{uncapped:?}");
    let capped = at(0.6);
    assert!(total(&capped) as f32 <= 0.6 * whole, "{capped:?}");
    assert_eq!(capped.len(), uncapped.len());
    for (c, u) in capped.iter().zip(&uncapped) {
        // The same crops, each at the same smaller scale.
        assert_eq!((c.x0, c.y0, c.x1, c.y1), (u.x0, u.y0, u.x1, u.y1));
        assert!(
            c.scale < u.scale
                && (c.scale / u.scale - capped[0].scale / uncapped[0].scale).abs() < 1e-6
        );
    }
}

/// The budget step leaves out every cluster taller than a road user at once; what it leaves
/// unspent goes to a far one of vehicle size (a truck's back, 2.6 m) in a 1x region of its own,
/// and the regions planned before are untouched. A pole of that height is not looked at, nor a
/// second tall ROI once the one refill run is spent.
#[test]
fn unspent_budget_looks_at_a_far_truck_the_tall_level_left_out() {
    let roi = |x0: f32, x1: f32, y0: f32, y1: f32, priority: Priority, footprint_m: f32| RoiInput {
        ctx: Box2::new(x0, y0, x1, y1),
        height: y1 - y0,
        priority,
        footprint_m,
    };
    let car = roi(500.0, 600.0, 150.0, 250.0, Priority::RoadUser, 4.0);
    let hedge = roi(100.0, 300.0, 150.0, 250.0, Priority::Tall, 6.0);
    let truck = roi(900.0, 940.0, 160.0, 200.0, Priority::Tall, 2.6);
    let at = |inputs: &[RoiInput], runs: usize| {
        let p = RegionParams {
            // 37,260 px: the car (128 x 128 at 1x) and one 128 x 128 look more, not the hedge.
            pixel_budget: 0.08,
            coarse_pixel_budget: 0.0,
            refill_runs: runs,
            ..Default::default()
        };
        plan(inputs, &KITTI, 2, &p)
    };
    let off = at(&[car, hedge, truck], 0);
    assert_eq!(off.len(), 1, "{off:?}");
    assert!(off[0].holds(&car.ctx));
    let on = at(&[car, hedge, truck], 1);
    assert!(on.contains(&off[0]), "{on:?}");
    let look: Vec<_> = on.iter().filter(|g| g.holds(&truck.ctx)).collect();
    assert_eq!(look.len(), 1, "{on:?}");
    // 40 px tall asks for 2x; the refill gives 1x: the crop grown to 96 px, on the 32 px grid.
    assert_eq!((look[0].scale, look[0].look), (1.0, Look::Rois));
    assert_eq!(
        (look[0].x0, look[0].y0, look[0].x1, look[0].y1),
        (864, 128, 992, 256)
    );
    assert!(!on.iter().any(|g| g.holds(&hedge.ctx)), "{on:?}");
    let total: usize = on.iter().map(|g| g.pixels()).sum();
    assert_eq!(total, 2 * 128 * 128);
    // The same ROI as thin as a pole is not a vehicle's face.
    let post = roi(900.0, 940.0, 160.0, 200.0, Priority::Tall, 0.4);
    let r = at(&[car, hedge, post], 1);
    assert_eq!(r, off);
    // Without room for its 16,384 px (a 23,287 px budget), the truck stays unseen.
    let p = RegionParams {
        pixel_budget: 0.05,
        coarse_pixel_budget: 0.0,
        ..Default::default()
    };
    assert_eq!(plan(&[car, hedge, truck], &KITTI, 2, &p), off);
    // Nor past `max_share` (26,000 px of the 1248 x 384 tensor here), which would shrink
    // every region for it.
    let p = RegionParams {
        pixel_budget: 0.08,
        coarse_pixel_budget: 0.0,
        max_share: 26_000.0 / 479_232.0,
        ..Default::default()
    };
    assert_eq!(plan(&[car, hedge, truck], &KITTI, 2, &p), off);
}
