//! Study: red in a car's box, by the side of the car the camera sees. A car's rear lamps and
//! reflectors are red by regulation, its head lamps white or amber; seen from behind, the lower
//! outer corners of its box hold red the middle does not. For every labelled car seen end-on
//! (the line of sight within `MAX_OFF_DEG` of its length), the share of strongly red pixels in
//! the outer quarters and in the middle half of the box's lower two thirds.
//!
//! `cargo run --release --example rear_lights -- a` (fold a or b).
mod common;

const MAX_OFF_DEG: f32 = 35.0;

fn red(p: &image::Rgb<u8>) -> bool {
    let [r, g, b] = p.0.map(|c| c as f32);
    r >= 90.0 && r >= 1.6 * g && r >= 1.6 * b
}

fn main() {
    let study = common::study();
    println!("frame\tseen\tpx\toff_deg\touter\tmiddle\tbox");
    for id in study.ids.clone() {
        let (frame, labels) = study.frame(&id);
        let img = &frame.image;
        for l in labels.iter().filter(|l| l.kind == "Car" && l.occluded <= 1) {
            // The ray to the car in the camera's x-z plane, against its heading.
            let ray = l.location[0].atan2(l.location[2]);
            // rotation_y: heading (cos ry, -sin ry) in (x, z); the rear is seen when the car
            // faces away (heading along the ray), the front when it faces the camera.
            let (hx, hz) = (l.rotation_y.cos(), -l.rotation_y.sin());
            let (rx, rz) = (ray.sin(), ray.cos());
            let dot = hx * rx + hz * rz;
            let off = dot.abs().clamp(0.0, 1.0).acos().to_degrees();
            if off > MAX_OFF_DEG {
                continue;
            }
            let seen = if dot > 0.0 { "rear" } else { "front" };
            let b = l.bbox;
            let (x1, x2) = (b.x1.max(0.0) as u32, (b.x2 as u32).min(img.width() - 1));
            let (y1, y2) = (
                (b.y1 + b.height() / 3.0).max(0.0) as u32,
                (b.y2 as u32).min(img.height() - 1),
            );
            let w = (x2 - x1).max(1) as f32;
            let (mut outer, mut n_outer, mut middle, mut n_middle) = (0, 0, 0, 0);
            for y in y1..=y2 {
                for x in x1..=x2 {
                    let t = (x - x1) as f32 / w;
                    let r = red(img.get_pixel(x, y)) as u32;
                    if !(0.25..=0.75).contains(&t) {
                        outer += r;
                        n_outer += 1;
                    } else {
                        middle += r;
                        n_middle += 1;
                    }
                }
            }
            println!(
                "{id}\t{seen}\t{:.0}\t{off:.0}\t{:.3}\t{:.3}\t{:?}",
                b.height(),
                outer as f32 / n_outer.max(1) as f32,
                middle as f32 / n_middle.max(1) as f32,
                [b.x1 as i32, b.y1 as i32, b.x2 as i32, b.y2 as i32]
            );
        }
    }
}
