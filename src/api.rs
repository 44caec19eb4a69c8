//! The request options and the result type: the pipeline returns them, the server sends them as
//! JSON (and maps them to protobuf), the client SDK and the load tester parse them. This module
//! depends on serde alone so that clients need neither the pipeline nor ONNX Runtime.
//!
//! Coordinates: `box_2d` and every image box are pixels of the full input image, `[x1, y1, x2,
//! y2]`, x to the right, y down. 3D values are metres in the Velodyne frame (x forward, y left,
//! z up) unless the name ends in `_cam`, which is KITTI's rectified camera frame (x right, y down,
//! z forward), as in `label_2`.

use serde::{Deserialize, Serialize};

/// Version of this crate, reported in every result.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// Where the detector looks.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, Default, Hash,
)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// R-YOLO: the detector runs only on the (at most N) regions made from the LiDAR clusters.
    #[default]
    Ryolo,
    /// Baseline: the whole image letterboxed to the model's 416x416 input.
    Full,
    /// Baseline: the whole image at its native resolution (padded to the stride grid).
    FullNative,
}

impl Mode {
    pub const ALL: [Mode; 3] = [Mode::Ryolo, Mode::Full, Mode::FullNative];
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Ryolo => "ryolo",
            Mode::Full => "full",
            Mode::FullNative => "full-native",
        }
    }
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "ryolo" => Ok(Mode::Ryolo),
            "full" => Ok(Mode::Full),
            "full-native" | "full_native" => Ok(Mode::FullNative),
            other => Err(format!(
                "unknown mode {other:?}: expected ryolo, full or full-native"
            )),
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Per-request options. Every field is optional in JSON; unknown fields are refused so that a
/// misspelt option is an error, not a silent default.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct Options {
    pub mode: Mode,
    /// Minimum detection score (objectness x class probability), 0..1.
    pub score_threshold: f32,
    /// IoU above which a lower-scored detection of the same class is suppressed, 0..1.
    pub nms_threshold: f32,
    /// Keep only detections that overlap a LiDAR cluster (the study's precision lever).
    /// `None`: on for `ryolo`, off for the full-image baselines.
    pub gate: Option<bool>,
    /// Return one label per input point (`point_labels`). Large: one number per point.
    pub point_labels: bool,
    /// At most this many detector regions in `ryolo` mode (the paper uses 2), and as many more
    /// coarse ones for the large ROIs the pixel budget left out.
    pub max_regions: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            mode: Mode::Ryolo,
            score_threshold: 0.3,
            nms_threshold: 0.45,
            gate: None,
            point_labels: false,
            max_regions: 2,
        }
    }
}

impl Options {
    /// Checks the ranges: `Error::Invalid` naming the field.
    pub fn validate(&self) -> crate::Result<()> {
        let unit = |name: &str, v: f32| {
            if v.is_finite() && (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(crate::Error::invalid(
                    format!("options.{name}"),
                    format!("must be a number in 0..1, got {v}"),
                ))
            }
        };
        unit("score_threshold", self.score_threshold)?;
        unit("nms_threshold", self.nms_threshold)?;
        if !(1..=8).contains(&self.max_regions) {
            return Err(crate::Error::invalid(
                "options.max_regions",
                format!("must be 1..8, got {}", self.max_regions),
            ));
        }
        Ok(())
    }
    pub fn gate_enabled(&self) -> bool {
        self.gate.unwrap_or(self.mode == Mode::Ryolo)
    }
}

pub use crate::class::{Class, CocoClass};
pub use crate::geom::Box2;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ImageSize {
    pub width: u32,
    pub height: u32,
}

/// Where an object's evidence came from.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// A detection matched to LiDAR cluster(s): class from the camera, geometry from the LiDAR.
    Fused,
    /// A LiDAR cluster that no detection explained (class `obstacle`).
    Lidar,
    /// A detection with no cluster behind it (only when gating is off): no 3D geometry.
    Camera,
}

/// A 3D box: centre, size and heading.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Box3d {
    /// Box centre, Velodyne frame, metres.
    pub center: [f32; 3],
    /// Length (along `yaw`), width, height in metres.
    pub size: [f32; 3],
    /// Heading of the length axis about z, radians, in the Velodyne frame.
    pub yaw: f32,
    /// Bottom centre in KITTI's rectified camera frame (as `label_2`'s `x y z`).
    pub location_cam: [f32; 3],
    /// KITTI `rotation_y` (camera frame).
    pub rotation_y: f32,
    /// No seen side was longer than the class's width, so which side is the length was
    /// guessed (the one nearer the line of sight). Which end is the front is `facing_known`'s.
    #[serde(default)]
    pub heading_ambiguous: bool,
    /// Whether some cue told the front from the back (`facing_evidence`); when not,
    /// `rotation_y` is the likelier of the axis's two directions.
    #[serde(default)]
    pub facing_known: bool,
    /// What set the facing direction.
    #[serde(default)]
    pub facing_evidence: FacingEvidence,
}

/// What told a 3D box's front from its back.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum FacingEvidence {
    /// No cue: the likelier direction for where the object stands (`facing_known` false).
    #[default]
    Prior,
    /// The LiDAR's height profile along the length: a car's bonnet is lower than the rear of
    /// its roof or its boot.
    Profile,
    /// The track's motion over the ground (`ryolo label --track`).
    Motion,
}

impl FacingEvidence {
    pub fn name(self) -> &'static str {
        match self {
            FacingEvidence::Prior => "prior",
            FacingEvidence::Profile => "profile",
            FacingEvidence::Motion => "motion",
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Object {
    pub id: u32,
    /// `car`, `pedestrian`, `cyclist`, `truck`, `obstacle`, or another COCO class name
    /// (`Class::name`, or `CocoClass::wire_name` for `other`).
    pub class: String,
    /// The class; on the wire its point-label value (see `Class`).
    #[serde(with = "crate::class::as_id")]
    pub class_id: Class,
    /// The score AP ranks and the threshold applies to: the detector's, moved by the LiDAR's
    /// agreement with the class in gated runs (see the README); `None` for LiDAR-only
    /// obstacles.
    pub score: Option<f32>,
    /// The detector's own score; `None` for LiDAR-only obstacles.
    #[serde(default)]
    pub camera_score: Option<f32>,
    pub source: Source,
    /// Image box: the detection's where there is one, else the cluster's projection.
    pub box_2d: Box2,
    /// The clusters merged into this object (indices into `rois`).
    pub clusters: Vec<u32>,
    pub num_points: u32,
    /// `None` for camera-only objects.
    pub box_3d: Option<Box3d>,
    /// Horizontal distance from the sensor to the closest point of the object, metres.
    pub distance_m: Option<f32>,
    /// The share of the 3D box's image projection outside the image (KITTI `truncated`, 0-1);
    /// `None` without a 3D box, or when the box reaches behind the camera.
    #[serde(default)]
    pub truncation: Option<f32>,
    /// How much of the object nearer things hide, from the LiDAR returns in its image box
    /// (KITTI `occluded` 0-2); `None` for camera-only objects.
    #[serde(default)]
    pub occlusion: Option<Occlusion>,
    /// What decided the class (`ClassEvidence`).
    #[serde(default)]
    pub class_evidence: ClassEvidence,
    /// The track holding the object over its drive (`ryolo label --track`'s tracked files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_id: Option<u32>,
    /// The track's velocity over the ground, m/s, in this frame's camera axes (x right, y
    /// down, z forward), the sensor's own motion taken out: the slope of the track's box
    /// centres over the frames within `--track-velocity-window` seconds either side.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<[f32; 3]>,
}

/// What decided an object's class.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ClassEvidence {
    /// The detector's class as it is (a LiDAR obstacle: the LiDAR alone).
    #[default]
    Camera,
    /// A bicycle box and a person box on it, joined: a cyclist.
    RiderBox,
    /// A person whose points are a bicycle's length across the line of sight, as tall as a
    /// rider: a cyclist seen side-on whose bicycle the detector missed.
    Footprint,
    /// A bicycle with a rider's head and shoulders over it in the points: a cyclist.
    RiderPoints,
    /// A car whose footprint no car has (longer or wider): a truck.
    Size,
}

impl ClassEvidence {
    pub fn name(self) -> &'static str {
        match self {
            ClassEvidence::Camera => "camera",
            ClassEvidence::RiderBox => "rider_box",
            ClassEvidence::Footprint => "footprint",
            ClassEvidence::RiderPoints => "rider_points",
            ClassEvidence::Size => "size",
        }
    }
}

/// KITTI's occlusion levels, as the LiDAR sees them: of the non-ground returns inside an
/// object's image box, the share that lies on something nearer (see `FuseParams`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Occlusion {
    Visible,
    Partly,
    Largely,
}

impl Occlusion {
    /// The wire name (as serde writes it).
    pub const fn name(self) -> &'static str {
        match self {
            Occlusion::Visible => "visible",
            Occlusion::Partly => "partly",
            Occlusion::Largely => "largely",
        }
    }

    /// KITTI's `occluded` value (3, "unknown", is an object without an estimate).
    pub fn kitti(self) -> u8 {
        match self {
            Occlusion::Visible => 0,
            Occlusion::Partly => 1,
            Occlusion::Largely => 2,
        }
    }
}

/// A cluster's projection into the image (one per cluster kept after background removal).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Roi {
    pub cluster: u32,
    pub box_2d: Box2,
    pub num_points: u32,
    pub distance_m: f32,
}

/// A crop the detector ran on, in image pixels, and the scale it was resized by.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Region {
    pub box_2d: Box2,
    pub scale: f32,
    /// The detector's input size for this region, `[width, height]`.
    pub input: [u32; 2],
    /// Why the detector looked there.
    #[serde(default)]
    pub look: Look,
    /// The detector run that saw this region, from 0: regions of about one height share one
    /// run, side by side on one tensor (`detect.pack_runs`).
    #[serde(default)]
    pub run: u32,
    /// That run's input size, `[width, height]` (`input` where the region ran alone).
    #[serde(default)]
    pub run_input: [u32; 2],
}

/// Why the detector looked at a region.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Look {
    /// R-YOLO: a region merged from cluster ROIs, at the scale its ROIs want.
    #[default]
    Rois,
    /// R-YOLO: large ROIs the pixel budget left out, seen at `regions.downscale` or less.
    Coarse,
    /// `full-native`: the whole image at its own scale.
    Whole,
    /// `full`: the whole image letterboxed into the detector's square input.
    Letterbox,
    /// A second look around a detection a region's edge cut, at that region's scale.
    Second,
    /// R-YOLO: the far band (where road users 50-80 m out stand), upscaled, where the LiDAR
    /// has far returns no cluster explains and no region looks (`regions.far_band_*`).
    Band,
}

impl Box3d {
    /// The footprint's corners (Velodyne x, y), in order around it.
    pub fn footprint(&self) -> [[f32; 2]; 4] {
        let (s, c) = self.yaw.sin_cos();
        let (hl, hw) = (self.size[0] / 2.0, self.size[1] / 2.0);
        [(hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)].map(|(a, d)| {
            [
                self.center[0] + c * a - s * d,
                self.center[1] + s * a + c * d,
            ]
        })
    }
}

impl DetectResult {
    /// Detector input pixels of all runs together (what the detector cost scales with): each
    /// run's tensor once, with the padding between regions that share it.
    pub fn detector_pixels(&self) -> u64 {
        let mut seen = std::collections::BTreeSet::new();
        self.regions
            .iter()
            .filter(|g| seen.insert(g.run))
            .map(|g| match g.run_input {
                [0, 0] => g.input[0] as u64 * g.input[1] as u64,
                [w, h] => w as u64 * h as u64,
            })
            .sum()
    }

    /// Detector runs: regions that shared a run count once.
    pub fn detector_runs(&self) -> usize {
        let runs: std::collections::BTreeSet<u32> = self.regions.iter().map(|g| g.run).collect();
        runs.len()
    }
}

/// One detector output after NMS and vehicle pooling, in full-image pixels (before fusion
/// and gating).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Detection {
    pub class: String,
    pub coco_class: String,
    pub score: f32,
    pub box_2d: Box2,
}

/// Milliseconds per stage. `segmentation` is fov+rings+ground+clusters; `detection` is
/// preprocess+inference+postprocess. `queue` is filled in by the server.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Timings {
    pub queue: f64,
    pub decode: f64,
    pub fov: f64,
    pub rings: f64,
    pub ground: f64,
    pub clusters: f64,
    pub segmentation: f64,
    pub rois: f64,
    pub regions: f64,
    pub preprocess: f64,
    pub inference: f64,
    pub postprocess: f64,
    pub detection: f64,
    pub fusion: f64,
    pub total: f64,
}

impl Timings {
    /// (name, value) pairs in pipeline order, for headers, metrics and reports.
    pub fn stages(&self) -> [(&'static str, f64); 15] {
        [
            ("queue", self.queue),
            ("decode", self.decode),
            ("fov", self.fov),
            ("rings", self.rings),
            ("ground", self.ground),
            ("clusters", self.clusters),
            ("segmentation", self.segmentation),
            ("rois", self.rois),
            ("regions", self.regions),
            ("preprocess", self.preprocess),
            ("inference", self.inference),
            ("postprocess", self.postprocess),
            ("detection", self.detection),
            ("fusion", self.fusion),
            ("total", self.total),
        ]
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ModelInfo {
    pub name: String,
    /// sha256 of the model file.
    pub sha256: String,
}

/// Counts that explain what segmentation did.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct SegmentStats {
    pub points: u32,
    pub points_in_view: u32,
    pub rings: u32,
    pub ground_points: u32,
    pub clusters_found: u32,
    pub clusters_kept: u32,
}

/// The result of one frame. This is also the service's JSON body.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DetectResult {
    pub version: String,
    pub model: ModelInfo,
    pub mode: Mode,
    pub image: ImageSize,
    pub objects: Vec<Object>,
    pub rois: Vec<Roi>,
    pub regions: Vec<Region>,
    pub detections: Vec<Detection>,
    pub segmentation: SegmentStats,
    pub timings_ms: Timings,
    /// One value per input point, in input order (the `Class` values); present when asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub point_labels: Option<Vec<u8>>,
}

/// The entries of an API key file, `name:key` a line (blank lines and `#` comments skipped),
/// as the server reads it and as the load tester reads the keys of its lanes. An error names
/// the line, never its key.
pub fn key_file_entries(text: &str) -> Result<Vec<(String, String)>, String> {
    let mut keys: Vec<(String, String)> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (name, secret) = line
            .split_once(':')
            .map(|(a, b)| (a.trim(), b.trim()))
            .filter(|(a, b)| !a.is_empty() && !b.is_empty())
            .ok_or_else(|| format!("line {}: not name:key", n + 1))?;
        if keys.iter().any(|(k, _)| k == name) {
            return Err(format!("line {}: the name {name:?} is given twice", n + 1));
        }
        keys.push((name.to_string(), secret.to_string()));
    }
    if keys.is_empty() {
        return Err("no keys in it".into());
    }
    Ok(keys)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn occlusion_names_are_the_json_ones_and_kitti_levels_in_order() {
        for (o, name, level) in [
            (Occlusion::Visible, "visible", 0),
            (Occlusion::Partly, "partly", 1),
            (Occlusion::Largely, "largely", 2),
        ] {
            assert_eq!((o.name(), o.kitti()), (name, level));
            assert_eq!(serde_json::to_string(&o).unwrap(), format!("\"{name}\""));
        }
    }
}
