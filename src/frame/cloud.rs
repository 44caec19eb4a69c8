use crate::error::{Error, Result};

/// A LiDAR scan in the Velodyne frame: x forward, y left, z up (metres), plus reflectance.
/// The order of the points is kept: ring recovery depends on it.
#[derive(Debug, Clone, Default)]
pub struct PointCloud {
    pub points: Vec<[f32; 4]>,
}

impl PointCloud {
    /// Parses a KITTI velodyne `.bin`: float32 little-endian `x, y, z, reflectance`, 16 bytes a point.
    pub fn from_kitti_bin(bytes: &[u8], max_points: usize) -> Result<PointCloud> {
        let n = Self::check_kitti_bin_size(bytes, max_points)?;
        let mut points = Vec::with_capacity(n);
        for (i, chunk) in bytes.chunks_exact(16).enumerate() {
            let f = |k: usize| f32::from_le_bytes(chunk[4 * k..4 * k + 4].try_into().unwrap());
            let p = [f(0), f(1), f(2), f(3)];
            if let Some(k) = p.iter().position(|v| !v.is_finite()) {
                return Err(Error::invalid(
                    "points",
                    format!(
                        "point {i} has a non-finite {} ({})",
                        ["x", "y", "z", "reflectance"][k],
                        p[k]
                    ),
                ));
            }
            points.push(p);
        }
        Ok(PointCloud { points })
    }

    /// The size checks of `from_kitti_bin` alone (no pass over the values): the point count.
    pub fn check_kitti_bin_size(bytes: &[u8], max_points: usize) -> Result<usize> {
        if bytes.is_empty() {
            return Err(Error::invalid("points", "empty point cloud (0 bytes)"));
        }
        if bytes.len() % 16 != 0 {
            return Err(Error::invalid(
                "points",
                format!(
                    "{} bytes is not a multiple of 16 (float32 x,y,z,reflectance per point): truncated or not a KITTI .bin",
                    bytes.len()
                ),
            ));
        }
        let n = bytes.len() / 16;
        if n > max_points {
            return Err(Error::too_large(
                "points",
                format!("{n} points"),
                max_points as u64,
            ));
        }
        Ok(n)
    }

    pub fn from_points(points: Vec<[f32; 4]>) -> PointCloud {
        PointCloud { points }
    }

    pub fn to_kitti_bin(&self) -> Vec<u8> {
        self.points
            .iter()
            .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
            .collect()
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let pc = PointCloud::from_points(vec![[1.0, 2.0, 3.0, 0.5], [4.0, 5.0, 6.0, 0.0]]);
        let bytes = pc.to_kitti_bin();
        assert_eq!(bytes.len(), 32);
        let back = PointCloud::from_kitti_bin(&bytes, 10).unwrap();
        assert_eq!(back.points, pc.points);

        let e = PointCloud::from_kitti_bin(&bytes[..31], 10).unwrap_err();
        assert!(e.to_string().contains("not a multiple of 16"), "{e}");
        let e = PointCloud::from_kitti_bin(&[], 10).unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
        let e = PointCloud::from_kitti_bin(&bytes, 1).unwrap_err();
        assert!(matches!(e, Error::TooLarge { limit: 1, .. }), "{e}");

        let mut bad = bytes.clone();
        bad[20..24].copy_from_slice(&f32::NAN.to_le_bytes());
        let e = PointCloud::from_kitti_bin(&bad, 10).unwrap_err();
        assert_eq!(e.to_string(), "points: point 1 has a non-finite y (NaN)");
        bad[20..24].copy_from_slice(&f32::INFINITY.to_le_bytes());
        assert!(PointCloud::from_kitti_bin(&bad, 10).is_err());
    }
}
