//! LiDAR verification: each detection's score moves in log-odds with what its points say of
//! its class (the image box's height at the points' depth, the points' top, a person's
//! reflectance), so the threshold and AP see the evidence of both sensors. A detection left
//! with no points of its own (all taken by better ones) is contradicted.

use super::shape::Geometry;
use super::visibility::Estimator;
use super::{Candidate, FuseInput, FuseParams};
use crate::api::{Box2, Class};

impl FuseParams {
    /// The lowest detector score fusion may see: the request's threshold, or below it the
    /// verification floor when the LiDAR may lift a detection over it (gated runs).
    pub fn detector_floor(&self, gate: bool, score_threshold: f32) -> f32 {
        if gate && self.verify {
            score_threshold.min(self.verify_floor)
        } else {
            score_threshold
        }
    }
}

/// The score of a detection left with no points of its own: every point under it went to
/// objects ranked above it. Verified, the LiDAR sees no object of its own there (a duplicate,
/// or a part of a neighbour), which contradicts it; else it keeps the camera's score.
pub(super) fn pointless_score(d: &Candidate, verify: bool, p: &FuseParams) -> f32 {
    if verify && !d.far && p.typical_height(d.class).is_some() {
        shift_logit(d.score, -p.contradict_logit)
    } else {
        d.score
    }
}

/// The detection's score moved by the LiDAR's agreement with `class`: contradicted when the
/// image box at the points' depth is far too short or tall for the class, or the points stand
/// too low (a person) or too high (any road user); supported when box and points are both
/// near the class's typical height. Classes without a typical height keep the camera's score.
pub(super) fn verified_score(
    d: &Candidate,
    class: Class,
    geom: &Geometry,
    input: &FuseInput,
    seen: &Estimator,
    p: &FuseParams,
) -> f32 {
    let Some(typical) = p.typical_height(class) else {
        return d.score;
    };
    let cut = input.cut_vertically(&d.bbox);
    let mean_cam = input.calib.velo_to_cam(geom.mean());
    let depth = mean_cam[2];
    let focal = input.calib.p2[(1, 1)] as f32;
    let box_ratio = (!cut && depth > 0.0).then(|| d.bbox.height() * depth / focal / typical);
    let top = input
        .height_past_the_top(&d.bbox, p.top_edge_px, mean_cam, geom.ground_z)
        .map_or(geom.height(), |h| h.max(geom.height()));
    let person = matches!(class, Class::Pedestrian | Class::Cyclist);
    // A box over a nearer thing is as short as what of the object shows over it (asked only
    // of a box too short).
    let short_seen = || p.short_box_hidden_exempt && seen.hidden_below(&d.bbox, geom.distance);
    let contradicted = box_ratio.is_some_and(|r| {
        (r < p.min_box_height_ratio && !short_seen()) || r > p.max_box_height_ratio
    }) || top > p.road_user_max_height_m
        || (person && top < p.person_min_height_m)
        || (person
            && input.seg.unit_reflectance
            && geom.median_reflectance > p.person_max_reflectance);
    let near = |r: f32| r * p.support_height_factor >= 1.0 && r <= p.support_height_factor;
    let min_car_width = p.support_min_car_width_ratio * p.car_width_m;
    let wide_enough = class != Class::Car
        || (d.bbox.width() * depth / input.calib.p2[(0, 0)] as f32 >= min_car_width
            && (!p.support_car_points_width
                || geom.across_ray() >= min_car_width
                || input.cut_sideways(&d.bbox, p.side_edge_px)
                || seen.hidden_in_part(&d.bbox, geom.distance)));
    let supported = box_ratio.is_some_and(near) && near(top / typical) && wide_enough;
    let shift = if contradicted {
        -p.contradict_logit
    } else if supported {
        p.support_logit
    } else {
        0.0
    };
    shift_logit(d.score, shift)
}

/// `score` moved by `shift` in log-odds.
pub(super) fn shift_logit(score: f32, shift: f32) -> f32 {
    if shift == 0.0 {
        return score;
    }
    let s = score.clamp(1e-6, 1.0 - 1e-6);
    1.0 / (1.0 + (-((s / (1.0 - s)).ln() + shift)).exp())
}

impl FuseInput<'_> {
    /// Does `b` touch the image's top or bottom edge (the object is cut there, and the box's
    /// height says nothing of its own)? Strict (1 px), unlike `top_edge_px`: a box stopping a
    /// few pixels short of an edge keeps the box-height cue, which refutes tall "cars".
    pub(super) fn cut_vertically(&self, b: &Box2) -> bool {
        b.y1 <= 1.0 || b.y2 >= self.image.height as f32 - 1.0
    }

    /// Does `b` reach within `tol` pixels of the image's left or right edge (the view cut the
    /// object there, and its returns with it)?
    pub(super) fn cut_sideways(&self, b: &Box2, tol: f32) -> bool {
        b.x1 <= tol || b.x2 >= self.image.width as f32 - tol
    }

    /// How high above `ground_z` an object whose box `b` reaches the image's top row (within
    /// `tol` pixels) stands at least: the height of the box's top row at the depth of its
    /// points' mean `cam` (rectified camera frame), the object rising past what the camera
    /// sees. `None` when `b` stops below the top row.
    fn height_past_the_top(&self, b: &Box2, tol: f32, cam: [f32; 3], ground_z: f32) -> Option<f32> {
        if b.y1 > tol || cam[2] <= 0.0 {
            return None;
        }
        let p2 = &self.calib.p2;
        let (fy, cy, t1, t3) = (p2[(1, 1)], p2[(1, 2)], p2[(1, 3)], p2[(2, 3)]);
        // Row v at depth z: (fy y + cy z + t1) / (z + t3) = v.
        let (v, z) = (b.y1.max(0.0) as f64, cam[2] as f64);
        let y = (v * (z + t3) - cy * z - t1) / fy;
        Some(self.calib.cam_to_velo([cam[0], y as f32, cam[2]])[2] - ground_z)
    }
}

#[cfg(test)]
mod tests {
    use crate::api::{Box2, Class, Source};
    use crate::class::CocoClass;
    use crate::fuse::fixtures::{
        face_box, fuse_scene, fuse_scene_reflecting, fuse_scene_reflecting_by, fuse_scene_with,
        fuse_segmented, one, person_at, sigmoid,
    };
    use crate::fuse::FuseParams;
    use crate::segment::synthetic::SceneBox;
    use crate::segment::synthetic::{flat, scan};

    #[test]
    fn the_lidar_lifts_a_low_scoring_person_it_supports() {
        // 1.75 m tall at 11.7 m: its full box is 1.75 m at the points' depth, its top point
        // within a beam gap (9 cm) of 1.75 m; both near the typical 1.76 m.
        let b = person_at(12.0, 1.75);
        let objects = fuse_scene(b, true, 0.3, |_| one(CocoClass::PERSON, face_box(b), 0.2));
        assert_eq!(objects.len(), 1, "{objects:?}");
        let o = &objects[0];
        assert_eq!(o.class_id, Class::Pedestrian);
        assert_eq!(o.camera_score, Some(0.2));
        let want = sigmoid(0.25f32.ln() + 1.0);
        assert!(
            (o.score.unwrap() - want).abs() < 1e-4,
            "{:?} vs {want}",
            o.score
        );
        // Ungated, the camera's 0.2 stays under the threshold: the points are an obstacle.
        let objects = fuse_scene(b, false, 0.3, |_| one(CocoClass::PERSON, face_box(b), 0.2));
        assert_eq!(objects.len(), 1, "{objects:?}");
        assert_eq!(objects[0].class_id, Class::Obstacle);
    }

    #[test]
    fn a_second_detection_on_points_already_taken_is_demoted() {
        // Two person boxes on one person: the better takes every point; the other, 4 px off,
        // has none of its own and loses the contradiction's 3 in log-odds.
        let b = person_at(12.0, 1.75);
        let dets = |_| {
            let f = face_box(b);
            let mut d = one(CocoClass::PERSON, f, 0.9);
            d.extend(one(
                CocoClass::PERSON,
                Box2::new(f.x1 + 4.0, f.y1, f.x2 + 4.0, f.y2),
                0.6,
            ));
            d
        };
        let objects = fuse_scene(b, true, 0.05, dets);
        assert_eq!(objects.len(), 2, "{objects:?}");
        let second = &objects[1];
        assert_eq!(second.source, Source::Camera);
        assert_eq!(second.camera_score, Some(0.6));
        let want = sigmoid(1.5f32.ln() - 3.0);
        assert!((second.score.unwrap() - want).abs() < 1e-4, "{second:?}");
        // At 0.3 it goes; ungated (no verification) it keeps the camera's 0.6.
        assert_eq!(fuse_scene(b, true, 0.3, dets).len(), 1);
        let ungated = fuse_scene(b, false, 0.3, dets);
        assert_eq!(ungated.len(), 2);
        assert_eq!(ungated[1].score, Some(0.6));
    }

    #[test]
    fn a_person_on_points_too_low_for_one_is_demoted() {
        // A 0.7 m bollard at 9.85 m taken for a person at 0.6.
        let b = person_at(10.0, 0.7);
        let det = |_| one(CocoClass::PERSON, face_box(b), 0.6);
        let want = sigmoid((0.6f32 / 0.4).ln() - 3.0);
        let objects = fuse_scene(b, true, 0.05, det);
        assert_eq!(objects.len(), 1, "{objects:?}");
        assert_eq!(objects[0].class_id, Class::Pedestrian);
        assert!((objects[0].score.unwrap() - want).abs() < 1e-4);
        // At 0.3 the demoted detection goes and its points stay an obstacle.
        let objects = fuse_scene(b, true, 0.3, det);
        assert_eq!(objects.len(), 1, "{objects:?}");
        assert_eq!(objects[0].class_id, Class::Obstacle);
        assert!(objects[0].num_points > 20);
    }

    #[test]
    fn a_person_on_points_returning_at_full_scale_is_demoted() {
        // The supported 1.75 m person of the test above, at the camera's 0.6: diffuse returns
        // (0.3) lift it by 1 in log-odds; retroreflective ones (0.95, a road post's
        // reflectors) contradict it by 3.
        let b = person_at(12.0, 1.75);
        let det = |_| one(CocoClass::PERSON, face_box(b), 0.6);
        for (reflectance, shift) in [(0.3, 1.0), (0.95, -3.0)] {
            let objects = fuse_scene_reflecting(b, reflectance, None, det);
            assert_eq!(objects.len(), 1, "{objects:?}");
            assert_eq!(objects[0].class_id, Class::Pedestrian);
            let want = sigmoid(1.5f32.ln() + shift);
            let got = objects[0].score.unwrap();
            assert!((got - want).abs() < 1e-4, "{reflectance}: {got} vs {want}");
        }
        // In a scan on a 0-255 scale (one return at 200) the same 0.95 says nothing: lifted.
        let objects = fuse_scene_reflecting(b, 0.95, Some(200.0), det);
        let want = sigmoid(1.5f32.ln() + 1.0);
        assert!(
            (objects[0].score.unwrap() - want).abs() < 1e-4,
            "{objects:?}"
        );
    }

    #[test]
    fn a_person_in_a_high_visibility_vest_stays_a_supported_person() {
        // The failure case of the reflectance cue: a road worker whose vest returns at full
        // scale from 0.55 to 1.3 m above his feet (more than a vest covers, and its
        // retroreflective tape is only a few bands of it), the rest of him diffusely (0.3).
        // That is under half his returns, so the median stays diffuse and the LiDAR lifts
        // him as any person (their mean, 0.6, would have contradicted him).
        let b = person_at(12.0, 1.75);
        let det = |_| one(CocoClass::PERSON, face_box(b), 0.6);
        let feet = b.bottom;
        let vest = |q: &[f32; 4]| {
            let up = q[2] - feet;
            if (0.55..=1.3).contains(&up) {
                0.95
            } else {
                0.3
            }
        };
        let objects = fuse_scene_reflecting_by(b, vest, None, det);
        assert_eq!(objects.len(), 1, "{objects:?}");
        assert_eq!(objects[0].class_id, Class::Pedestrian);
        let want = sigmoid(1.5f32.ln() + 1.0);
        let got = objects[0].score.unwrap();
        assert!((got - want).abs() < 1e-4, "{got} vs {want}");
        // The same returns at full scale from his knees up (a post's reflectors, or a person
        // read through a sign) hold most of the points: contradicted.
        let post = |q: &[f32; 4]| if q[2] - feet >= 0.4 { 0.95 } else { 0.3 };
        let objects = fuse_scene_reflecting_by(b, post, None, det);
        let want = sigmoid(1.5f32.ln() - 3.0);
        let got = objects[0].score.unwrap();
        assert!((got - want).abs() < 1e-4, "{got} vs {want}");
    }

    #[test]
    fn a_car_box_too_short_for_its_depth_is_demoted() {
        // A 20 px "car" on a car's points 9.8 m away: 20 x 9.8 / 700 = 0.28 m, a fifth of the
        // typical 1.53 m.
        let b = SceneBox {
            cx: 12.0,
            cy: 0.0,
            l: 4.0,
            w: 1.7,
            h: 1.5,
            bottom: -1.73,
        };
        let full = face_box(b);
        let small = Box2::new(full.x1 + 5.0, full.y2 - 25.0, full.x2 - 5.0, full.y2 - 5.0);
        let objects = fuse_scene(b, true, 0.05, |_| one(CocoClass::CAR, small, 0.9));
        let car = objects.iter().find(|o| o.class_id == Class::Car).unwrap();
        let want = sigmoid(9f32.ln() - 3.0);
        assert!((car.score.unwrap() - want).abs() < 1e-4, "{:?}", car.score);
        assert_eq!(car.camera_score, Some(0.9));
    }

    #[test]
    fn a_car_box_rising_past_the_image_top_this_near_is_no_car() {
        // A truck's rear 3 m ahead whose points the LiDAR sees up to 2.1 m: the test camera
        // (f 700 px, centre row 187, at the sensor 1.73 m up) shows 1.73 + 3 x 187 / 700 =
        // 2.53 m at the top row there, so a box reaching that row is on something taller than
        // any road user (2.3 m). The same box stopping below the row keeps the camera's score
        // (cut at the bottom, its height says nothing).
        let b = SceneBox {
            cx: 5.0,
            cy: 0.0,
            l: 4.0,
            w: 2.0,
            h: 2.1,
            bottom: -1.73,
        };
        let face = face_box(b);
        let score = |top: f32| {
            let bbox = Box2::new(face.x1, top, face.x2, 375.0);
            let objects = fuse_scene(b, true, 0.05, |_| one(CocoClass::CAR, bbox, 0.9));
            let car = objects.iter().find(|o| o.class_id == Class::Car).unwrap();
            car.score.unwrap()
        };
        assert!(face.y1 > 50.0, "{face:?}");
        assert_eq!(score(face.y1), 0.9);
        let want = sigmoid(9f32.ln() - 3.0);
        assert!((score(0.0) - want).abs() < 1e-4, "{}", score(0.0));
    }

    /// A typical car (1.53 m tall, 1.6 m wide) straight ahead, its back 10 m away.
    fn car_ahead() -> SceneBox {
        SceneBox {
            cx: 12.0,
            cy: 0.0,
            l: 4.0,
            w: 1.6,
            h: 1.53,
            bottom: -1.73,
        }
    }

    #[test]
    fn only_a_box_as_wide_as_a_car_is_lifted_as_one() {
        // A typical car (1.53 m tall, 1.6 m wide) straight ahead, its back 10 m away: a car
        // box on its whole back is supported; one on its middle metre (0.6 of a car's width at
        // that depth) is a part of a car, and keeps the camera's score.
        let b = car_ahead();
        let back = face_box(b);
        let middle = Box2::new(621.0 - 35.0, back.y1, 621.0 + 35.0, back.y2);
        let score = |bbox: Box2| {
            let objects = fuse_scene(b, true, 0.05, |_| one(CocoClass::CAR, bbox, 0.2));
            let car = objects.iter().find(|o| o.class_id == Class::Car).unwrap();
            assert_eq!(car.camera_score, Some(0.2));
            car.score.unwrap()
        };
        let lifted = sigmoid(0.25f32.ln() + 1.0);
        assert!((score(back) - lifted).abs() < 1e-4, "{}", score(back));
        assert_eq!(score(middle), 0.2);
    }

    /// A car box on a walker's points, and the walker's own box: the points spread 0.6 m across
    /// the line of sight, no car's width from any side (`support_car_points_width`).
    fn walker_under_a_car_box(p: &FuseParams) -> Vec<crate::api::Object> {
        // 1.75 m tall at 29.7 m: a 1.6 m wide box there is 38 px, the walker's 14 px.
        let b = person_at(30.0, 1.75);
        let face = face_box(b);
        let x = b.cx - b.l / 2.0;
        let half = 0.8 * 700.0 / x;
        let mid = 0.5 * (face.x1 + face.x2);
        let car = Box2::new(mid - half, face.y1, mid + half, face.y2);
        fuse_scene_with(b, &[], true, 0.3, p, |_| {
            let mut d = one(CocoClass::CAR, car, 0.2);
            d.extend(one(CocoClass::PERSON, face, 0.18));
            d
        })
    }

    #[test]
    fn a_car_box_on_a_walkers_points_is_not_lifted_and_the_walker_is() {
        let on = FuseParams {
            verify: true,
            ..FuseParams::default()
        };
        assert!(on.support_car_points_width, "on by default");
        let objects = walker_under_a_car_box(&on);
        let person = objects.iter().find(|o| o.class_id == Class::Pedestrian);
        let person = person.unwrap_or_else(|| panic!("{objects:?}"));
        let lifted = sigmoid((0.18f32 / 0.82).ln() + 1.0);
        assert!((person.score.unwrap() - lifted).abs() < 1e-4, "{person:?}");
        assert!(
            objects.iter().all(|o| o.class_id != Class::Car),
            "{objects:?}"
        );
        // By the box's width alone the car is lifted (0.2 -> 0.40) over the walker's 0.37 and
        // takes the points: the walker is written as a car.
        let off = FuseParams {
            support_car_points_width: false,
            ..on
        };
        let objects = walker_under_a_car_box(&off);
        assert!(
            objects.iter().any(|o| o.class_id == Class::Car),
            "{objects:?}"
        );
        assert!(
            objects.iter().all(|o| o.class_id != Class::Pedestrian),
            "{objects:?}"
        );
    }

    /// A car 18-22 m ahead behind a wall 1.3 m tall at 10 m: over the wall the sensor sees the
    /// car's top 0.6 m only, a box 24 px tall where a car at 18 m stands 60 px. The car's
    /// detection, fused with the points over the wall, at `camera` score (gated, verified).
    fn car_over_a_wall(camera: f32, p: &FuseParams) -> Vec<crate::api::Object> {
        let car = SceneBox {
            cx: 20.0,
            ..car_ahead()
        };
        let wall = SceneBox {
            cx: 10.0,
            cy: 0.0,
            l: 0.3,
            w: 4.0,
            h: 1.3,
            bottom: -1.73,
        };
        let pts = scan(flat, &[car, wall], 2000);
        fuse_segmented(&pts, true, 0.3, p, |seg| {
            let c = seg
                .clusters
                .iter()
                .find(|c| c.distance > 15.0)
                .expect("the car's top is a cluster");
            one(CocoClass::CAR, c.image_box, camera)
        })
    }

    #[test]
    fn a_car_seen_over_a_wall_is_not_too_short_for_a_car() {
        let verified = FuseParams {
            verify: true,
            ..FuseParams::default()
        };
        let car = |p: &FuseParams| {
            car_over_a_wall(0.5, p)
                .into_iter()
                .find(|o| o.class_id == Class::Car && o.score.is_some())
        };
        // Its box's height at its depth is 0.4 of a car's: alone, that contradicts it ...
        let without = FuseParams {
            short_box_hidden_exempt: false,
            ..verified.clone()
        };
        assert!(car(&without).is_none(), "demoted under the threshold");
        // ... but the wall right under the box says why it is short: the camera's score stays.
        let kept = car(&verified).expect("the car over the wall");
        assert_eq!(kept.score, Some(0.5));
        // The rule's failure case, a short false box over a nearer thing: it is never lifted,
        // so a box the camera barely believes stays under the threshold.
        let weak = car_over_a_wall(0.25, &verified);
        assert!(!weak.iter().any(|o| o.class_id == Class::Car), "{weak:?}");
    }

    #[test]
    fn a_car_hidden_in_part_is_lifted_one_half_unseen_keeps_the_cameras_score() {
        // A car 10 m ahead whose left 0.55 m a nearer post (2 m tall at 5.85 m, a cluster of
        // its own) hides shows 1.05 m of its back, under the 1.28 m a car shows from any side:
        // the post in front says why, and its whole-width box is lifted.
        let car = car_ahead();
        let post = SceneBox {
            cx: 6.0,
            cy: 0.45,
            l: 0.3,
            w: 0.6,
            h: 2.0,
            bottom: -1.73,
        };
        let p = FuseParams {
            verify: true,
            ..FuseParams::default()
        };
        let score = |pts: &[[f32; 4]], clusters: usize| {
            let objects = fuse_segmented(pts, true, 0.05, &p, |seg| {
                assert_eq!(seg.clusters.len(), clusters);
                one(CocoClass::CAR, face_box(car), 0.2)
            });
            let found = objects.iter().find(|o| o.class_id == Class::Car);
            let found = found.unwrap_or_else(|| panic!("{objects:?}"));
            assert!(found.num_points > 20, "{found:?}");
            found.score.unwrap()
        };
        let lifted = sigmoid(0.25f32.ln() + 1.0);
        let got = score(&scan(flat, &[car, post], 2000), 2);
        assert!((got - lifted).abs() < 1e-4, "{got}");
        // The rule's failure case: the same 1.05 m with nothing in front (the left half's
        // dark paint returns nothing) loses the lift and keeps the camera's 0.2, not
        // contradicted.
        let mut pts = scan(flat, &[car], 2000);
        pts.retain(|q| !(q[0] > 9.9 && q[0] < 14.1 && q[1] > 0.26 && q[2] > -1.7));
        assert_eq!(score(&pts, 1), 0.2);
    }
}
