//! The KITTI tracking benchmark's files: detections as AB3DMOT distributes them
//! (`frame, type, x1, y1, x2, y2, score, h, w, l, x, y, z, rotation_y, alpha`, type 1
//! Pedestrian, 2 Car, 3 Cyclist), labels and results (`frame track_id type truncated occluded
//! alpha x1 y1 x2 y2 h w l x y z rotation_y [score]`), and the sequence map.

use super::geometry::{wrap, Box3};
use super::tracker::{Detection, Tracked};
use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::path::Path;

/// The classes the benchmark scores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
pub enum TrackClass {
    Car,
    Pedestrian,
    Cyclist,
}

impl TrackClass {
    pub const ALL: [TrackClass; 3] = [TrackClass::Car, TrackClass::Pedestrian, TrackClass::Cyclist];

    pub fn name(self) -> &'static str {
        match self {
            TrackClass::Car => "Car",
            TrackClass::Pedestrian => "Pedestrian",
            TrackClass::Cyclist => "Cyclist",
        }
    }
}

/// One line of a label or result file.
#[derive(Clone, Debug, PartialEq)]
pub struct Labelled {
    pub frame: u32,
    pub id: i64,
    /// As written (`Car`, `Van`, `DontCare`, ...).
    pub kind: String,
    pub truncated: i32,
    pub occluded: i32,
    pub alpha: f64,
    pub box2: [f64; 4],
    pub box3: Box3,
    /// Results carry an 18th field; labels none.
    pub score: Option<f64>,
}

fn num<T: std::str::FromStr>(field: &str, what: &str, at: &str) -> Result<T> {
    field
        .trim()
        .parse::<T>()
        .map_err(|_| Error::invalid(at, format!("{what} {field:?} is not a number")))
}

/// A finite number (a NaN or infinite box would poison a track).
fn real(field: &str, what: &str, at: &str) -> Result<f64> {
    let v: f64 = num(field, what, at)?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::invalid(
            at,
            format!("{what} {field:?} is not finite"),
        ))
    }
}

/// Parses a label or result file (`name` names it in errors).
pub fn parse_labels(text: &str, name: &str) -> Result<Vec<Labelled>> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.is_empty() {
            continue;
        }
        let at = format!("{name}:{}", n + 1);
        if f.len() != 17 && f.len() != 18 {
            return Err(Error::invalid(
                &at,
                format!("{} fields, not 17 or 18", f.len()),
            ));
        }
        let x = |i: usize, what: &str| real(f[i], what, &at);
        out.push(Labelled {
            frame: num(f[0], "frame", &at)?,
            id: num::<f64>(f[1], "track_id", &at)? as i64,
            kind: f[2].to_string(),
            truncated: num::<f64>(f[3], "truncated", &at)? as i32,
            occluded: num::<f64>(f[4], "occluded", &at)? as i32,
            alpha: x(5, "alpha")?,
            box2: [x(6, "x1")?, x(7, "y1")?, x(8, "x2")?, x(9, "y2")?],
            box3: Box3 {
                h: x(10, "h")?,
                w: x(11, "w")?,
                l: x(12, "l")?,
                x: x(13, "x")?,
                y: x(14, "y")?,
                z: x(15, "z")?,
                ry: x(16, "rotation_y")?,
            },
            score: if f.len() == 18 {
                Some(x(17, "score")?)
            } else {
                None
            },
        });
    }
    Ok(out)
}

/// Parses a detection file of one class: detections by frame.
pub fn parse_detections(text: &str, name: &str) -> Result<BTreeMap<u32, Vec<Detection>>> {
    let mut out: BTreeMap<u32, Vec<Detection>> = BTreeMap::new();
    for (n, line) in text.lines().enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        if line.trim().is_empty() {
            continue;
        }
        let at = format!("{name}:{}", n + 1);
        if f.len() != 15 {
            return Err(Error::invalid(&at, format!("{} fields, not 15", f.len())));
        }
        let x = |i: usize, what: &str| real(f[i], what, &at);
        let d = Detection {
            box2: [x(2, "x1")?, x(3, "y1")?, x(4, "x2")?, x(5, "y2")?],
            score: x(6, "score")?,
            box3: Box3 {
                h: x(7, "h")?,
                w: x(8, "w")?,
                l: x(9, "l")?,
                x: x(10, "x")?,
                y: x(11, "y")?,
                z: x(12, "z")?,
                ry: wrap(x(13, "rotation_y")?),
            },
        };
        out.entry(num(f[0], "frame", &at)?).or_default().push(d);
    }
    Ok(out)
}

/// The sequence map: (sequence, frame count) a line, as `SSSS empty 000000 COUNT`.
pub fn parse_seqmap(text: &str, name: &str) -> Result<Vec<(String, u32)>> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(n, l)| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let at = format!("{name}:{}", n + 1);
            if f.len() != 4 {
                return Err(Error::invalid(&at, "not `SEQ empty FIRST COUNT`"));
            }
            Ok((f[0].to_string(), num(f[3], "frame count", &at)?))
        })
        .collect()
}

/// One result line: the 17 KITTI fields and the score (truncation and occlusion written 0).
pub fn result_line(frame: u32, class: TrackClass, t: &Tracked) -> String {
    let b = &t.box3;
    let alpha = wrap(b.ry - b.x.atan2(b.z));
    format!(
        "{frame} {} {} 0 0 {alpha:.6} {:.4} {:.4} {:.4} {:.4} {:.4} {:.4} {:.4} {:.4} {:.4} {:.4} {:.6} {:.6}",
        t.id,
        class.name(),
        t.box2[0],
        t.box2[1],
        t.box2[2],
        t.box2[3],
        b.h,
        b.w,
        b.l,
        b.x,
        b.y,
        b.z,
        b.ry,
        t.score
    )
}

pub fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path.display().to_string(), e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_benchmarks_lines_parse_and_a_result_reads_back() {
        let d = parse_detections(
            "0,2,786.7492,180.1760,1241.0000,374.0000,12.2286,1.5206,1.6824,4.4501,2.9312,1.6089,6.4281,-3.90,-2.0107\n",
            "d",
        )
        .unwrap();
        let det = &d[&0][0];
        assert!((det.box3.ry - (-3.90 + 2.0 * std::f64::consts::PI)).abs() < 1e-9);
        assert_eq!(det.score, 12.2286);
        let t = Tracked {
            id: 7,
            box3: det.box3,
            box2: det.box2,
            score: det.score,
            velocity: [0.0; 3],
            missed: 0,
            detection: Some(0),
        };
        let back = parse_labels(&result_line(3, TrackClass::Car, &t), "r").unwrap();
        assert_eq!(
            (back[0].frame, back[0].id, back[0].kind.as_str()),
            (3, 7, "Car")
        );
        assert_eq!(back[0].score, Some(12.2286));
        assert!((back[0].box3.z - 6.4281).abs() < 1e-9);
        let e = parse_labels("0 1 Car 0 0\n", "x.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.txt:1"), "{e}");
        assert_eq!(
            parse_seqmap("0001 empty 000000 000447\n", "m").unwrap(),
            [("0001".to_string(), 447)]
        );
    }
}
