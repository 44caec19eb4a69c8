//! The far band on a ray-cast street and on hand-made bands.

use super::*;
use crate::roi::with_far_band;
use crate::segment::synthetic::{camera, flat, scan, SceneBox};
use crate::segment::{segment, Params};

const KITTI: Canvas = Canvas {
    width: 1242,
    height: 375,
    stride: 32,
};

fn on() -> RegionParams {
    let p = RegionParams::default();
    assert_eq!(p.far_band_pixel_budget, 0.1, "on by default");
    p
}

/// A band over rows 160-210 with `returns` unexplained far returns at each of `columns`.
fn band(columns: &[(usize, u16)]) -> FarBand {
    let mut unexplained = vec![0u16; 1242];
    for &(x, n) in columns {
        unexplained[x] = n;
    }
    FarBand {
        y0: 160.0,
        y1: 210.0,
        unexplained,
    }
}

#[test]
fn a_far_post_too_sparse_for_a_cluster_is_the_only_evidence() {
    // A post 0.5 m square, 1 m tall, 60 m straight ahead: two rings and two columns of
    // returns (0.43 deg and 0.24 deg apart), too few for a cluster. The road and the
    // buildings at 75 m are no evidence.
    let post = SceneBox {
        cx: 60.0,
        cy: 0.0,
        l: 0.5,
        w: 0.5,
        h: 1.0,
        bottom: -1.73,
    };
    let calib = camera();
    let sp = Params::default();
    let seg = segment(&scan(flat, &[post], 1500), &calib, 1242, 375, &sp);
    assert!(
        seg.clusters.iter().all(|c| c.min[0] < 50.0),
        "the post is no cluster"
    );
    let b = FarBand::of(&seg, &calib.image_rows(), (1242, 375), &on(), &sp).unwrap();
    // Worked from the pinhole (v = 187 - 700 z / x) over level ground 1.73 m down: the ground
    // 50 m out at 211.2, 3 m over it at 169.2 (50 m) and 175.9 (80 m); 4 px either side.
    assert!((b.y0 - 165.2).abs() < 0.5, "{}", b.y0);
    assert!((b.y1 - 215.2).abs() < 0.5, "{}", b.y1);
    let image = post.image_box();
    let inside: u32 = (0..1242)
        .filter(|&x| x as f32 >= image.x1 - 1.0 && x as f32 <= image.x2 + 1.0)
        .map(|x| b.unexplained[x] as u32)
        .sum();
    let all: u32 = b.unexplained.iter().map(|&n| n as u32).sum();
    assert!((3..5).contains(&inside), "the post's returns: {inside}");
    assert_eq!(all, inside, "evidence off the post");
    let looks = band_looks(&b, &[], &KITTI, &on());
    assert_eq!(looks.len(), 1);
    assert!(looks[0].holds(&image), "{:?} {image:?}", looks[0]);
}

#[test]
fn a_span_no_region_holds_gets_one_upscaled_look_on_the_grid() {
    let b = band(&[(400, 2), (410, 1), (430, 2)]);
    let looks = band_looks(&b, &[], &KITTI, &on());
    let [l] = looks.as_slice() else {
        panic!("{looks:?}")
    };
    assert_eq!((l.look, l.scale), (Look::Band, 2.0));
    // The span (400-431) with 32 px either side, the band's rows, the origin on the 16 px grid
    // (the stride at 2x), the crop filling its tensor.
    assert!(
        l.x0 <= 368 && l.x1 >= 463 && l.y0 <= 160 && l.y1 >= 210,
        "{l:?}"
    );
    assert_eq!((l.x0 % 16, l.y0 % 16), (0, 0));
    assert_eq!(l.tensor.width as u32, 2 * l.crop_w());
    assert_eq!(l.tensor.height as u32, 2 * l.crop_h());
    // 96 x 64 image px at 2x: 192 x 128.
    assert_eq!((l.x0, l.y0, l.x1, l.y1), (368, 160, 464, 224));
}

#[test]
fn columns_a_fine_region_holds_at_1x_are_not_looked_at_again() {
    let b = band(&[(400, 5)]);
    let fine = PlannedRegion::new(320, 128, 512, 256, 1.0, 32);
    assert!(band_looks(&b, &[fine], &KITTI, &on()).is_empty());
    // A coarse look at 0.5 is no look at a 20 px car; a fine region over the band's top half
    // only cuts it.
    let coarse = PlannedRegion {
        look: Look::Coarse,
        ..PlannedRegion::new(320, 128, 512, 256, 0.5, 32)
    };
    assert_eq!(band_looks(&b, &[coarse], &KITTI, &on()).len(), 1);
    let top = PlannedRegion::new(320, 128, 512, 184, 1.0, 32);
    assert_eq!(band_looks(&b, &[top], &KITTI, &on()).len(), 1);
}

#[test]
fn a_stray_return_or_two_is_no_span() {
    let b = band(&[(400, 1), (700, 2)]);
    assert!(band_looks(&b, &[], &KITTI, &on()).is_empty());
}

#[test]
fn the_fullest_spans_go_first_within_the_budget() {
    // Each look is 192 x 128 = 24,576 px; 0.1 of the image is 46,575 px: one of three... two.
    let b = band(&[(100, 3), (600, 9), (1000, 5)]);
    let looks = band_looks(&b, &[], &KITTI, &on());
    let xs: Vec<u32> = looks.iter().map(|l| l.x0).collect();
    assert_eq!(xs, vec![560, 960], "{looks:?}");
    let tight = RegionParams {
        far_band_pixel_budget: 0.06,
        ..RegionParams::default()
    };
    let xs: Vec<u32> = band_looks(&b, &[], &KITTI, &tight)
        .iter()
        .map(|l| l.x0)
        .collect();
    assert_eq!(xs, vec![560]);
    // Nor past `max_share` of the whole image's tensor (1248 x 384 at 1x: 479,232 px).
    let near_cap = PlannedRegion::new(0, 0, 1242, 330, 1.0, 32);
    assert!(near_cap.pixels() + 24_576 > (0.6 * 479_232.0) as usize);
    assert!(band_looks(&b, &[near_cap], &KITTI, &on()).is_empty());
}

#[test]
fn off_the_regions_are_unchanged() {
    let b = band(&[(600, 9)]);
    let fine = vec![PlannedRegion::new(0, 128, 320, 256, 1.0, 32)];
    let off = RegionParams {
        far_band_pixel_budget: 0.0,
        ..RegionParams::default()
    };
    assert_eq!(
        with_far_band(fine.clone(), false, Some(&b), &KITTI, &off),
        fine
    );
    assert_eq!(
        with_far_band(fine.clone(), false, Some(&b), &KITTI, &on()).len(),
        2
    );
}

#[test]
fn a_frame_the_cap_shrank_gets_no_band_look_when_so_set() {
    let b = band(&[(600, 9)]);
    let fine = vec![PlannedRegion::new(0, 128, 320, 256, 0.9, 32)];
    let skip = RegionParams::default();
    assert!(!skip.far_band_when_capped, "off by default");
    assert_eq!(
        with_far_band(fine.clone(), true, Some(&b), &KITTI, &skip),
        fine
    );
    // Uncapped, or with the switch on, the same band gets its look.
    assert_eq!(
        with_far_band(fine.clone(), false, Some(&b), &KITTI, &skip).len(),
        2
    );
    let keep = RegionParams {
        far_band_when_capped: true,
        ..RegionParams::default()
    };
    assert_eq!(
        with_far_band(fine.clone(), true, Some(&b), &KITTI, &keep).len(),
        2
    );
}

#[test]
fn a_span_wider_than_the_budget_is_looked_at_where_it_is_fullest() {
    // Stray returns every 20 px over 600 columns join into one span, whose look (about 670 px
    // at 2x, 128 rows: 172k px) is over the 46,575 px budget; its fullest part fits.
    let mut columns: Vec<(usize, u16)> = (100..700).step_by(20).map(|x| (x, 1)).collect();
    columns.extend((401..421).map(|x| (x, 5)));
    let b = band(&columns);
    let looks = band_looks(&b, &[], &KITTI, &on());
    let [l] = looks.as_slice() else {
        panic!("{looks:?}")
    };
    assert!(l.pixels() <= 46_575, "{l:?}");
    assert!(l.x0 <= 401 && l.x1 >= 421, "{l:?}");
    // 46,575 px / 128 rows / 2 = 181 columns, whole 16 px steps: 176.
    assert_eq!(l.crop_w(), 176);
    assert_eq!(l.x0 % 16, 0);
}
