//! OXTS (GPS/IMU) poses where a recording has them: a KITTI raw drive's
//! `oxts/data/NNNNNNNNNN.txt` (one record a frame), a tracking sequence's `oxts/SSSS.txt` (a
//! line a frame), with the IMU's place on the car (`calib_imu_to_velo.txt`, or the tracking
//! calibration's `Tr_imu_velo`). The pose follows the KITTI devkit (`convertOxtsToPose`): a
//! Mercator projection scaled at the first frame's latitude, then roll, pitch and yaw.

use crate::error::{Error, Result};
use crate::track::ego::Pose2;
use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};
use std::path::{Path, PathBuf};

/// Where a frame's OXTS record is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OxtsRef {
    /// The record's file ...
    pub file: PathBuf,
    /// ... and its line there (0 for a raw drive's one-record files).
    pub line: usize,
    /// The calibration holding the IMU-to-Velodyne transform.
    pub imu_to_velo: PathBuf,
}

/// The part of an OXTS record a pose needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OxtsRecord {
    /// Latitude and longitude, degrees.
    pub lat: f64,
    pub lon: f64,
    /// Altitude, m.
    pub alt: f64,
    /// Roll, pitch and heading (yaw: 0 is east, counter-clockwise positive), rad.
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

/// Most bytes of an OXTS file (a raw record is ~300 bytes; a tracking sequence's file a line a
/// frame, ~1,100 frames at most).
pub const MAX_OXTS_FILE_BYTES: u64 = 4 << 20;

/// The Earth's radius the devkit's projection uses, m.
const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// One record from its text line (KITTI's 30 numbers; the first six are read). `what` names
/// the file in errors.
pub fn parse_record(line: &str, what: &str) -> Result<OxtsRecord> {
    let v: Vec<f64> = line
        .split_whitespace()
        .take(6)
        .map(|t| t.parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<_>>()
        .ok_or_else(|| Error::invalid("oxts", format!("{what}: a field is not a finite number")))?;
    let [lat, lon, alt, roll, pitch, yaw] = v[..] else {
        return Err(Error::invalid(
            "oxts",
            format!(
                "{what}: expected at least 6 numbers (lat lon alt roll pitch yaw), got {}",
                v.len()
            ),
        ));
    };
    if lat.abs() >= 90.0 || lon.abs() > 180.0 {
        return Err(Error::invalid(
            "oxts",
            format!("{what}: latitude {lat} / longitude {lon} out of range"),
        ));
    }
    Ok(OxtsRecord {
        lat,
        lon,
        alt,
        roll,
        pitch,
        yaw,
    })
}

/// A text file, bounded at `max` bytes, refused unless UTF-8.
fn read_text(path: &Path, max: u64) -> Result<String> {
    String::from_utf8(super::read_bounded(path, max, "oxts")?)
        .map_err(|_| Error::invalid("oxts", format!("{} is not UTF-8 text", path.display())))
}

/// The records of `refs`, in order; a file that holds several (a tracking sequence's, a line a
/// frame) is read once.
pub fn read_records(refs: &[&OxtsRef]) -> Result<Vec<OxtsRecord>> {
    let mut open: Option<(&Path, Vec<String>)> = None;
    refs.iter()
        .map(|r| {
            if open.as_ref().is_none_or(|(p, _)| *p != r.file.as_path()) {
                let text = read_text(&r.file, MAX_OXTS_FILE_BYTES)?;
                open = Some((&r.file, text.lines().map(str::to_owned).collect()));
            }
            let lines = open.as_ref().map_or(&[][..], |(_, l)| l.as_slice());
            let what = format!("{} line {}", r.file.display(), r.line + 1);
            let line = lines.get(r.line).ok_or_else(|| {
                Error::invalid("oxts", format!("{what}: the file has no such line"))
            })?;
            parse_record(line, &what)
        })
        .collect()
}

/// The IMU-to-Velodyne transform of the calibration file at `path` (`parse_imu_to_velo`).
pub fn read_imu_to_velo(path: &Path) -> Result<Matrix4<f64>> {
    let text = read_text(path, super::MAX_CALIB_FILE_BYTES)?;
    parse_imu_to_velo(&text, &path.display().to_string())
}

/// The numbers after `key` (whole: `R0_rect` is no `R`), with or without a colon.
fn numbers(text: &str, key: &str) -> Option<Vec<f64>> {
    let rest = text
        .lines()
        .find_map(|l| super::calib::split_key(l).filter(|(k, _)| *k == key))?
        .1;
    rest.split_whitespace().map(|t| t.parse().ok()).collect()
}

/// The IMU-to-Velodyne transform (`p_velo = T p_imu`): a raw `calib_imu_to_velo.txt` (`R:` 9
/// numbers, `T:` 3) or a tracking calibration's `Tr_imu_velo` (12, row-major 3 x 4). Its
/// rotation must be one (`R^T R = I` and `det R = 1` within `RIGID_TOLERANCE`): a zero, scaled
/// or mirrored one would move every pose.
pub fn parse_imu_to_velo(text: &str, what: &str) -> Result<Matrix4<f64>> {
    let bad = |m: &str| Error::invalid("oxts", format!("{what}: {m}"));
    let mut t = Matrix4::identity();
    if let Some(v) = numbers(text, "Tr_imu_velo") {
        if v.len() != 12 {
            return Err(bad("Tr_imu_velo needs 12 numbers"));
        }
        for (k, x) in v.iter().enumerate() {
            t[(k / 4, k % 4)] = *x;
        }
    } else {
        let (r, tr) = numbers(text, "R")
            .zip(numbers(text, "T"))
            .ok_or_else(|| bad("neither Tr_imu_velo nor R and T"))?;
        if r.len() != 9 || tr.len() != 3 {
            return Err(bad("R needs 9 numbers and T 3"));
        }
        for k in 0..9 {
            t[(k / 3, k % 3)] = r[k];
        }
        for k in 0..3 {
            t[(k, 3)] = tr[k];
        }
    }
    if !t.iter().all(|x| x.is_finite()) {
        return Err(bad("a number is not finite"));
    }
    let rot: Matrix3<f64> = t.fixed_view::<3, 3>(0, 0).into_owned();
    let off = (rot.transpose() * rot - Matrix3::identity()).abs().max();
    let det = rot.determinant();
    if off > RIGID_TOLERANCE || (det - 1.0).abs() > RIGID_TOLERANCE {
        return Err(bad(&format!(
            "the rotation is not one (R^T R off the identity by {off:.3}, det {det:.3})"
        )));
    }
    Ok(t)
}

/// How far a calibration's rotation may be from orthonormal (KITTI writes 6-7 digits).
const RIGID_TOLERANCE: f64 = 1e-3;

/// The inverse of a rigid transform: `[R^T | -R^T t]`.
fn rigid_inverse(m: &Matrix4<f64>) -> Matrix4<f64> {
    let rt: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).transpose();
    let t: Vector3<f64> = m.fixed_view::<3, 1>(0, 3).into_owned();
    let mut inv = Matrix4::identity();
    inv.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
    inv.fixed_view_mut::<3, 1>(0, 3).copy_from(&(-(rt * t)));
    inv
}

/// The IMU's pose in the Mercator world of scale `scale` (the devkit's `convertOxtsToPose`).
fn imu_pose(r: &OxtsRecord, scale: f64) -> Matrix4<f64> {
    let x = scale * r.lon.to_radians() * EARTH_RADIUS_M;
    let y = scale * EARTH_RADIUS_M * ((90.0 + r.lat) * std::f64::consts::PI / 360.0).tan().ln();
    let rot: Matrix3<f64> = (Rotation3::from_axis_angle(&Vector3::z_axis(), r.yaw)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), r.pitch)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), r.roll))
    .into_inner();
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&rot);
    m.fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&Vector3::new(x, y, r.alt));
    m
}

/// Each frame's Velodyne pose in the first frame's Velodyne axes, the planar part (x, y, yaw
/// about z), as the scan odometry gives it (`track::ego`).
pub fn velo_poses(records: &[OxtsRecord], imu_to_velo: &Matrix4<f64>) -> Vec<Pose2> {
    let Some(first) = records.first() else {
        return Vec::new();
    };
    let scale = first.lat.to_radians().cos();
    let velo_to_imu = rigid_inverse(imu_to_velo);
    let first_inv = rigid_inverse(&imu_pose(first, scale));
    records
        .iter()
        .map(|r| {
            let m = imu_to_velo * first_inv * imu_pose(r, scale) * velo_to_imu;
            Pose2 {
                x: m[(0, 3)],
                y: m[(1, 3)],
                yaw: m[(1, 0)].atan2(m[(0, 0)]),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    /// A record `north_m` north and `east_m` east of (49 N, 8.4 E), heading `yaw`.
    fn at(north_m: f64, east_m: f64, yaw: f64) -> OxtsRecord {
        let lat0: f64 = 49.0;
        OxtsRecord {
            lat: lat0 + (north_m / EARTH_RADIUS_M).to_degrees(),
            lon: 8.4 + (east_m / (EARTH_RADIUS_M * lat0.to_radians().cos())).to_degrees(),
            alt: 110.0,
            roll: 0.0,
            pitch: 0.0,
            yaw,
        }
    }

    #[test]
    fn driving_north_is_forward_in_the_first_frames_axes() {
        // Heading north (yaw pi/2: the IMU's x points north), 10 m north then 10 m more with
        // a 0.1 rad turn left.
        let recs = [
            at(0.0, 0.0, FRAC_PI_2),
            at(10.0, 0.0, FRAC_PI_2),
            at(20.0, 0.0, FRAC_PI_2 + 0.1),
        ];
        let p = velo_poses(&recs, &Matrix4::identity());
        assert_eq!(p[0], Pose2::default());
        assert!(
            (p[1].x - 10.0).abs() < 0.01 && p[1].y.abs() < 0.01,
            "{:?}",
            p[1]
        );
        assert!(
            (p[2].x - 20.0).abs() < 0.02 && (p[2].yaw - 0.1).abs() < 1e-9,
            "{:?}",
            p[2]
        );
        // 5 m east while heading north is 5 m to the right: Velodyne y is left.
        let p = velo_poses(
            &[at(0.0, 0.0, FRAC_PI_2), at(0.0, 5.0, FRAC_PI_2)],
            &Matrix4::identity(),
        );
        assert!(
            (p[1].y + 5.0).abs() < 0.01 && p[1].x.abs() < 0.01,
            "{:?}",
            p[1]
        );
    }

    #[test]
    fn the_lever_arm_moves_the_velodyne_on_a_turn() {
        // The Velodyne 1 m ahead of the IMU (p_velo = p_imu - (1, 0, 0)); the car turns by
        // 0.5 rad on the spot: the Velodyne swings from (1, 0) to (cos 0.5, sin 0.5) about the
        // IMU, which in its first axes is (cos 0.5 - 1, sin 0.5).
        let mut t = Matrix4::identity();
        t[(0, 3)] = -1.0;
        let p = velo_poses(&[at(0.0, 0.0, 0.3), at(0.0, 0.0, 0.8)], &t);
        let (s, c) = 0.5f64.sin_cos();
        assert!((p[1].x - (c - 1.0)).abs() < 1e-6, "{:?}", p[1]);
        assert!((p[1].y - s).abs() < 1e-6, "{:?}", p[1]);
        assert!((p[1].yaw - 0.5).abs() < 1e-9);
    }

    #[test]
    fn calibrations_and_records_parse_or_name_what_is_wrong() {
        let raw = "calib_time: 25-May-2012 12:47:10\nR: 1 0 0 0 1 0 0 0 1\nT: -0.8 0.3 -0.9\n";
        let t = parse_imu_to_velo(raw, "raw").unwrap();
        assert_eq!((t[(0, 3)], t[(1, 3)], t[(2, 3)]), (-0.8, 0.3, -0.9));
        let trk = "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr_imu_velo: 1 0 0 -0.8 0 1 0 0.3 0 0 1 -0.9\n";
        assert_eq!(parse_imu_to_velo(trk, "trk").unwrap(), t);
        for bad in ["R: 1 0 0\nT: 0 0 0\n", "P0: 1\n", "Tr_imu_velo: 1 2 3\n"] {
            let e = parse_imu_to_velo(bad, "f").unwrap_err().to_string();
            assert!(e.contains("f:"), "{e}");
        }
        // A key is matched whole: a tracking file's `R0_rect` is no `R`.
        let r0 = "R0_rect: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n";
        let e = parse_imu_to_velo(r0, "f").unwrap_err().to_string();
        assert!(e.contains("neither"), "{e}");
        let line = "49.011 8.422 112.9 0.02 -0.01 1.57 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24";
        let r = parse_record(line, "x").unwrap();
        assert_eq!((r.lat, r.yaw), (49.011, 1.57));
        for bad in [
            "49 8 112",
            "49 8 112 0 0 nan",
            "95 8 112 0 0 0",
            "a b c d e f",
        ] {
            assert!(parse_record(bad, "x").is_err(), "{bad}");
        }
    }

    #[test]
    fn a_rotation_that_is_none_is_refused() {
        // Zero, scaled and mirrored: each would move every pose silently.
        for r in [
            "0 0 0 0 0 0 0 0 0",
            "2 0 0 0 2 0 0 0 2",
            "1 0 0 0 1 0 0 0 -1",
        ] {
            let text = format!("R: {r}\nT: 0.1 0.2 0.3\n");
            let e = parse_imu_to_velo(&text, "calib_imu_to_velo.txt").unwrap_err();
            let e = e.to_string();
            assert!(
                e.contains("calib_imu_to_velo.txt") && e.contains("rotation"),
                "{e}"
            );
        }
        // A rotation of 30 deg about z, written to KITTI's 6 digits, is one.
        let (c, s) = (0.866025, 0.5);
        let text = format!("R: {c} {} 0 {s} {c} 0 0 0 1\nT: 1 2 3\n", -s);
        parse_imu_to_velo(&text, "f").unwrap();
    }

    #[test]
    fn the_shared_drives_calibration_is_rigid_and_inverts_exactly() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../shared/data/kitti-raw/2011_09_26/calib_imu_to_velo.txt");
        let Ok(text) = std::fs::read_to_string(&path) else {
            assert!(
                std::env::var_os("CI").is_none(),
                "{} missing",
                path.display()
            );
            eprintln!("skipped: {} missing", path.display());
            return;
        };
        let t = parse_imu_to_velo(&text, "calib_imu_to_velo.txt").unwrap();
        let round = t * rigid_inverse(&t) - Matrix4::identity();
        assert!(round.abs().max() < 1e-5, "{round}");
    }
}
