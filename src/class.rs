//! The service's classes: one enum with its wire name, its point-label value, its COCO source
//! classes and its KITTI `label_2` type. Serde-only, shared by the pipeline, the server, the
//! client SDK and the labeller: the only place a class name is spelt.

use serde::{Deserialize, Serialize};

/// A class of a point or an object. The discriminant is the point-label value (one byte per
/// point in `point_labels` and `.label` files) and an object's `class_id`; the wire values
/// never change.
#[repr(u8)]
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Class {
    /// Outside the camera's view, or not examined.
    #[default]
    None = 0,
    Ground = 1,
    /// Removed as background: too large or too tall to be a road user (buildings, walls,
    /// trees), or too small to be anything.
    Background = 2,
    /// A cluster no detection explained: still reported, a safety system must not drop it.
    Obstacle = 3,
    Car = 4,
    Pedestrian = 5,
    Cyclist = 6,
    Truck = 7,
    /// Any other COCO class (its COCO name is the object's `class`).
    Other = 8,
}

impl Class {
    pub const ALL: [Class; 9] = [
        Class::None,
        Class::Ground,
        Class::Background,
        Class::Obstacle,
        Class::Car,
        Class::Pedestrian,
        Class::Cyclist,
        Class::Truck,
        Class::Other,
    ];

    /// The point-label value.
    pub const fn id(self) -> u8 {
        self as u8
    }

    pub fn from_id(id: u8) -> Option<Class> {
        Class::ALL.get(id as usize).copied()
    }

    /// The wire name (`class` of objects, `/v1/info`, the README).
    pub const fn name(self) -> &'static str {
        match self {
            Class::None => "none",
            Class::Ground => "ground",
            Class::Background => "background",
            Class::Obstacle => "obstacle",
            Class::Car => "car",
            Class::Pedestrian => "pedestrian",
            Class::Cyclist => "cyclist",
            Class::Truck => "truck",
            Class::Other => "other",
        }
    }

    /// A road user or other detected thing (an object's class, not a segmentation verdict).
    pub fn is_object(self) -> bool {
        self >= Class::Car
    }

    /// The service class of a COCO class: people are pedestrians, buses and trucks trucks; a
    /// bicycle is an other thing (`bicycle`) until fusion finds its rider, a cyclist.
    pub fn from_coco(coco: CocoClass) -> Class {
        match coco {
            CocoClass::PERSON => Class::Pedestrian,
            CocoClass::CAR => Class::Car,
            CocoClass::BUS | CocoClass::TRUCK => Class::Truck,
            _ => Class::Other,
        }
    }

    /// The KITTI `label_2` type this class is written as; `None` for segmentation verdicts.
    pub fn kitti_type(self) -> Option<&'static str> {
        match self {
            Class::Car => Some("Car"),
            Class::Pedestrian => Some("Pedestrian"),
            Class::Cyclist => Some("Cyclist"),
            Class::Truck => Some("Truck"),
            Class::Other => Some("Misc"),
            _ => None,
        }
    }

    /// The class of a KITTI `label_2` type that the service detects (Car, Pedestrian,
    /// Cyclist, Truck); `None` for the rest (Van, Misc, DontCare, ...).
    pub fn from_kitti_type(kind: &str) -> Option<Class> {
        [Class::Car, Class::Pedestrian, Class::Cyclist, Class::Truck]
            .into_iter()
            .find(|c| c.kitti_type() == Some(kind))
    }
}

/// Per-point labels as their wire bytes (`point_labels`, `.label` files).
pub fn label_bytes(labels: &[Class]) -> Vec<u8> {
    labels.iter().map(|c| c.id()).collect()
}

impl std::fmt::Display for Class {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// `Class` as its point-label value on the wire (an object's `class_id`).
pub mod as_id {
    use super::Class;
    use serde::{de::Error, Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(c: &Class, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u8(c.id())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Class, D::Error> {
        let v = u8::deserialize(d)?;
        Class::from_id(v).ok_or_else(|| D::Error::custom(format!("unknown class id {v}")))
    }
}

/// A COCO class index (0..80) of the detector's output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct CocoClass(pub u8);

impl CocoClass {
    pub const PERSON: CocoClass = CocoClass(0);
    pub const BICYCLE: CocoClass = CocoClass(1);
    pub const CAR: CocoClass = CocoClass(2);
    pub const BUS: CocoClass = CocoClass(5);
    pub const TRAIN: CocoClass = CocoClass(6);
    pub const TRUCK: CocoClass = CocoClass(7);
    pub const COUNT: usize = COCO_NAMES.len();

    pub fn name(self) -> &'static str {
        COCO_NAMES
            .get(self.0 as usize)
            .copied()
            .unwrap_or("unknown")
    }

    /// The service class.
    pub fn class(self) -> Class {
        Class::from_coco(self)
    }

    /// The name an object of this COCO class carries on the wire: the service class's, or
    /// the COCO name for `Class::Other`.
    pub fn wire_name(self) -> &'static str {
        match self.class() {
            Class::Other => self.name(),
            c => c.name(),
        }
    }
}

/// The 80 COCO class names in the detector's output order.
pub const COCO_NAMES: [&str; 80] = [
    "person",
    "bicycle",
    "car",
    "motorcycle",
    "airplane",
    "bus",
    "train",
    "truck",
    "boat",
    "traffic light",
    "fire hydrant",
    "stop sign",
    "parking meter",
    "bench",
    "bird",
    "cat",
    "dog",
    "horse",
    "sheep",
    "cow",
    "elephant",
    "bear",
    "zebra",
    "giraffe",
    "backpack",
    "umbrella",
    "handbag",
    "tie",
    "suitcase",
    "frisbee",
    "skis",
    "snowboard",
    "sports ball",
    "kite",
    "baseball bat",
    "baseball glove",
    "skateboard",
    "surfboard",
    "tennis racket",
    "bottle",
    "wine glass",
    "cup",
    "fork",
    "knife",
    "spoon",
    "bowl",
    "banana",
    "apple",
    "sandwich",
    "orange",
    "broccoli",
    "carrot",
    "hot dog",
    "pizza",
    "donut",
    "cake",
    "chair",
    "couch",
    "potted plant",
    "bed",
    "dining table",
    "toilet",
    "tv",
    "laptop",
    "mouse",
    "remote",
    "keyboard",
    "cell phone",
    "microwave",
    "oven",
    "toaster",
    "sink",
    "refrigerator",
    "book",
    "clock",
    "vase",
    "scissors",
    "teddy bear",
    "hair drier",
    "toothbrush",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_values_are_fixed() {
        // The point-label values documented in the README and /v1/info.
        let want = [
            (0, "none"),
            (1, "ground"),
            (2, "background"),
            (3, "obstacle"),
            (4, "car"),
            (5, "pedestrian"),
            (6, "cyclist"),
            (7, "truck"),
            (8, "other"),
        ];
        for (id, name) in want {
            let c = Class::from_id(id).unwrap();
            assert_eq!((c.id(), c.name()), (id, name));
            assert_eq!(serde_json::to_string(&c).unwrap(), format!("\"{name}\""));
        }
        assert_eq!(Class::from_id(9), None);
    }

    #[test]
    fn coco_and_kitti_mappings() {
        assert_eq!(CocoClass(0).class(), Class::Pedestrian);
        assert_eq!(CocoClass(1).class(), Class::Other);
        assert_eq!(CocoClass(1).wire_name(), "bicycle");
        assert_eq!(CocoClass(2).class(), Class::Car);
        assert_eq!(CocoClass(5).class(), Class::Truck);
        assert_eq!(CocoClass(7).class(), Class::Truck);
        assert_eq!(CocoClass(9).class(), Class::Other);
        assert_eq!(CocoClass(9).wire_name(), "traffic light");
        assert_eq!(CocoClass(7).wire_name(), "truck");
        assert_eq!(CocoClass(200).name(), "unknown");
        assert_eq!(Class::Other.kitti_type(), Some("Misc"));
        assert_eq!(Class::Obstacle.kitti_type(), None);
        assert_eq!(
            Class::from_kitti_type("Pedestrian"),
            Some(Class::Pedestrian)
        );
        assert_eq!(Class::from_kitti_type("Van"), None);
        assert_eq!(Class::from_kitti_type("DontCare"), None);
    }
}
