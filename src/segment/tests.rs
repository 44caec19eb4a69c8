//! The whole segmentation on synthetic scans: streets with a car, a person, a wall, a curb.

use super::synthetic::{camera, flat, scan, SceneBox};
use super::*;

/// The buildings `scan` puts all around at 75 m.
fn on_buildings(p: &[f32; 4]) -> bool {
    (p[0] * p[0] + p[1] * p[1]).sqrt() > 74.9
}

fn on_box(p: &[f32; 4], b: &SceneBox) -> bool {
    let e = 1e-3;
    (p[0] - b.cx).abs() <= b.l / 2.0 + e
        && (p[1] - b.cy).abs() <= b.w / 2.0 + e
        && p[2] >= b.bottom - e
        && p[2] <= b.bottom + b.h + e
}

/// Runs the segmentation and checks: every ground return is ground, each box is one kept
/// cluster holding (nearly) all its returns above the ground band, walls are dropped.
fn check_scene(
    ground: fn(f32, f32) -> f32,
    objects: &[SceneBox],
    walls: &[SceneBox],
) -> Segmentation {
    let all: Vec<SceneBox> = objects.iter().chain(walls).copied().collect();
    let pts = scan(ground, &all, 1500);
    let seg = segment(&pts, &camera(), 1242, 375, &Params::default());
    assert_eq!(seg.stats.rings, 64);
    check_ground(&seg, &pts, ground, &all);
    assert_eq!(
        seg.clusters.len(),
        objects.len(),
        "clusters: {:?}",
        seg.clusters
            .iter()
            .map(|c| (c.min, c.max))
            .collect::<Vec<_>>()
    );
    for b in objects {
        check_box_is_one_cluster(&seg, &pts, ground, b);
    }
    seg
}

/// At least 99% of the road's returns are ground; no box or wall return above the ground
/// band is.
fn check_ground(
    seg: &Segmentation,
    pts: &[[f32; 4]],
    ground: fn(f32, f32) -> f32,
    all: &[SceneBox],
) {
    let p = Params::default();
    let (mut ground_ok, mut ground_n) = (0, 0);
    for vp in &seg.view {
        let (pt, g) = (&pts[vp.idx.get()], vp.ground);
        if on_buildings(pt) {
            // The lowest return on a wall 18 m past the last ground return is ambiguous
            // (0.45 m up is a 2.5% climb); above 0.7 m it is a wall.
            if pt[2] > ground(pt[0], pt[1]) + 0.7 {
                assert!(!g, "building return {pt:?} taken for ground");
            }
        } else if !all.iter().any(|b| on_box(pt, b)) {
            ground_n += 1;
            ground_ok += g as usize;
        } else if pt[2] > ground(pt[0], pt[1]) + p.ground_thickness_m + 0.1 {
            // The ground estimate is the lowest return of a cell, a few cm up on a wall's
            // foot: 0.1 m of slack above the ground band.
            assert!(!g, "box return {pt:?} taken for ground");
        }
    }
    assert!(ground_n > 1000);
    if (ground_ok as f32) < 0.99 * ground_n as f32 {
        for vp in &seg.view {
            let (pt, g) = (&pts[vp.idx.get()], vp.ground);
            if !g && !on_buildings(pt) && !all.iter().any(|b| on_box(pt, b)) {
                eprintln!(
                    "missed ground {pt:?} r {:.1} az {:.1}",
                    vp.range,
                    vp.azimuth.to_degrees()
                );
            }
        }
        panic!("ground recall {ground_ok}/{ground_n}");
    }
}

/// The box's returns above the ground band are all in one cluster, which holds nothing
/// else and stands on the road's height.
fn check_box_is_one_cluster(
    seg: &Segmentation,
    pts: &[[f32; 4]],
    ground: fn(f32, f32) -> f32,
    b: &SceneBox,
) {
    let p = Params::default();
    let above: Vec<CloudIdx> = seg
        .view
        .iter()
        .filter(|vp| {
            let pt = &pts[vp.idx.get()];
            on_box(pt, b) && pt[2] > b.bottom + p.ground_thickness_m + 0.05
        })
        .map(|vp| vp.idx)
        .collect();
    assert!(above.len() >= 10, "box {b:?} has {} returns", above.len());
    let c = seg
        .clusters
        .iter()
        .find(|c| c.points.contains(&above[0]))
        .unwrap_or_else(|| panic!("box {b:?} not in a cluster"));
    let held = above.iter().filter(|i| c.points.contains(i)).count();
    assert_eq!(
        held,
        above.len(),
        "box {b:?}: cluster holds {held} of {}",
        above.len()
    );
    assert!(
        c.points.iter().all(|&i| on_box(&pts[i.get()], b)),
        "cluster of {b:?} holds other returns"
    );
    let gz = ground(b.cx, b.cy);
    assert!(
        (c.ground_z - gz).abs() < 0.25,
        "ground under {b:?}: {} vs {gz}",
        c.ground_z
    );
}

#[test]
fn one_pass_rings_match_the_two_pass_rings() {
    let pts = scan(flat, &[car(12.0, 2.5, -1.73)], 1500);
    let cam = camera();
    let p = Params::default();
    let (one, n) = fov::crop_with_rings(&pts, &cam, 1242, 375, &p);
    let r = rings::recover_rings(&pts);
    let two = fov::crop(&pts, &r.ring, &cam, 1242, 375, &p);
    assert_eq!(n, r.count);
    assert_eq!(n, 64);
    assert_eq!(one.len(), two.len());
    // The one-pass view comes sorted by ring, then azimuth (what clustering walks) ...
    assert!(one
        .windows(2)
        .all(|w| (w[0].ring, w[0].azimuth) <= (w[1].ring, w[1].azimuth)));
    // ... and holds the same returns with the same rings, ranges, azimuths and pixels as
    // the two-pass one (computed a group at a time there, one at a time here), to the bit.
    let key = |v: &ViewPoint| {
        let bits = [v.x, v.y, v.z, v.range, v.azimuth, v.u, v.v, v.reflectance];
        (v.idx, v.ring, bits.map(f32::to_bits))
    };
    let mut one: Vec<_> = one.iter().map(key).collect();
    one.sort_unstable();
    let two: Vec<_> = two.iter().map(key).collect();
    assert_eq!(one, two);
}

fn car(cx: f32, cy: f32, bottom: f32) -> SceneBox {
    SceneBox {
        cx,
        cy,
        l: 4.0,
        w: 1.8,
        h: 1.5,
        bottom,
    }
}
fn person(cx: f32, cy: f32, bottom: f32) -> SceneBox {
    SceneBox {
        cx,
        cy,
        l: 0.5,
        w: 0.6,
        h: 1.8,
        bottom,
    }
}

#[test]
fn flat_street_with_a_car_a_person_and_a_wall() {
    let wall = SceneBox {
        cx: 25.0,
        cy: -9.0,
        l: 16.0,
        w: 0.3,
        h: 3.0,
        bottom: -1.73,
    };
    let seg = check_scene(
        flat,
        &[car(12.0, 2.5, -1.73), person(9.0, -3.0, -1.73)],
        &[wall],
    );
    assert!(!seg.background.is_empty(), "the wall is background");
}

#[test]
fn uphill_street_with_a_curb() {
    // 10% grade from 10 m on, and a 15 cm curb on the right at y < -4 m.
    fn hill(x: f32, y: f32) -> f32 {
        -1.73 + 0.10 * (x - 10.0).max(0.0) + if y < -4.0 { 0.15 } else { 0.0 }
    }
    let objects = [
        car(25.0, 1.5, hill(25.0, 1.5)),
        person(14.0, -5.5, hill(14.0, -5.5)),
    ];
    // A flat-world ground at -1.73 would call the whole car at 25 m (1.5 m up) ground.
    check_scene(hill, &objects, &[]);
}

#[test]
fn priority_by_height_and_floor() {
    let p = Params::default();
    let at = |bottom: f32, top: f32| Cluster {
        points: vec![],
        view_points: vec![],
        min: [10.0, 0.0, -1.73 + bottom],
        max: [11.0, 1.0, -1.73 + top],
        ground_z: -1.73,
        distance: 10.0,
        image_box: Box2::default(),
    };
    assert_eq!(at(0.1, 1.5).priority(&p), Priority::RoadUser); // a car
    assert_eq!(at(0.0, 1.9).priority(&p), Priority::RoadUser); // a tall person
    assert_eq!(at(0.1, 2.6).priority(&p), Priority::Tall); // a van, or a hedge
    assert_eq!(at(0.9, 1.4).priority(&p), Priority::Fragment); // a car's windows
    assert_eq!(at(0.0, 0.45).priority(&p), Priority::Fragment); // a curb, a low bush
    assert!(Priority::Tall < Priority::Fragment && Priority::Fragment < Priority::RoadUser);
}

#[test]
fn fast_atan2_is_accurate() {
    let mut worst = 0.0f32;
    for i in 0..3600 {
        let a = (i as f32 / 10.0 - 180.0).to_radians();
        for r in [0.5f32, 10.0, 80.0] {
            let (y, x) = (r * a.sin(), r * a.cos());
            worst = worst.max((fast_atan2(y, x) - y.atan2(x)).abs());
        }
    }
    assert!(worst < 4e-6, "worst error {worst}");
    assert_eq!(fast_atan2(0.0, 0.0), 0.0);
}
