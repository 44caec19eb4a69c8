//! Pictures like the paper's figures: the camera image with the LiDAR points coloured by label,
//! the cluster ROIs (thin, grey), the detector regions (blue; a coarse look thin, light blue)
//! and the objects (class colour); below it a bird's-eye view of the points in view, coloured
//! the same way, with object boxes.

use crate::api::{Box2, Class, DetectResult, Look};
use crate::frame::Frame;
use image::{Rgb, RgbImage};

pub fn color(class: Class) -> Rgb<u8> {
    Rgb(match class {
        Class::Ground => [90, 90, 90],
        Class::Background => [150, 110, 60],
        Class::Obstacle => [255, 255, 255],
        Class::Car => [255, 40, 40],
        Class::Pedestrian => [40, 255, 40],
        Class::Cyclist => [255, 0, 255],
        Class::Truck => [255, 160, 0],
        Class::Other => [0, 220, 220],
        Class::None => [60, 60, 60],
    })
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn rect(img: &mut RgbImage, b: Box2, c: Rgb<u8>, thick: i64) {
    let (x0, y0, x1, y1) = (b.x1 as i64, b.y1 as i64, b.x2 as i64, b.y2 as i64);
    for t in 0..thick {
        for x in x0..=x1 {
            put(img, x, y0 + t, c);
            put(img, x, y1 - t, c);
        }
        for y in y0..=y1 {
            put(img, x0 + t, y, c);
            put(img, x1 - t, y, c);
        }
    }
}

fn line(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), c: Rgb<u8>) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()) as usize).max(1);
    for k in 0..=n {
        let t = k as f32 / n as f32;
        put(
            img,
            (a.0 + (b.0 - a.0) * t) as i64,
            (a.1 + (b.1 - a.1) * t) as i64,
            c,
        );
    }
}

/// Bird's-eye scale and extent.
const BEV_PX_PER_M: f32 = 8.0;
const BEV_RANGE_M: f32 = 60.0;

/// Draws the two views into one picture (camera on top, bird's-eye view below).
pub fn render(frame: &Frame, result: &DetectResult, labels: &[Class]) -> RgbImage {
    let (w, h) = frame.image.dimensions();
    let bev_h = (BEV_RANGE_M * BEV_PX_PER_M) as u32;
    let mut out = RgbImage::new(w, h + bev_h);
    for (x, y, p) in frame.image.enumerate_pixels() {
        // Darken the photo so the overlays stand out.
        out.put_pixel(x, y, Rgb(p.0.map(|v| (v as u16 * 3 / 5) as u8)));
    }
    let rows = frame.calib.image_rows();
    let cx = w as f32 / 2.0;
    for (i, pt) in frame.points.points.iter().enumerate() {
        let l = labels.get(i).copied().unwrap_or(Class::None);
        if l == Class::None {
            continue;
        }
        let c = color(l);
        if let Some((u, v, _)) = crate::project::project(&rows, [pt[0], pt[1], pt[2]]) {
            if l != Class::Ground {
                put(&mut out, u as i64, v as i64, c);
            }
        }
        // Bird's-eye: x forward is up, y left is left.
        let bx = cx - pt[1] * BEV_PX_PER_M;
        let by = h as f32 + bev_h as f32 - pt[0] * BEV_PX_PER_M;
        if by >= h as f32 {
            put(&mut out, bx as i64, by as i64, c);
        }
    }
    for r in &result.rois {
        rect(&mut out, r.box_2d, Rgb([160, 160, 160]), 1);
    }
    for r in &result.regions {
        let (c, thick) = match r.look {
            Look::Coarse => (Rgb([140, 180, 255]), 1),
            _ => (Rgb([60, 120, 255]), 3),
        };
        rect(&mut out, r.box_2d, c, thick);
    }
    for o in &result.objects {
        let c = color(o.class_id);
        if o.class_id != Class::Obstacle {
            rect(&mut out, o.box_2d, c, 2);
        }
        if let Some(b) = &o.box_3d {
            let corners = b.footprint().map(|[x, y]| {
                (
                    cx - y * BEV_PX_PER_M,
                    h as f32 + bev_h as f32 - x * BEV_PX_PER_M,
                )
            });
            for k in 0..4 {
                line(&mut out, corners[k], corners[(k + 1) % 4], c);
            }
        }
    }
    out
}
