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

/// The KITTI calibration layouts, told apart by their keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibForm {
    /// Object benchmark `calib/NNNNNN.txt`: `P2:`, `R0_rect:`, `Tr_velo_to_cam:`.
    Object,
    /// Tracking benchmark `calib/SSSS.txt`: `P2:`, then `R_rect` and `Tr_velo_cam` (written
    /// without a colon in the released files; with one is accepted too).
    Tracking,
    /// Raw data: `calib_cam_to_cam.txt` (`P_rect_02:`, `R_rect_00:`) with
    /// `calib_velo_to_cam.txt` (`R:`, `T:`), the two texts one after the other.
    Raw,
}

/// The keys read (everything else, `calib_time: 09-Jan-2012 13:57:47` included, is skipped),
/// with their number counts.
const KEYS: [(&str, usize); 9] = [
    ("P2", 12),
    ("R0_rect", 9),
    ("Tr_velo_to_cam", 12),
    ("R_rect", 9),
    ("Tr_velo_cam", 12),
    ("P_rect_02", 12),
    ("R_rect_00", 9),
    ("R", 9),
    ("T", 3),
];

/// A raw drive's two calibration texts as one, `calib_cam_to_cam.txt` first (what `parse`
/// reads); `calib` alone when there is no second text.
pub fn join_calib(calib: String, calib_velo: Option<String>) -> String {
    match calib_velo {
        Some(velo) if !velo.is_empty() => format!("{calib}\n{velo}"),
        _ => calib,
    }
}

/// `KEY: n n n`, `KEY:n n n` or `KEY n n n` -> (key, rest).
pub(crate) fn split_key(line: &str) -> Option<(&str, &str)> {
    let line = line.trim();
    let first = line.split_whitespace().next()?;
    let key = first.split(':').next().unwrap_or(first);
    let rest = line[key.len()..].trim_start();
    Some((key, rest.strip_prefix(':').unwrap_or(rest)))
}

/// The numbers of each known key found in the text, by key.
struct Found(Vec<(&'static str, Vec<f64>)>);

impl Found {
    fn read(text: &str) -> Result<Found> {
        let mut found = Vec::new();
        for (lineno, line) in text.lines().enumerate() {
            let Some((key, rest)) = split_key(line) else {
                continue;
            };
            let Some(&(key, n)) = KEYS.iter().find(|(k, _)| *k == key) else {
                continue;
            };
            let field = || format!("calib.{key}");
            let mut values = Vec::with_capacity(n);
            for tok in rest.split_whitespace() {
                let v: f64 = tok.parse().map_err(|_| {
                    Error::invalid(
                        field(),
                        format!("line {}: {tok:?} is not a number", lineno + 1),
                    )
                })?;
                if !v.is_finite() {
                    return Err(Error::invalid(
                        field(),
                        format!("line {}: non-finite value {tok}", lineno + 1),
                    ));
                }
                values.push(v);
            }
            if values.len() != n {
                return Err(Error::invalid(
                    field(),
                    format!("expected {n} numbers, found {}", values.len()),
                ));
            }
            found.retain(|(k, _)| *k != key);
            found.push((key, values));
        }
        Ok(Found(found))
    }

    fn get(&self, key: &str) -> Option<&[f64]> {
        self.0.iter().find(|(k, _)| *k == key).map(|(_, v)| &v[..])
    }

    /// The first of `keys` present, or an error naming the key the form needs.
    fn one_of(&self, keys: &[&str], form: CalibForm) -> Result<&[f64]> {
        keys.iter().find_map(|k| self.get(k)).ok_or_else(|| {
            let want = keys[0];
            let also = if keys.len() > 1 {
                format!(" (or {})", keys[1..].join(", "))
            } else {
                String::new()
            };
            let hint = match form {
                CalibForm::Raw if want == "R" || want == "T" => {
                    ": it is in calib_velo_to_cam.txt, sent after calib_cam_to_cam.txt (the \
                     `calib_velo` part)"
                }
                _ => "",
            };
            Error::invalid(
                format!("calib.{want}"),
                format!("missing key {want}{also} for the KITTI {form:?} form{hint}"),
            )
        })
    }
}

impl Calib {
    /// Parses KITTI calibration text of any of the three forms (`CalibForm`), told apart by
    /// its keys: one `KEY: n n n ...` line per matrix, row-major.
    pub fn parse(text: &str) -> Result<Calib> {
        Ok(Calib::parse_form(text)?.0)
    }

    /// `parse`, also saying which form the text was. The form is told by the keys only it
    /// has; each form also takes the others' spellings of a matrix, so the form decides only
    /// what a missing key is called.
    pub fn parse_form(text: &str) -> Result<(Calib, CalibForm)> {
        let f = Found::read(text)?;
        let has = |keys: &[&str]| keys.iter().any(|k| f.get(k).is_some());
        let form = if has(&["P_rect_02", "R_rect_00", "R", "T"]) {
            CalibForm::Raw
        } else if has(&["R_rect", "Tr_velo_cam"]) {
            CalibForm::Tracking
        } else if has(&["P2", "R0_rect", "Tr_velo_to_cam"]) {
            CalibForm::Object
        } else {
            return Err(Error::invalid(
                "calib",
                "names none of the KITTI calibration forms: need P2, R0_rect, Tr_velo_to_cam \
                 (object), P2, R_rect, Tr_velo_cam (tracking) or P_rect_02, R_rect_00 \
                 (raw calib_cam_to_cam.txt) with R, T (calib_velo_to_cam.txt)",
            ));
        };
        let (proj, rect, tr): (&[&str], &[&str], &[&str]) = match form {
            CalibForm::Object => (
                &["P2", "P_rect_02"],
                &["R0_rect", "R_rect", "R_rect_00"],
                &["Tr_velo_to_cam", "Tr_velo_cam"],
            ),
            CalibForm::Tracking => (
                &["P2", "P_rect_02"],
                &["R_rect", "R0_rect", "R_rect_00"],
                &["Tr_velo_cam", "Tr_velo_to_cam"],
            ),
            CalibForm::Raw => (
                &["P_rect_02", "P2"],
                &["R_rect_00", "R0_rect", "R_rect"],
                &["Tr_velo_to_cam", "Tr_velo_cam"],
            ),
        };
        let p2 = f.one_of(proj, form)?;
        let r0 = f.one_of(rect, form)?;
        let tr = match (form, tr.iter().find_map(|k| f.get(k))) {
            (_, Some(tr)) => tr.to_vec(),
            (CalibForm::Raw, None) => {
                let (r, t) = (f.one_of(&["R"], form)?, f.one_of(&["T"], form)?);
                // [R | T], row by row.
                (0..3)
                    .flat_map(|i| [r[3 * i], r[3 * i + 1], r[3 * i + 2], t[i]])
                    .collect()
            }
            (_, None) => f.one_of(tr, form)?.to_vec(),
        };
        let calib = Calib::from_matrices(
            Matrix3x4::from_row_slice(p2),
            Matrix3::from_row_slice(r0),
            Matrix3x4::from_row_slice(&tr),
        )?;
        Ok((calib, form))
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

    /// A direction in the camera frame expressed in the Velodyne frame (`velo_dir_to_cam`
    /// undone).
    pub fn cam_dir_to_velo(&self, d: [f32; 3]) -> [f32; 3] {
        let r: Matrix3<f64> = self.velo_to_rect.fixed_view::<3, 3>(0, 0).into_owned();
        let inv = r.try_inverse().unwrap_or_else(Matrix3::identity);
        let v = inv * Vector3::new(d[0] as f64, d[1] as f64, d[2] as f64);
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

    /// The same camera in the three layouts gives the same matrices. The tracking file is
    /// written as the devkit documents it (`R_rect` and `Tr_velo_cam` without a colon), the raw
    /// pair as `calib_cam_to_cam.txt` (text lines, other cameras) + `calib_velo_to_cam.txt`.
    #[test]
    fn object_tracking_and_raw_forms_agree() {
        let line = |key: &str| {
            KITTI_000008
                .lines()
                .find_map(|l| l.strip_prefix(&format!("{key}: ")))
                .unwrap()
                .to_string()
        };
        let (p2, r0, tr) = (line("P2"), line("R0_rect"), line("Tr_velo_to_cam"));
        let (object, form) = Calib::parse_form(KITTI_000008).unwrap();
        assert_eq!(form, CalibForm::Object);
        let tracking = format!(
            "P0: {p2}\nP1: {p2}\nP2: {p2}\nP3: {p2}\nR_rect {r0}\nTr_velo_cam {tr}\nTr_imu_velo {tr}\n"
        );
        let (t, form) = Calib::parse_form(&tracking).unwrap();
        assert_eq!(form, CalibForm::Tracking);
        assert_eq!(t, object);
        let trv: Vec<&str> = tr.split_whitespace().collect();
        let r: Vec<&str> = [0, 1, 2, 4, 5, 6, 8, 9, 10]
            .iter()
            .map(|&i| trv[i])
            .collect();
        let tt: Vec<&str> = [3, 7, 11].iter().map(|&i| trv[i]).collect();
        let cam_to_cam = format!(
            "calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\nS_00: 1.392000e+03 5.120000e+02\n\
             R_rect_00: {r0}\nP_rect_00: {p2}\nR_rect_02: 1 0 0 0 1 0 0 0 1\nP_rect_02: {p2}\n"
        );
        let velo_to_cam = format!(
            "calib_time: 15-Mar-2012 11:37:16\nR: {}\nT: {}\ndelta_f: 0 0\n",
            r.join(" "),
            tt.join(" ")
        );
        let (raw, form) = Calib::parse_form(&join_calib(cam_to_cam, Some(velo_to_cam))).unwrap();
        assert_eq!(form, CalibForm::Raw);
        assert!((raw.velo_to_image - object.velo_to_image).abs().max() < 1e-9);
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
            "calib.P2: missing key P2 (or P_rect_02) for the KITTI Object form"
        );
        let e = Calib::parse("calib_time: 09-Jan-2012\nK_00: 1 0 0 0 1 0 0 0 1\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("calib: names none of the KITTI"), "{e}");
        let no_r0: String = KITTI_000008
            .lines()
            .filter(|l| !l.starts_with("R0_rect"))
            .collect::<Vec<_>>()
            .join("\n");
        assert_eq!(
            Calib::parse(&no_r0).unwrap_err().to_string(),
            "calib.R0_rect: missing key R0_rect (or R_rect, R_rect_00) for the KITTI Object form"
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
        let raw_without_velo = "P_rect_02: 721.5 0 609.6 44.9 0 721.5 172.9 0.2 0 0 1 0.003\n\
                                R_rect_00: 1 0 0 0 1 0 0 0 1\n";
        let tracking_without_tr = "P2: 721.5 0 609.6 44.9 0 721.5 172.9 0.2 0 0 1 0.003\n\
                                   R_rect 1 0 0 0 1 0 0 0 1\n";
        let e = Calib::parse(tracking_without_tr).unwrap_err().to_string();
        assert!(
            e.starts_with("calib.Tr_velo_cam: missing key Tr_velo_cam"),
            "{e}"
        );
        let e = Calib::parse(raw_without_velo).unwrap_err().to_string();
        assert!(
            e.starts_with("calib.R: missing key R for the KITTI Raw form"),
            "{e}"
        );
        assert!(Calib::parse(&KITTI_000008.replace("2.745884000000e-03", "nan")).is_err());
    }
}
