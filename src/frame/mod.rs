//! Input types and their parsers: KITTI velodyne scans, calibration files, `label_2` files and
//! camera images. Every parser returns a typed error naming the field and the problem.

mod calib;
mod cloud;
mod drive;
mod image_io;
mod labels;
mod oxts;

pub use calib::{join_calib, Calib, CalibForm};
pub use cloud::PointCloud;
pub use drive::{discover, find_frame, Drive, FrameFiles, Layout};
pub use image_io::{decode_image, image_header};
pub use labels::{parse_labels, LabelObject};
pub use oxts::{
    parse_imu_to_velo, parse_record, read_imu_to_velo, read_records, velo_poses, OxtsRecord,
    OxtsRef,
};

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

crate::params! {
    /// Explicit input limits; the server makes each one configurable.
    #[derive(Copy)]
    pub struct Limits {
        /// Most points in one scan (an HDL-64E scan has ~120k; 10x that is refused).
        pub max_points: usize = 1_000_000,
        /// Most pixels (width x height) in one image, checked from the header before
        /// decoding, so a decompression bomb is refused without allocating its pixels.
        pub max_image_pixels: u64 = 16_000_000,
        /// Lowest score threshold a request may ask for: below it nearly every anchor is a
        /// candidate (threshold 0 made one request take minutes).
        pub min_score_threshold: f32 = 0.01,
        /// Most detector pixels (tensor width x height, all runs together) one request
        /// may cost: a larger full-native image, or larger regions, are scaled down to fit
        /// (4x a KITTI frame's 1248x384).
        pub max_detector_pixels: u64 = 2_000_000,
        /// Most candidate detections kept for NMS (the best-scoring ones).
        pub max_candidates: usize = 1000,
        /// Most detections kept after NMS (the best-scoring ones).
        pub max_detections: usize = 300,
        /// Most clusters kept after segmentation (the nearest): more become background, so
        /// fusion and the result stay bounded (a KITTI frame has up to ~130).
        pub max_clusters: usize = 2000,
        /// Most ROIs the region planner merges (the nearest clusters'; the others stay
        /// obstacles, unseen by the detector): planning is cubic in them.
        pub max_rois: usize = 256,
    }
}

impl Limits {
    /// Most bytes of a scan file: 16 a point.
    pub fn max_scan_file_bytes(&self) -> u64 {
        self.max_points as u64 * 16
    }

    /// Most bytes of an encoded image file: 4 per allowed pixel and 1 MiB of headers (PNG's
    /// worst case, stored blocks, is about 3 per RGB pixel; JPEG's is less).
    pub fn max_image_file_bytes(&self) -> u64 {
        self.max_image_pixels * 4 + (1 << 20)
    }

    /// The request options within these limits (`Options::validate` checks their ranges).
    pub fn check_options(&self, opts: &crate::api::Options) -> Result<()> {
        if opts.score_threshold < self.min_score_threshold {
            return Err(Error::invalid(
                "options.score_threshold",
                format!(
                    "{} is below the lowest allowed, {} (limits.min_score_threshold)",
                    opts.score_threshold, self.min_score_threshold
                ),
            ));
        }
        Ok(())
    }
}

/// Everything one run of the pipeline needs.
#[derive(Debug, Clone)]
pub struct Frame {
    pub points: PointCloud,
    pub image: image::RgbImage,
    pub calib: Calib,
}

impl Frame {
    /// Builds a frame from the raw bytes a client sends, checking each part and their agreement.
    pub fn from_bytes(points: &[u8], image: &[u8], calib: &str, limits: &Limits) -> Result<Frame> {
        let points = PointCloud::from_kitti_bin(points, limits.max_points)?;
        let image = decode_image(image, limits.max_image_pixels)?;
        let calib = Calib::parse(calib)?;
        let frame = Frame {
            points,
            image,
            calib,
        };
        frame.check()?;
        Ok(frame)
    }

    /// The checks of `from_bytes` that cost microseconds (sizes, image header, calibration,
    /// their agreement), without decoding pixels or reading every point: a server runs them
    /// on arrival, so a bad request is answered at once and never waits in the queue.
    pub fn precheck(points: &[u8], image: &[u8], calib: &str, limits: &Limits) -> Result<()> {
        PointCloud::check_kitti_bin_size(points, limits.max_points)?;
        let (_, w, h) = image_header(image, limits.max_image_pixels)?;
        Calib::parse(calib)?.check_image_size(w, h)
    }

    /// Checks that the calibration fits the image (the principal point lies inside it): a
    /// calibration from another camera would otherwise silently give empty results.
    pub fn check(&self) -> Result<()> {
        self.calib
            .check_image_size(self.image.width(), self.image.height())
    }
}

/// The files of one frame in a KITTI-layout folder.
#[derive(Debug, Clone)]
pub struct KittiPaths {
    pub velodyne: PathBuf,
    pub image: PathBuf,
    pub calib: PathBuf,
    pub label: PathBuf,
}

/// Resolves `DIR/{velodyne,image_2,calib,label_2}` or the same under `DIR/training`.
pub fn kitti_root(dir: &Path) -> Result<PathBuf> {
    for cand in [dir.to_path_buf(), dir.join("training")] {
        if cand.join("velodyne").is_dir() {
            return Ok(cand);
        }
    }
    Err(Error::invalid(
        "kitti",
        format!(
            "{} has no velodyne/ folder (nor training/velodyne/)",
            dir.display()
        ),
    ))
}

impl KittiPaths {
    pub fn new(dir: &Path, id: &str) -> Result<KittiPaths> {
        let root = kitti_root(dir)?;
        Ok(KittiPaths {
            velodyne: root.join("velodyne").join(format!("{id}.bin")),
            image: image_file(&root.join("image_2"), id),
            calib: root.join("calib").join(format!("{id}.txt")),
            label: root.join("label_2").join(format!("{id}.txt")),
        })
    }

    pub fn load(&self, limits: &Limits) -> Result<Frame> {
        load_files(&self.velodyne, &self.image, &self.calib, limits)
    }

    /// The frame's input files, named `name`.
    pub fn files(self, name: &str) -> FrameFiles {
        FrameFiles {
            name: name.to_string(),
            points: self.velodyne,
            image: self.image,
            calib: vec![self.calib],
            oxts: None,
        }
    }

    pub fn labels(&self) -> Result<Vec<LabelObject>> {
        parse_labels(&read_text(&self.label)?)
    }
}

/// Frame ids (file stems) in a KITTI folder's velodyne/, sorted.
pub fn kitti_frame_ids(dir: &Path) -> Result<Vec<String>> {
    let root = kitti_root(dir)?;
    let vdir = root.join("velodyne");
    let mut ids: Vec<String> = std::fs::read_dir(&vdir)
        .map_err(|e| Error::io(vdir.display().to_string(), e))?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let p = e.path();
            (p.extension()? == "bin").then(|| p.file_stem()?.to_str().map(str::to_owned))?
        })
        .collect();
    ids.sort();
    Ok(ids)
}

/// Most bytes of a calibration file (KITTI's largest, calib_cam_to_cam.txt, is ~5 KB).
pub const MAX_CALIB_FILE_BYTES: u64 = 1 << 20;

/// A file of at most `max` bytes, refused from its size before it is read (a stray huge file
/// in a drive folder costs nothing), and read no further than `max` should it grow meanwhile.
pub fn read_bounded(path: &Path, max: u64, field: &str) -> Result<Vec<u8>> {
    use std::io::Read;
    let io = |e| Error::io(path.display().to_string(), e);
    let file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    let too_large =
        |len: u64| Error::too_large(field, format!("{} is {len} bytes", path.display()), max);
    if len > max {
        return Err(too_large(len));
    }
    let mut buf = Vec::with_capacity(len as usize);
    file.take(max + 1).read_to_end(&mut buf).map_err(io)?;
    if buf.len() as u64 > max {
        return Err(too_large(buf.len() as u64));
    }
    Ok(buf)
}

pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path.display().to_string(), e))
}

/// The image of frame `stem` in `dir`: PNG, else JPEG (`.jpg`, `.jpeg`); the PNG's path
/// when there is none, for the error.
pub(crate) fn image_file(dir: &Path, stem: &str) -> PathBuf {
    ["png", "jpg", "jpeg"]
        .iter()
        .map(|e| dir.join(format!("{stem}.{e}")))
        .find(|p| p.exists())
        .unwrap_or_else(|| dir.join(format!("{stem}.png")))
}

/// Loads a frame from three files.
pub fn load_files(points: &Path, image: &Path, calib: &Path, limits: &Limits) -> Result<Frame> {
    FrameFiles {
        name: String::new(),
        points: points.to_path_buf(),
        image: image.to_path_buf(),
        calib: vec![calib.to_path_buf()],
        oxts: None,
    }
    .load(limits)
}
