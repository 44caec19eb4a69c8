use crate::error::{Error, Result};
use nalgebra::{Matrix3, Matrix3x4, Matrix4, Vector3};

/// The camera calibration of one frame: what is needed to project Velodyne points into the left
/// colour camera (`image_2`) and to express them in KITTI's rectified camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Calib {
    /// Projection of the rectified left colour camera.
    pub p2: Matrix3x4<f64>,
    /// Rectifying rotation.
    pub r0_rect: Matrix3<f64>,
    /// Rigid transform Velodyne -> (unrectified) camera 0.
    pub tr_velo_to_cam: Matrix3x4<f64>,
    /// `P2 · R0_rect · Tr_velo_to_cam`: Velodyne point (homogeneous) -> image (homogeneous).
    pub velo_to_image: Matrix3x4<f64>,
    /// `R0_rect · Tr_velo_to_cam` as a 4x4: Velodyne -> rectified camera frame.
    pub velo_to_rect: Matrix4<f64>,
}

/// Accepted spellings: KITTI object (`R0_rect`, `Tr_velo_to_cam`) and KITTI tracking / raw
/// (`R_rect`, `Tr_velo_cam`).
const KEYS: [(&str, &[&str], usize); 3] = [
    ("P2", &["P2"], 12),
    ("R0_rect", &["R0_rect", "R_rect", "R_rect_00"], 9),
    ("Tr_velo_to_cam", &["Tr_velo_to_cam", "Tr_velo_cam"], 12),
];

impl Calib {
    /// Parses KITTI calib text: one `KEY: n n n ...` line per matrix, row-major.
    pub fn parse(text: &str) -> Result<Calib> {
        let mut found: [Option<Vec<f64>>; 3] = [None, None, None];
        for (lineno, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            let Some((key, rest)) = line.split_once(':') else {
                continue;
            };
            let key = key.trim();
            let Some(slot) = KEYS.iter().position(|(_, names, _)| names.contains(&key)) else {
                continue;
            };
            let (canon, _, n) = KEYS[slot];
            let mut values = Vec::with_capacity(n);
            for tok in rest.split_whitespace() {
                let v: f64 = tok.parse().map_err(|_| {
                    Error::invalid(
                        format!("calib.{canon}"),
                        format!("line {}: {tok:?} is not a number", lineno + 1),
                    )
                })?;
                if !v.is_finite() {
                    return Err(Error::invalid(
                        format!("calib.{canon}"),
                        format!("line {}: non-finite value {tok}", lineno + 1),
                    ));
                }
                values.push(v);
            }
            if values.len() != n {
                return Err(Error::invalid(
                    format!("calib.{canon}"),
                    format!("expected {n} numbers, found {}", values.len()),
                ));
            }
            found[slot] = Some(values);
        }
        let mut take = |i: usize| {
            found[i].take().ok_or_else(|| {
                Error::invalid(
                    format!("calib.{}", KEYS[i].0),
                    format!(
                        "missing key {} (need P2, R0_rect, Tr_velo_to_cam)",
                        KEYS[i].0
                    ),
                )
            })
        };
        let p2 = take(0)?;
        let r0 = take(1)?;
        let tr = take(2)?;
        Calib::from_matrices(
            Matrix3x4::from_row_slice(&p2),
            Matrix3::from_row_slice(&r0),
            Matrix3x4::from_row_slice(&tr),
        )
    }

    /// Builds from matrices (the JSON API sends them directly); checks that none is singular.
    pub fn from_matrices(
        p2: Matrix3x4<f64>,
        r0_rect: Matrix3<f64>,
        tr_velo_to_cam: Matrix3x4<f64>,
    ) -> Result<Calib> {
        let finite = |m: &[f64]| m.iter().all(|v| v.is_finite());
        for (name, ok) in [
            ("P2", finite(p2.as_slice())),
            ("R0_rect", finite(r0_rect.as_slice())),
            ("Tr_velo_to_cam", finite(tr_velo_to_cam.as_slice())),
        ] {
            if !ok {
                return Err(Error::invalid(format!("calib.{name}"), "non-finite value"));
            }
        }
        // A projection whose left 3x3 is singular maps the scene to a line; a rotation whose
        // determinant is far from +-1 is not a rotation. Both would give garbage boxes silently.
        let p2_left: Matrix3<f64> = p2.fixed_view::<3, 3>(0, 0).into_owned();
        if p2_left.determinant().abs() < 1e-9 {
            return Err(Error::invalid("calib.P2", "singular projection matrix"));
        }
        if (r0_rect.determinant().abs() - 1.0).abs() > 0.05 {
            return Err(Error::invalid(
                "calib.R0_rect",
                format!("not a rotation (determinant {:.4})", r0_rect.determinant()),
            ));
        }
        let tr_rot: Matrix3<f64> = tr_velo_to_cam.fixed_view::<3, 3>(0, 0).into_owned();
        if (tr_rot.determinant().abs() - 1.0).abs() > 0.05 {
            return Err(Error::invalid(
                "calib.Tr_velo_to_cam",
                format!(
                    "rotation part is not a rotation (determinant {:.4})",
                    tr_rot.determinant()
                ),
            ));
        }
        let mut r0_4 = Matrix4::identity();
        r0_4.fixed_view_mut::<3, 3>(0, 0).copy_from(&r0_rect);
        let mut tr_4 = Matrix4::identity();
        tr_4.fixed_view_mut::<3, 4>(0, 0).copy_from(&tr_velo_to_cam);
        let velo_to_rect = r0_4 * tr_4;
        let velo_to_image = p2 * velo_to_rect;
        Ok(Calib {
            p2,
            r0_rect,
            tr_velo_to_cam,
            velo_to_image,
            velo_to_rect,
        })
    }

    /// The principal point must lie inside the image, or the calibration is for another camera.
    pub fn check_image_size(&self, width: u32, height: u32) -> Result<()> {
        let (cx, cy) = (self.p2[(0, 2)], self.p2[(1, 2)]);
        if !(cx > 0.0 && cx < width as f64 && cy > 0.0 && cy < height as f64) {
            return Err(Error::mismatch(
                "calib.P2",
                format!(
                    "principal point ({cx:.1}, {cy:.1}) lies outside the {width}x{height} image: calibration and image do not match"
                ),
            ));
        }
        Ok(())
    }

    /// The projection as f32 rows, for the per-point hot loop.
    pub fn image_rows(&self) -> [[f32; 4]; 3] {
        let m = &self.velo_to_image;
        std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)] as f32))
    }

    /// Velodyne -> rectified camera frame.
    pub fn velo_to_cam(&self, p: [f32; 3]) -> [f32; 3] {
        let v =
            self.velo_to_rect * nalgebra::Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
        [v.x as f32, v.y as f32, v.z as f32]
    }

    /// Rectified camera frame -> Velodyne.
    pub fn cam_to_velo(&self, p: [f32; 3]) -> [f32; 3] {
        let inv = self
            .velo_to_rect
            .try_inverse()
            .unwrap_or_else(Matrix4::identity);
        let v = inv * nalgebra::Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
        [v.x as f32, v.y as f32, v.z as f32]
    }

    /// A direction in the Velodyne frame expressed in the camera frame (rotation only).
    pub fn velo_dir_to_cam(&self, d: [f32; 3]) -> [f32; 3] {
        let r: Matrix3<f64> = self.velo_to_rect.fixed_view::<3, 3>(0, 0).into_owned();
        let v = r * Vector3::new(d[0] as f64, d[1] as f64, d[2] as f64);
        [v.x as f32, v.y as f32, v.z as f32]
    }

    /// KITTI calib text with the three matrices (the other keys are not needed here).
    pub fn to_kitti_text(&self) -> String {
        let row = |m: &[f64]| {
            m.iter()
                .map(|v| format!("{v:.12e}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let p2: Vec<f64> = (0..3)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .map(|(r, c)| self.p2[(r, c)])
            .collect();
        let r0: Vec<f64> = (0..3)
            .flat_map(|r| (0..3).map(move |c| (r, c)))
            .map(|(r, c)| self.r0_rect[(r, c)])
            .collect();
        let tr: Vec<f64> = (0..3)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .map(|(r, c)| self.tr_velo_to_cam[(r, c)])
            .collect();
        format!(
            "P2: {}\nR0_rect: {}\nTr_velo_to_cam: {}\n",
            row(&p2),
            row(&r0),
            row(&tr)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) const KITTI_000008: &str = "P0: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 0.000000000000e+00 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P2: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 4.485728000000e+01 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 2.163791000000e-01 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 2.745884000000e-03
R0_rect: 9.999239000000e-01 9.837760000000e-03 -7.445048000000e-03 -9.869795000000e-03 9.999421000000e-01 -4.278459000000e-03 7.402527000000e-03 4.351614000000e-03 9.999631000000e-01
Tr_velo_to_cam: 7.533745000000e-03 -9.999714000000e-01 -6.166020000000e-04 -4.069766000000e-03 1.480249000000e-02 7.280733000000e-04 -9.998902000000e-01 -7.631618000000e-02 9.998621000000e-01 7.523790000000e-03 1.480755000000e-02 -2.717806000000e-01
Tr_imu_to_velo: 9.999976000000e-01 7.553071000000e-04 -2.035826000000e-03 -8.086759000000e-01 -7.854027000000e-04 9.998898000000e-01 -1.482298000000e-02 3.195559000000e-01 2.024406000000e-03 1.482454000000e-02 9.998881000000e-01 -7.997231000000e-01
";

    #[test]
    fn parses_and_projects() {
        let c = Calib::parse(KITTI_000008).unwrap();
        // A point 10 m straight ahead of the Velodyne projects near the principal point, a bit
        // below it (the camera sits lower and ahead of the LiDAR).
        let m = c.image_rows();
        let p = [10.0f32, 0.0, 0.0, 1.0];
        let h: Vec<f32> = m
            .iter()
            .map(|r| r.iter().zip(p).map(|(a, b)| a * b).sum())
            .collect();
        let (u, v) = (h[0] / h[2], h[1] / h[2]);
        assert!(
            (u - 609.6).abs() < 15.0 && (v - 172.9).abs() < 30.0,
            "{u} {v}"
        );
        // Camera frame: forward is +z.
        let cam = c.velo_to_cam([10.0, 0.0, 0.0]);
        assert!((cam[2] - 9.73).abs() < 0.1, "{cam:?}");
        let back = c.cam_to_velo(cam);
        assert!((back[0] - 10.0).abs() < 1e-4 && back[1].abs() < 1e-4);
        // Text round trip.
        let again = Calib::parse(&c.to_kitti_text()).unwrap();
        assert!((again.velo_to_image - c.velo_to_image).abs().max() < 1e-9);
        assert!(c.check_image_size(1242, 375).is_ok());
        let e = c.check_image_size(320, 240).unwrap_err();
        assert!(e.to_string().contains("principal point"), "{e}");
    }

    #[test]
    fn errors_name_the_key() {
        let no_p2: String = KITTI_000008
            .lines()
            .filter(|l| !l.starts_with("P2"))
            .collect::<Vec<_>>()
            .join("\n");
        assert_eq!(
            Calib::parse(&no_p2).unwrap_err().to_string(),
            "calib.P2: missing key P2 (need P2, R0_rect, Tr_velo_to_cam)"
        );
        let bad = KITTI_000008.replace("R0_rect: 9.999239000000e-01", "R0_rect: abc");
        let e = Calib::parse(&bad).unwrap_err().to_string();
        assert!(
            e.starts_with("calib.R0_rect: line 3: \"abc\" is not a number"),
            "{e}"
        );
        let short = KITTI_000008.replace("Tr_velo_to_cam: 7.533745000000e-03 ", "Tr_velo_to_cam: ");
        let e = Calib::parse(&short).unwrap_err().to_string();
        assert_eq!(e, "calib.Tr_velo_to_cam: expected 12 numbers, found 11");
        let zero = KITTI_000008.replace(
            "P2: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 4.485728000000e+01 0.000000000000e+00 7.215377000000e+02",
            "P2: 0 0 0 4.485728000000e+01 0 0",
        );
        let e = Calib::parse(&zero).unwrap_err().to_string();
        assert_eq!(e, "calib.P2: singular projection matrix");
        assert!(Calib::parse("").is_err());
        assert!(Calib::parse(&KITTI_000008.replace("2.745884000000e-03", "nan")).is_err());
    }
}
