//! A constant-velocity Kalman filter over a 3D box: the state is the bottom centre, the yaw,
//! the size and the centre's velocity (m/s); a detection measures the first seven. Process
//! noise is white acceleration (the position-velocity blocks of a constant-velocity model),
//! and a slow drift of yaw and size.

use super::geometry::{wrap, Box3};
use super::params::Motion;
use nalgebra::{SMatrix, SVector};

type State = SVector<f64, 10>;
type Cov = SMatrix<f64, 10, 10>;
type Meas = SVector<f64, 7>;

#[derive(Clone, Debug)]
pub struct Filter {
    x: State,
    p: Cov,
}

fn measurement(b: &Box3) -> Meas {
    Meas::from_column_slice(&[b.x, b.y, b.z, b.ry, b.l, b.w, b.h])
}

impl Filter {
    /// A filter at `b`, at rest but with the velocity as uncertain as `m.init_speed_sd`.
    pub fn new(b: &Box3, m: &Motion) -> Filter {
        let mut x = State::zeros();
        x.fixed_rows_mut::<7>(0).copy_from(&measurement(b));
        let mut p = Cov::zeros();
        let d = [
            m.pos_sd, m.pos_sd, m.pos_sd, m.yaw_sd, m.size_sd, m.size_sd, m.size_sd,
        ];
        for (i, sd) in d.iter().enumerate() {
            p[(i, i)] = sd * sd;
        }
        for i in 7..10 {
            p[(i, i)] = m.init_speed_sd * m.init_speed_sd;
        }
        Filter { x, p }
    }

    pub fn boxed(&self) -> Box3 {
        let s = &self.x;
        Box3 {
            x: s[0],
            y: s[1],
            z: s[2],
            ry: wrap(s[3]),
            l: s[4],
            w: s[5],
            h: s[6],
        }
    }

    /// Starts the centre at this velocity (m/s), as uncertain as before.
    pub fn set_velocity(&mut self, v: [f64; 3]) {
        for (i, vi) in v.iter().enumerate() {
            self.x[7 + i] = *vi;
        }
    }

    /// The centre's velocity, m/s (camera frame).
    pub fn velocity(&self) -> [f64; 3] {
        [self.x[7], self.x[8], self.x[9]]
    }

    /// Moves the state `dt` seconds on.
    pub fn predict(&mut self, dt: f64, m: &Motion) {
        let mut f = Cov::identity();
        for i in 0..3 {
            f[(i, 7 + i)] = dt;
        }
        let mut q = Cov::zeros();
        let a2 = m.accel_sd * m.accel_sd;
        for i in 0..3 {
            q[(i, i)] = a2 * dt.powi(4) / 4.0;
            q[(i, 7 + i)] = a2 * dt.powi(3) / 2.0;
            q[(7 + i, i)] = a2 * dt.powi(3) / 2.0;
            q[(7 + i, 7 + i)] = a2 * dt * dt;
        }
        q[(3, 3)] = (m.yaw_rate_sd * dt).powi(2);
        for i in 4..7 {
            q[(i, i)] = (m.size_drift_sd * dt).powi(2);
        }
        self.x = f * self.x;
        self.p = f * self.p * f.transpose() + q;
    }

    /// Corrects the state by a detection whose yaw has already been turned to lie within a
    /// quarter turn of the state's.
    pub fn update(&mut self, b: &Box3, m: &Motion) {
        let mut h = SMatrix::<f64, 7, 10>::zeros();
        for i in 0..7 {
            h[(i, i)] = 1.0;
        }
        let mut r = SMatrix::<f64, 7, 7>::zeros();
        let d = [
            m.meas_pos_sd,
            m.meas_pos_sd,
            m.meas_pos_sd,
            m.meas_yaw_sd,
            m.meas_size_sd,
            m.meas_size_sd,
            m.meas_size_sd,
        ];
        for (i, sd) in d.iter().enumerate() {
            r[(i, i)] = sd * sd;
        }
        let mut z = measurement(b);
        // The yaw residual is taken the short way round.
        z[3] = self.x[3] + wrap(z[3] - self.x[3]);
        let y = z - h * self.x;
        let s = h * self.p * h.transpose() + r;
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let k = self.p * h.transpose() * s_inv;
        self.x += k * y;
        self.x[3] = wrap(self.x[3]);
        self.p = (Cov::identity() - k * h) * self.p;
    }

    /// The yaw of the state.
    pub fn yaw(&self) -> f64 {
        self.x[3]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_moving_at_constant_speed_is_followed_and_its_speed_learnt() {
        let m = Motion::default();
        let at = |k: f64| Box3 {
            x: 0.0,
            y: 1.6,
            z: 10.0 + 1.0 * k,
            h: 1.5,
            w: 1.6,
            l: 4.0,
            ry: 0.0,
        };
        let mut f = Filter::new(&at(0.0), &m);
        for k in 1..30 {
            f.predict(0.1, &m);
            f.update(&at(k as f64), &m);
        }
        // 1 m a frame at 10 Hz: 10 m/s along z.
        let v = f.velocity();
        assert!((v[2] - 10.0).abs() < 0.2, "{v:?}");
        f.predict(0.1, &m);
        assert!((f.boxed().z - at(30.0).z).abs() < 0.05, "{:?}", f.boxed());
    }
}
