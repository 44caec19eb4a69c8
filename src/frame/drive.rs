//! Drives as fleets record them: what a folder holds, found from its layout, as drives of
//! frames in recording order.
//!
//! - KITTI object benchmark: `DIR[/training]/{velodyne,image_2,calib}/NNNNNN.*`, one drive.
//! - KITTI raw, a date folder: `DATE/calib_cam_to_cam.txt`, `DATE/calib_velo_to_cam.txt` and
//!   one or more `DATE/*_sync/{velodyne_points,image_02}/data/NNNNNNNNNN.*`, a drive each.
//! - KITTI raw, one drive folder: `DATE/X_sync/...`, the calibration in its parent (or in it).
//! - KITTI tracking: `DIR[/training]/{velodyne,image_02}/SSSS/NNNNNN.*` and `calib/SSSS.txt`,
//!   a drive per sequence.

use super::{
    image_file, join_calib, kitti_frame_ids, kitti_root, read_bounded, Frame, Limits, OxtsRef,
    MAX_CALIB_FILE_BYTES,
};
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// Which layout a folder holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    Object,
    RawDate,
    RawDrive,
    Tracking,
}

/// The files of one frame. `calib` holds one file, or a raw drive's two
/// (`calib_cam_to_cam.txt`, `calib_velo_to_cam.txt`), read one after the other.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameFiles {
    /// The frame's own name (the file stem: `000008`, `0000000017`).
    pub name: String,
    pub points: PathBuf,
    pub image: PathBuf,
    pub calib: Vec<PathBuf>,
    /// The frame's GPS/IMU record, where the recording has OXTS data and the IMU's calibration.
    pub oxts: Option<OxtsRef>,
}

impl FrameFiles {
    /// The calibration text: the files one after the other (`join_calib`).
    pub fn calib_text(&self) -> Result<String> {
        self.calib.iter().try_fold(String::new(), |text, p| {
            let bytes = read_bounded(p, MAX_CALIB_FILE_BYTES, "calib")?;
            let part = String::from_utf8(bytes).map_err(|_| {
                Error::invalid("calib", format!("{} is not UTF-8 text", p.display()))
            })?;
            Ok(if text.is_empty() {
                part
            } else {
                join_calib(text, Some(part))
            })
        })
    }

    /// The three files, each refused from its size past its limit.
    pub fn read(&self, limits: &Limits) -> Result<(Vec<u8>, Vec<u8>, String)> {
        Ok((
            read_bounded(&self.points, limits.max_scan_file_bytes(), "points")?,
            read_bounded(&self.image, limits.max_image_file_bytes(), "image")?,
            self.calib_text()?,
        ))
    }

    pub fn load(&self, limits: &Limits) -> Result<Frame> {
        let (points, image, calib) = self.read(limits)?;
        Frame::from_bytes(&points, &image, &calib, limits)
    }
}

/// One recording: its name (the output subfolder) and its frames in recording order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Drive {
    pub name: String,
    pub layout: Layout,
    pub frames: Vec<FrameFiles>,
}

fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "drive".into())
}

/// Sub-folders of `dir`, sorted by name.
fn subdirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir.display().to_string(), e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    Ok(v)
}

/// Stems of the `ext` files in `dir` in recording order: numerically where the names are
/// numbers (KITTI's zero-padded frame numbers), else by name.
fn stems(dir: &Path, ext: &str) -> Result<Vec<String>> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir.display().to_string(), e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .filter_map(|p| p.file_stem()?.to_str().map(str::to_owned))
        .collect();
    v.sort_by(|a, b| match (a.parse::<u64>(), b.parse::<u64>()) {
        (Ok(x), Ok(y)) => x.cmp(&y).then(a.cmp(b)),
        _ => a.cmp(b),
    });
    Ok(v)
}

/// The frames of one recording: each scan in `scans` with the image of its name in `images`,
/// all with `calib`.
fn frames_in(scans: &Path, images: &Path, calib: &[PathBuf]) -> Result<Vec<FrameFiles>> {
    Ok(stems(scans, "bin")?
        .into_iter()
        .map(|name| FrameFiles {
            points: scans.join(format!("{name}.bin")),
            image: image_file(images, &name),
            calib: calib.to_vec(),
            oxts: None,
            name,
        })
        .collect())
}

const CAM_TO_CAM: &str = "calib_cam_to_cam.txt";
const VELO_TO_CAM: &str = "calib_velo_to_cam.txt";
const IMU_TO_VELO: &str = "calib_imu_to_velo.txt";

fn raw_calib_in(dir: &Path) -> Option<Vec<PathBuf>> {
    let pair = vec![dir.join(CAM_TO_CAM), dir.join(VELO_TO_CAM)];
    pair.iter().all(|p| p.is_file()).then_some(pair)
}

fn is_raw_drive(dir: &Path) -> bool {
    dir.join("velodyne_points/data").is_dir() && dir.join("image_02/data").is_dir()
}

fn raw_drive(dir: &Path, calib: Vec<PathBuf>) -> Result<Drive> {
    let mut frames = frames_in(
        &dir.join("velodyne_points/data"),
        &dir.join("image_02/data"),
        &calib,
    )?;
    // OXTS records (`oxts/data/NAME.txt`) with the IMU's calibration beside the others.
    let imu = calib
        .first()
        .and_then(|c| c.parent())
        .map(|d| d.join(IMU_TO_VELO))
        .filter(|p| p.is_file());
    if let Some(imu) = imu {
        for f in &mut frames {
            let file = dir.join("oxts/data").join(format!("{}.txt", f.name));
            f.oxts = file.is_file().then(|| OxtsRef {
                file,
                line: 0,
                imu_to_velo: imu.clone(),
            });
        }
    }
    Ok(Drive {
        name: name_of(dir),
        layout: Layout::RawDrive,
        frames,
    })
}

fn tracking_root(dir: &Path) -> Option<PathBuf> {
    [dir.to_path_buf(), dir.join("training")]
        .into_iter()
        .find(|d| {
            d.join("velodyne").is_dir() && d.join("image_02").is_dir() && d.join("calib").is_dir()
        })
}

/// A layout's reading of a folder (`None`: the folder is not in that layout).
type LayoutReader = fn(&Path) -> Option<Result<Vec<Drive>>>;

/// What `dir` holds, as drives (see the module docs).
pub fn discover(dir: &Path) -> Result<Vec<Drive>> {
    if !dir.is_dir() {
        return Err(Error::invalid(
            "input",
            format!("{} is not a folder", dir.display()),
        ));
    }
    let layouts: [LayoutReader; 4] = [
        raw_date_drives,
        one_raw_drive,
        tracking_drives,
        object_drive,
    ];
    layouts.iter().find_map(|l| l(dir)).unwrap_or_else(|| {
        Err(Error::invalid(
            "input",
            format!(
                "{} holds no KITTI layout: expected velodyne/ + image_2/ + calib/ (object), \
                 {CAM_TO_CAM} + {VELO_TO_CAM} with *_sync/velodyne_points/data (raw), \
                 velodyne_points/data + image_02/data (a raw drive) or velodyne/SSSS/ + \
                 image_02/SSSS/ + calib/SSSS.txt (tracking)",
                dir.display()
            ),
        ))
    })
}

/// A raw date folder: the day's calibration beside its `*_sync` drives.
fn raw_date_drives(dir: &Path) -> Option<Result<Vec<Drive>>> {
    let calib = raw_calib_in(dir)?;
    let drives: Vec<PathBuf> = match subdirs(dir) {
        Ok(d) => d.into_iter().filter(|d| is_raw_drive(d)).collect(),
        Err(e) => return Some(Err(e)),
    };
    if drives.is_empty() {
        return None;
    }
    Some(
        drives
            .iter()
            .map(|d| {
                let mut drive = raw_drive(d, calib.clone())?;
                drive.layout = Layout::RawDate;
                Ok(drive)
            })
            .collect(),
    )
}

/// One raw drive, its calibration in it or in its parent (the date folder).
fn one_raw_drive(dir: &Path) -> Option<Result<Vec<Drive>>> {
    if !is_raw_drive(dir) {
        return None;
    }
    let calib = dir
        .parent()
        .and_then(raw_calib_in)
        .or_else(|| raw_calib_in(dir))
        .ok_or_else(|| {
            Error::invalid(
                "input",
                format!(
                    "{} is a KITTI raw drive, but neither it nor its parent holds \
                     {CAM_TO_CAM} and {VELO_TO_CAM}",
                    dir.display()
                ),
            )
        });
    Some(calib.and_then(|calib| Ok(vec![raw_drive(dir, calib)?])))
}

/// The tracking layout: a drive per sequence.
fn tracking_drives(dir: &Path) -> Option<Result<Vec<Drive>>> {
    let root = tracking_root(dir)?;
    let sequences = match subdirs(&root.join("velodyne")) {
        Ok(s) => s,
        Err(e) => return Some(Err(e)),
    };
    Some(
        sequences
            .iter()
            .map(|seq| {
                let name = name_of(seq);
                let images = root.join("image_02").join(&name);
                let calib = [root.join("calib").join(format!("{name}.txt"))];
                let mut frames = frames_in(seq, &images, &calib)?;
                // A line a frame in `oxts/SSSS.txt`; the calibration holds `Tr_imu_velo`.
                let oxts = root.join("oxts").join(format!("{name}.txt"));
                if oxts.is_file() {
                    for f in &mut frames {
                        f.oxts = f.name.parse::<usize>().ok().map(|line| OxtsRef {
                            file: oxts.clone(),
                            line,
                            imu_to_velo: calib[0].clone(),
                        });
                    }
                }
                Ok(Drive {
                    frames,
                    name,
                    layout: Layout::Tracking,
                })
            })
            .collect(),
    )
}

/// The object layout: one drive of its frames.
fn object_drive(dir: &Path) -> Option<Result<Vec<Drive>>> {
    let root = kitti_root(dir).ok()?;
    let frames = kitti_frame_ids(&root).and_then(|ids| {
        ids.into_iter()
            .map(|id| Ok(super::KittiPaths::new(&root, &id)?.files(&id)))
            .collect::<Result<_>>()
    });
    Some(frames.map(|frames| {
        vec![Drive {
            name: name_of(dir),
            layout: Layout::Object,
            frames,
        }]
    }))
}

/// Frame `name` of the drives: `DRIVE/FRAME`, or `FRAME` alone when one drive holds it.
pub fn find_frame<'a>(drives: &'a [Drive], name: &str) -> Result<(&'a Drive, &'a FrameFiles)> {
    let (drive, frame) = match name.split_once('/') {
        Some((d, f)) => (Some(d), f),
        None => (None, name),
    };
    let hits: Vec<(&Drive, &FrameFiles)> = drives
        .iter()
        .filter(|d| drive.is_none_or(|want| d.name == want))
        .flat_map(|d| d.frames.iter().map(move |f| (d, f)))
        .filter(|(_, f)| f.name == frame)
        .collect();
    match hits.as_slice() {
        [one] => Ok(*one),
        [] => Err(Error::invalid(
            "frame",
            format!("no frame {name:?} in the input"),
        )),
        _ => Err(Error::invalid(
            "frame",
            format!(
                "frame {frame:?} is in {} drives: name it DRIVE/{frame} ({})",
                hits.len(),
                hits.iter()
                    .map(|(d, _)| d.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )),
    }
}
