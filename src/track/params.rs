//! The tracker's settings, per class (`--set track.car.max_age=3`): how boxes move (the Kalman
//! filter's noises, in metres, radians and seconds), how a detection joins a track, and when a
//! track is born and dies.

crate::params! {
    /// One class's tracking settings.
    pub struct ClassTrack {
        /// Lowest 3D GIoU (-1..1) between a track's predicted box and a detection for them to
        /// be one object (GIoU, unlike IoU, still ranks boxes that do not touch).
        pub min_affinity: f64 = -0.1,
        /// Above 0: a detection joins a track by the distance of their centres instead, up to
        /// this many metres (small, fast objects whose boxes miss each other between frames).
        pub max_centre_m: f64 = 0.0,
        /// Matched detections a track needs before it is written out (a track is written from
        /// the first frame in a sequence's first `min_hits` frames).
        pub min_hits: u32 = 2,
        /// Frames a track survives without a detection.
        pub max_age: u32 = 6,
        /// Frames without a detection for which a confirmed track is still written, at its
        /// predicted box (0: only frames with a detection).
        pub write_missed: u32 = 0,
        /// Offline (the whole sequence is known): once a track is confirmed, its boxes from
        /// the frames before, while it had fewer than `min_hits` detections, are written too
        /// (false: only from the frame it is confirmed, as a live tracker must).
        pub backfill: bool = true,
        /// Offline: the frames a confirmed track missed before it found its object again are
        /// written at boxes interpolated between the two detections (beyond the
        /// `write_missed` frames it coasts through; false: those frames stay empty).
        pub fill_gaps: bool = true,
        /// A detection's position error, m (one standard deviation).
        pub meas_pos_sd: f64 = 0.05,
        /// A detection's yaw error, rad.
        pub meas_yaw_sd: f64 = 0.2,
        /// A detection's size error, m.
        pub meas_size_sd: f64 = 0.2,
        /// A new track's position uncertainty, m.
        pub pos_sd: f64 = 0.5,
        /// A new track's yaw uncertainty, rad.
        pub yaw_sd: f64 = 0.3,
        /// A new track's size uncertainty, m.
        pub size_sd: f64 = 0.3,
        /// A new track's speed uncertainty, m/s: without ego-motion a parked car moves at the
        /// sensor's own speed.
        pub init_speed_sd: f64 = 10.0,
        /// Acceleration the motion model allows, m/s2 (white-acceleration process noise).
        pub accel_sd: f64 = 4.0,
        /// Yaw rate the model allows, rad/s.
        pub yaw_rate_sd: f64 = 0.5,
        /// Size drift the model allows, m/s.
        pub size_drift_sd: f64 = 0.05,
        /// `ryolo track` (boxes in the moving sensor's frame): a new track starts at the
        /// motion the confirmed car tracks share where it is (the sensor's own motion, seen
        /// from it), not at rest, so a narrow box is found again a frame on (false: at rest;
        /// `label --track` tracks over the ground, where the static world is at rest).
        pub scene_motion: bool = false,
    }
}

impl ClassTrack {
    fn pedestrian() -> ClassTrack {
        ClassTrack {
            min_affinity: -0.3,
            min_hits: 2,
            max_age: 1,
            write_missed: 1,
            max_centre_m: 1.0,
            accel_sd: 2.0,
            yaw_rate_sd: 1.5,
            ..ClassTrack::default()
        }
    }

    fn cyclist() -> ClassTrack {
        ClassTrack {
            min_affinity: -0.2,
            min_hits: 4,
            max_age: 4,
            // The train split's 10 cyclist trajectories score better online.
            backfill: false,
            fill_gaps: false,
            // A cyclist's box is 0.5-0.6 m deep: across the sensor's path, a frame of its
            // motion takes it clear of a box at rest.
            scene_motion: true,
            ..ClassTrack::default()
        }
    }
}

crate::params! {
    /// The tracker's settings by class.
    pub struct TrackParams {
        /// Cars (and the labeller's trucks).
        pub car: ClassTrack = ClassTrack::default(),
        pub pedestrian: ClassTrack = ClassTrack::pedestrian(),
        pub cyclist: ClassTrack = ClassTrack::cyclist(),
        /// Seconds between frames when the input gives no timestamps (KITTI: 10 Hz).
        pub frame_period_s: f64 = 0.1,

    }
}

/// The motion model's settings, as the filter reads them.
pub type Motion = ClassTrack;

impl TrackParams {
    /// Every tracking parameter as `--set` names it (`track.car.max_age`), with its default.
    pub fn keys() -> Vec<(String, String, String)> {
        use crate::params::Documented;
        let d = serde_json::to_value(TrackParams::default()).expect("parameters serialise");
        let mut out = Vec::new();
        for (class, _) in TrackParams::DOCS.iter().filter(|(f, _)| d[*f].is_object()) {
            for (field, doc) in ClassTrack::DOCS {
                out.push((
                    format!("track.{class}.{field}"),
                    d[*class][*field].to_string(),
                    crate::params::one_line(doc),
                ));
            }
        }
        for (field, doc) in TrackParams::DOCS.iter().filter(|(f, _)| !d[*f].is_object()) {
            out.push((
                format!("track.{field}"),
                d[*field].to_string(),
                crate::params::one_line(doc),
            ));
        }
        out
    }

    /// `--set help`: one line a parameter.
    pub fn help() -> String {
        TrackParams::keys()
            .iter()
            .map(|(k, v, doc)| format!("{k} = {v}\n    {doc}\n"))
            .collect()
    }

    /// Applies `track.NAME=VALUE` settings in order.
    pub fn apply(&mut self, settings: &[String]) -> crate::Result<()> {
        for s in settings {
            let (k, v) = crate::params::split_setting(s)?;
            let field = k.strip_prefix("track.").ok_or_else(|| {
                crate::Error::invalid(
                    "set",
                    format!("{k:?}: tracking parameters start with track."),
                )
            })?;
            let set = crate::params::set_field(self, field, v, || {
                TrackParams::keys().into_iter().map(|k| k.0).collect()
            })
            .map_err(|e| match e {
                crate::Error::Invalid { field, message } if field != "set" => {
                    crate::Error::invalid(format!("track.{field}"), message)
                }
                e => e,
            })?;
            set.check()?;
            *self = set;
        }
        Ok(())
    }

    /// Refuses settings the tracker cannot run with, naming the first (`track.CLASS.NAME`):
    /// a frame period of 0 or less (the motion model would run backwards or not at all), a
    /// negative or non-finite deviation (its square would pass for a positive one), an
    /// affinity floor outside GIoU's -1..1, a negative centre distance. `ryolo track`,
    /// `label --track` and `apply` check; code that builds the settings itself calls this.
    pub fn check(&self) -> crate::Result<()> {
        let bad = |key: String, v: f64, what: &str| {
            Err(crate::Error::invalid(key, format!("{v} is not {what}")))
        };
        let p = self.frame_period_s;
        if !(p.is_finite() && p > 0.0) {
            return bad("track.frame_period_s".into(), p, "a finite value above 0");
        }
        for (class, c) in [
            ("car", &self.car),
            ("pedestrian", &self.pedestrian),
            ("cyclist", &self.cyclist),
        ] {
            let sds = [
                ("meas_pos_sd", c.meas_pos_sd),
                ("meas_yaw_sd", c.meas_yaw_sd),
                ("meas_size_sd", c.meas_size_sd),
                ("pos_sd", c.pos_sd),
                ("yaw_sd", c.yaw_sd),
                ("size_sd", c.size_sd),
                ("init_speed_sd", c.init_speed_sd),
                ("accel_sd", c.accel_sd),
                ("yaw_rate_sd", c.yaw_rate_sd),
                ("size_drift_sd", c.size_drift_sd),
                ("max_centre_m", c.max_centre_m),
            ];
            for (name, v) in sds {
                if !(v.is_finite() && v >= 0.0) {
                    return bad(
                        format!("track.{class}.{name}"),
                        v,
                        "a finite value of 0 or more",
                    );
                }
            }
            let a = c.min_affinity;
            if !(-1.0..=1.0).contains(&a) {
                return bad(
                    format!("track.{class}.min_affinity"),
                    a,
                    "within -1..1 (GIoU)",
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_setting_names_its_class_and_bad_ones_are_refused() {
        let mut p = TrackParams::default();
        p.apply(&[
            "track.pedestrian.max_age=7".into(),
            "track.frame_period_s=0.05".into(),
        ])
        .unwrap();
        assert_eq!((p.pedestrian.max_age, p.car.max_age), (7, 6));
        assert_eq!(p.frame_period_s, 0.05);
        for bad in [
            "track.car.nope=1",
            "car.max_age=1",
            "track.car.max_age=x",
            "track.car=1",
            "track.frame_period_s=0",
            "track.frame_period_s=-0.1",
        ] {
            assert!(p.apply(&[bad.into()]).is_err(), "{bad}");
        }
        // The error names the parameter as it was written.
        for (bad, key) in [
            ("track.car.max_age=-1", "track.car.max_age"),
            ("track.frame_period_s=0", "track.frame_period_s"),
        ] {
            let e = p.apply(&[bad.into()]).unwrap_err().to_string();
            assert!(e.starts_with(key), "{bad}: {e}");
        }
        assert!(TrackParams::help().contains("track.cyclist.min_affinity = -0.2"));
    }

    /// Settings built in code are refused as `--set` ones are, each naming its field.
    #[test]
    fn check_refuses_what_the_tracker_cannot_run_with() {
        assert!(TrackParams::default().check().is_ok());
        type Spoil = fn(&mut TrackParams);
        let cases: [(&str, Spoil); 6] = [
            ("track.frame_period_s", |p| p.frame_period_s = 0.0),
            ("track.frame_period_s", |p| p.frame_period_s = f64::NAN),
            ("track.car.meas_pos_sd", |p| p.car.meas_pos_sd = -0.05),
            ("track.pedestrian.accel_sd", |p| {
                p.pedestrian.accel_sd = f64::INFINITY
            }),
            ("track.cyclist.min_affinity", |p| {
                p.cyclist.min_affinity = -1.5
            }),
            ("track.car.max_centre_m", |p| p.car.max_centre_m = -1.0),
        ];
        for (key, spoil) in cases {
            let mut p = TrackParams::default();
            spoil(&mut p);
            let e = p.check().unwrap_err().to_string();
            assert!(e.starts_with(key), "{key}: {e}");
        }
        // The edges themselves are settings the tracker runs with.
        let mut p = TrackParams::default();
        p.car.min_affinity = -1.0;
        p.pedestrian.meas_pos_sd = 0.0;
        assert!(p.check().is_ok());
        let mut q = TrackParams::default();
        assert!(q.apply(&["track.car.meas_yaw_sd=-1".into()]).is_err());
    }
}
