//! Pictures like the paper's figures: the camera image with the LiDAR points coloured by label,
//! the cluster ROIs (thin, grey), the detector regions (blue; a coarse look thin, light blue)
//! and the objects (class colour, with the class, score and track id written at each box);
//! below it a bird's-eye view of the points in view, coloured the same way, with object boxes,
//! and a legend of the colours.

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

/// Glyphs are 8 x 8 font pixels drawn this many image pixels wide: 16 px letters read at
/// KITTI's 1242 px.
const TEXT_SCALE: i64 = 2;
const GLYPH_PX: i64 = 8 * TEXT_SCALE;

/// Writes `text` with its top left at (x, y), on a dark band so it reads over any photo.
fn text(img: &mut RgbImage, x: i64, y: i64, s: &str, c: Rgb<u8>) {
    let width = GLYPH_PX * s.chars().count() as i64;
    for dy in -1..=GLYPH_PX {
        for dx in -2..width + 2 {
            put(img, x + dx, y + dy, Rgb([0, 0, 0]));
        }
    }
    for (k, ch) in s.chars().enumerate() {
        let glyph = font8x8::legacy::BASIC_LEGACY
            .get(ch as usize)
            .copied()
            .unwrap_or([0; 8]);
        for (row, bits) in glyph.iter().enumerate() {
            for bit in 0..8 {
                if bits & (1 << bit) == 0 {
                    continue;
                }
                for sy in 0..TEXT_SCALE {
                    for sx in 0..TEXT_SCALE {
                        let px = x + k as i64 * GLYPH_PX + bit * TEXT_SCALE + sx;
                        put(img, px, y + row as i64 * TEXT_SCALE + sy, c);
                    }
                }
            }
        }
    }
}

/// What an object's box says: its class, score and track id.
pub fn caption(o: &crate::api::Object) -> String {
    let mut s = o.class.clone();
    if let Some(score) = o.score {
        s.push_str(&format!(" {score:.2}"));
    }
    if let Some(id) = o.track_id {
        s.push_str(&format!(" #{id}"));
    }
    s
}

/// The colours' meaning, top left of the bird's-eye view.
fn legend(img: &mut RgbImage, top: i64) {
    let entries: [(&str, Rgb<u8>); 10] = [
        ("car", color(Class::Car)),
        ("pedestrian", color(Class::Pedestrian)),
        ("cyclist", color(Class::Cyclist)),
        ("truck", color(Class::Truck)),
        ("other class", color(Class::Other)),
        ("obstacle", color(Class::Obstacle)),
        ("background", color(Class::Background)),
        ("ground", color(Class::Ground)),
        ("detector region", Rgb([60, 120, 255])),
        ("cluster roi", Rgb([160, 160, 160])),
    ];
    for (k, (name, c)) in entries.iter().enumerate() {
        let y = top + 8 + k as i64 * (GLYPH_PX + 4);
        for dy in 0..GLYPH_PX {
            for dx in 0..GLYPH_PX {
                put(img, 8 + dx, y + dy, *c);
            }
        }
        text(img, 8 + GLYPH_PX + 8, y, name, *c);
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
    // Bird's-eye pixel of a Velodyne (x, y): x forward is up, y left is left.
    let to_bev = |x: f32, y: f32| {
        (
            cx - y * BEV_PX_PER_M,
            h as f32 + bev_h as f32 - x * BEV_PX_PER_M,
        )
    };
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
        let (bx, by) = to_bev(pt[0], pt[1]);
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
            let corners = b.footprint().map(|[x, y]| to_bev(x, y));
            for k in 0..4 {
                line(&mut out, corners[k], corners[(k + 1) % 4], c);
            }
            // A tick from the centre to the front: the facing direction.
            let (s, co) = b.yaw.sin_cos();
            let half = b.size[0] / 2.0;
            let front = to_bev(b.center[0] + co * half, b.center[1] + s * half);
            line(&mut out, to_bev(b.center[0], b.center[1]), front, c);
        }
    }
    // Captions last, so no box or point covers them: above the box, or inside it at the top.
    for o in &result.objects {
        if o.class_id == Class::Obstacle {
            continue;
        }
        let b = o.box_2d;
        let y = if b.y1 as i64 >= GLYPH_PX + 2 {
            b.y1 as i64 - GLYPH_PX - 2
        } else {
            b.y1 as i64 + 2
        };
        text(&mut out, b.x1 as i64, y, &caption(o), color(o.class_id));
    }
    legend(&mut out, h as i64);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_draws_the_glyph_bits_scaled() {
        let mut img = RgbImage::new(40, 20);
        text(&mut img, 2, 2, "1", Rgb([255, 0, 0]));
        // font8x8's "1": rows 0x0C 0x0E 0x0C 0x0C 0x0C 0x0C 0x3F 0x00, bit 0 leftmost.
        let lit = |x: u32, y: u32| img.get_pixel(x, y).0 == [255, 0, 0];
        // Row 0 (0x0C): bits 2 and 3 lit, at x = 2 + 2 * bit, two pixels wide and tall.
        assert!(lit(6, 2) && lit(7, 3) && lit(8, 2) && lit(9, 3));
        assert!(!lit(4, 2) && !lit(10, 2));
        // Row 6 (0x3F): bits 0-5.
        assert!((0..6).all(|bit| lit(2 + 2 * bit, 14)));
        // The band behind the text is black, not the photo.
        assert_eq!(img.get_pixel(3, 2).0, [0, 0, 0]);
    }
}
