//! The KITTI `label_2` writer.

use crate::api::{DetectResult, Object};

/// The result's detected objects as KITTI `label_2` lines, score as the 16th field:
/// `type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y score`.
/// Truncation and occlusion are the LiDAR's estimates (`Object::truncation`, `occlusion`);
/// without one, truncation is 0 and occlusion "unknown" (3). Objects without 3D geometry
/// (camera-only, when gating is off) get KITTI's "unknown" 3D values (-1 sizes, -1000
/// location, -10 angles), as its DontCare lines do.
pub fn kitti_lines(r: &DetectResult) -> String {
    r.objects.iter().filter_map(kitti_line).collect()
}

/// KITTI tracking lines (`label_02`): `frame track_id` then the `label_2` fields, for the
/// objects a track holds.
pub fn tracking_lines(frame: usize, r: &DetectResult) -> String {
    r.objects
        .iter()
        .filter_map(|o| Some(format!("{frame} {} {}", o.track_id?, kitti_line(o)?)))
        .collect()
}

/// One object's `label_2` line (with its newline); `None` for LiDAR-only obstacles, which
/// have no KITTI type and stay in the JSON and the point labels.
fn kitti_line(o: &Object) -> Option<String> {
    let (Some(kind), Some(score)) = (o.class_id.kitti_type(), o.score) else {
        return None;
    };
    let b = o.box_2d;
    let (alpha, hwl, loc, ry) = match &o.box_3d {
        Some(b3) => {
            let [x, _, z] = b3.location_cam;
            let mut alpha = b3.rotation_y - x.atan2(z);
            if alpha > std::f32::consts::PI {
                alpha -= std::f32::consts::TAU;
            } else if alpha < -std::f32::consts::PI {
                alpha += std::f32::consts::TAU;
            }
            let [l, w, h] = b3.size;
            (alpha, [h, w, l], b3.location_cam, b3.rotation_y)
        }
        None => (-10.0, [-1.0; 3], [-1000.0; 3], -10.0),
    };
    let truncated = o.truncation.unwrap_or(0.0);
    let occluded = o.occlusion.map_or(3, |v| v.kitti());
    Some(format!(
        "{kind} {truncated:.2} {occluded} {alpha:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {ry:.2} {score:.4}\n",
        b.x1, b.y1, b.x2, b.y2, hwl[0], hwl[1], hwl[2], loc[0], loc[1], loc[2]
    ))
}
