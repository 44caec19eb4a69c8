//! The confusion table: each labelled object's type against the class written on it (the
//! object of best 2D IoU >= 0.5 at the operating threshold), so a rule that turns walkers into
//! cyclists shows as a count, whichever stage lost them.

use super::MATCH_IOU;
use crate::api::{Class, Object};
use crate::frame::LabelObject;
use std::collections::BTreeMap;

/// The labelled types tabled (rows), in KITTI's order.
pub const LABELLED: [&str; 7] = [
    "Car",
    "Van",
    "Truck",
    "Pedestrian",
    "Person_sitting",
    "Cyclist",
    "Misc",
];

/// The written classes (columns): the road-user classes, a bicycle with no rider, any other
/// COCO class, a LiDAR obstacle (no detection took it), and nothing at IoU 0.5.
pub const WRITTEN: [&str; 8] = [
    "car",
    "truck",
    "pedestrian",
    "cyclist",
    "bicycle",
    "other",
    "obstacle",
    "nothing",
];

/// Labelled type -> written class -> count, every cell present.
pub type Confusion = BTreeMap<String, BTreeMap<String, usize>>;

pub fn empty() -> Confusion {
    LABELLED
        .iter()
        .map(|l| {
            let row = WRITTEN.iter().map(|w| (w.to_string(), 0)).collect();
            (l.to_string(), row)
        })
        .collect()
}

/// The column an object is written in.
pub fn written(o: &Object) -> &'static str {
    match o.class_id {
        Class::Car => "car",
        Class::Truck => "truck",
        Class::Pedestrian => "pedestrian",
        Class::Cyclist => "cyclist",
        Class::Obstacle => "obstacle",
        _ if o.class == "bicycle" => "bicycle",
        _ => "other",
    }
}

/// Adds one frame: a detector's object of best IoU wins over an obstacle's cluster box.
pub(super) fn add(conf: &mut Confusion, gt: &[LabelObject], objects: &[Object]) {
    for g in gt {
        let Some(row) = conf.get_mut(g.kind.as_str()) else {
            continue;
        };
        let best = |detected: bool| {
            objects
                .iter()
                .filter(|o| (o.class_id != Class::Obstacle) == detected)
                .map(|o| (o.box_2d.iou(&g.bbox), o))
                .filter(|(v, _)| *v >= MATCH_IOU)
                .max_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, o)| written(o))
        };
        let col = best(true).or_else(|| best(false)).unwrap_or("nothing");
        *row.get_mut(col).unwrap() += 1;
    }
}

/// One markdown table of a run's confusion.
pub fn markdown(run: &str, conf: &Confusion) -> String {
    let mut s = format!(
        "{run}: labelled type x written class (best 2D IoU >= {MATCH_IOU}, every label)\n\n| labelled |"
    );
    for w in WRITTEN {
        s.push_str(&format!(" {w} |"));
    }
    s.push_str("\n|---|");
    s.push_str(&"---|".repeat(WRITTEN.len()));
    s.push('\n');
    for l in LABELLED {
        s.push_str(&format!("| {l} |"));
        for w in WRITTEN {
            s.push_str(&format!(" {} |", conf[l][w]));
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::{Box2, Source};

    fn object(class: Class, name: &str, b: [f32; 4]) -> Object {
        Object {
            id: 0,
            class: name.into(),
            class_id: class,
            score: Some(0.9),
            camera_score: Some(0.9),
            source: Source::Fused,
            box_2d: Box2::new(b[0], b[1], b[2], b[3]),
            clusters: vec![],
            num_points: 10,
            box_3d: None,
            distance_m: None,
            truncation: None,
            occlusion: None,
            class_evidence: Default::default(),
            track_id: None,
            velocity: None,
        }
    }

    fn label(kind: &str, b: [f32; 4]) -> LabelObject {
        let line = format!(
            "{kind} 0 0 0 {} {} {} {} 1.7 0.6 0.8 1 1.6 10 0",
            b[0], b[1], b[2], b[3]
        );
        crate::frame::parse_labels(&line).unwrap().remove(0)
    }

    #[test]
    fn each_label_is_counted_once_under_the_best_overlap() {
        let gt = vec![
            label("Pedestrian", [100.0, 100.0, 140.0, 200.0]),
            label("Cyclist", [300.0, 100.0, 380.0, 200.0]),
            label("Car", [500.0, 150.0, 600.0, 220.0]),
            label("DontCare", [0.0, 0.0, 50.0, 50.0]),
        ];
        let objects = vec![
            // On the walker: a cyclist at IoU 1 beats a pedestrian at IoU 0.8.
            object(Class::Cyclist, "cyclist", [100.0, 100.0, 140.0, 200.0]),
            object(
                Class::Pedestrian,
                "pedestrian",
                [100.0, 100.0, 140.0, 180.0],
            ),
            // On the cyclist: a LiDAR obstacle at IoU 1 loses to a bicycle at 0.8.
            object(Class::Obstacle, "obstacle", [300.0, 100.0, 380.0, 200.0]),
            object(Class::Other, "bicycle", [300.0, 120.0, 380.0, 200.0]),
            // Off the car (IoU 0.25): nothing.
            object(Class::Car, "car", [550.0, 150.0, 650.0, 220.0]),
        ];
        let mut conf = empty();
        add(&mut conf, &gt, &objects);
        assert_eq!(conf["Pedestrian"]["cyclist"], 1);
        assert_eq!(conf["Cyclist"]["bicycle"], 1);
        assert_eq!(conf["Car"]["nothing"], 1);
        let total: usize = conf.values().flat_map(|row| row.values()).sum();
        assert_eq!(total, 3, "DontCare is not tabled");
        let md = markdown("ryolo", &conf);
        assert!(
            md.contains("| Pedestrian | 0 | 0 | 0 | 1 | 0 | 0 | 0 | 0 |"),
            "{md}"
        );
    }
}
