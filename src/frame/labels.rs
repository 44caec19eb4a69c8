use crate::api::Box2;
use crate::error::{Error, Result};

/// One line of a KITTI `label_2` file (camera frame, metres), optionally with a score (16th field).
#[derive(Debug, Clone, PartialEq)]
pub struct LabelObject {
    pub kind: String,
    pub truncated: f32,
    pub occluded: i32,
    pub alpha: f32,
    pub bbox: Box2,
    /// height, width, length.
    pub dimensions: [f32; 3],
    /// Bottom centre in the rectified camera frame.
    pub location: [f32; 3],
    pub rotation_y: f32,
    pub score: Option<f32>,
}

impl LabelObject {
    /// Centre of the 3D box in the camera frame (KITTI's y points down: the centre is above
    /// the bottom by half the height).
    pub fn center_cam(&self) -> [f32; 3] {
        let [x, y, z] = self.location;
        [x, y - self.dimensions[0] / 2.0, z]
    }

    /// Is the camera-frame point inside the 3D box (with `margin` metres of slack)?
    pub fn contains_cam(&self, p: [f32; 3], margin: f32) -> bool {
        let [h, w, l] = self.dimensions;
        let [x, y, z] = self.location;
        let (dx, dz) = (p[0] - x, p[2] - z);
        let (s, c) = self.rotation_y.sin_cos();
        // Object frame: length along the box's x axis after rotation by ry about the camera's y.
        let lx = c * dx - s * dz;
        let lz = s * dx + c * dz;
        lx.abs() <= l / 2.0 + margin
            && lz.abs() <= w / 2.0 + margin
            && p[1] <= y + margin
            && p[1] >= y - h - margin
    }

    /// The KITTI text line (15 fields, 16 with a score).
    pub fn to_line(&self) -> String {
        let b = self.bbox;
        let d = self.dimensions;
        let l = self.location;
        let mut s = format!(
            "{} {:.2} {} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2}",
            self.kind,
            self.truncated,
            self.occluded,
            self.alpha,
            b.x1,
            b.y1,
            b.x2,
            b.y2,
            d[0],
            d[1],
            d[2],
            l[0],
            l[1],
            l[2],
            self.rotation_y
        );
        if let Some(sc) = self.score {
            s.push_str(&format!(" {sc:.4}"));
        }
        s
    }
}

/// Parses a `label_2` file: 15 whitespace-separated fields a line (16 with a detection score).
pub fn parse_labels(text: &str) -> Result<Vec<LabelObject>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.is_empty() {
            continue;
        }
        if f.len() != 15 && f.len() != 16 {
            return Err(Error::invalid(
                "label",
                format!(
                    "line {}: expected 15 or 16 fields, found {}",
                    i + 1,
                    f.len()
                ),
            ));
        }
        let num = |k: usize| -> Result<f32> {
            f[k].parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    Error::invalid(
                        "label",
                        format!(
                            "line {}: field {} ({:?}) is not a finite number",
                            i + 1,
                            k + 1,
                            f[k]
                        ),
                    )
                })
        };
        out.push(LabelObject {
            kind: f[0].to_string(),
            truncated: num(1)?,
            occluded: num(2)? as i32,
            alpha: num(3)?,
            bbox: Box2::new(num(4)?, num(5)?, num(6)?, num(7)?),
            dimensions: [num(8)?, num(9)?, num(10)?],
            location: [num(11)?, num(12)?, num(13)?],
            rotation_y: num(14)?,
            score: if f.len() == 16 { Some(num(15)?) } else { None },
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_kitti_lines() {
        let t = "Car 0.00 0 -1.57 599.41 156.40 629.75 189.25 2.85 2.63 12.34 0.47 1.49 69.44 -1.56\nDontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10\n";
        let l = parse_labels(t).unwrap();
        assert_eq!(l.len(), 2);
        assert_eq!(l[0].kind, "Car");
        assert_eq!(l[0].bbox, Box2::new(599.41, 156.40, 629.75, 189.25));
        assert_eq!(l[0].location, [0.47, 1.49, 69.44]);
        assert!(l[0].contains_cam([0.47, 0.5, 69.44], 0.0));
        assert!(!l[0].contains_cam([0.47, -2.0, 69.44], 0.0));
        assert_eq!(parse_labels(&l[0].to_line()).unwrap()[0].kind, "Car");
        assert!(parse_labels("Car 1 2 3")
            .unwrap_err()
            .to_string()
            .contains("expected 15"));
        let bad = t.replace("599.41", "x");
        assert!(parse_labels(&bad)
            .unwrap_err()
            .to_string()
            .contains("field 5"));
    }
}
