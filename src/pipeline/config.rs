//! Every tunable of the pipeline, declared once per stage: `--set NAME=VALUE`, `--set help`,
//! the README's table, and the checks that refuse values the stages cannot run with.

use super::MAX_REGION_SCALE;
use crate::detect::DetectParams;
use crate::error::{Error, Result};
use crate::frame::Limits;
use crate::fuse::FuseParams;
use crate::project::RoiParams;
use crate::roi::RegionParams;
use crate::segment;

/// Every tunable of the pipeline, with documented defaults (`--set help`, the README table).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub segment: segment::Params,
    pub roi: RoiParams,
    pub regions: RegionParams,
    pub detect: DetectParams,
    pub fuse: FuseParams,
    pub limits: Limits,
}

/// One tunable: its `--set` name, its default and what it means.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    pub key: String,
    pub default: String,
    pub doc: String,
}

/// A default as people write it: f32 values without their f64 widening digits.
fn show(v: &serde_json::Value) -> String {
    match v.as_f64() {
        Some(f) if v.is_f64() => (f as f32).to_string(),
        _ => v.to_string(),
    }
}

impl Config {
    /// The sections of `Config` with their fields' docs, in declaration order.
    fn sections() -> [(&'static str, &'static [(&'static str, &'static str)]); 6] {
        use crate::params::Documented;
        [
            ("segment", segment::Params::DOCS),
            ("roi", RoiParams::DOCS),
            ("regions", RegionParams::DOCS),
            ("detect", DetectParams::DOCS),
            ("fuse", FuseParams::DOCS),
            ("limits", Limits::DOCS),
        ]
    }

    fn tree(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("the config serialises")
    }

    /// Every tunable with its default and doc, as `--set` takes them.
    pub fn params() -> Vec<Param> {
        let tree = Config::default().tree();
        Config::sections()
            .into_iter()
            .flat_map(|(section, docs)| {
                let tree = &tree;
                docs.iter().map(move |(field, doc)| Param {
                    key: format!("{section}.{field}"),
                    default: show(&tree[section][*field]),
                    doc: crate::params::one_line(doc),
                })
            })
            .collect()
    }

    /// `--set help`: one line a parameter.
    pub fn help() -> String {
        Config::params()
            .iter()
            .map(|p| format!("{} = {}\n    {}\n", p.key, p.default, p.doc))
            .collect()
    }

    /// The README's parameter table (a test keeps the README in step with it).
    pub fn markdown_table() -> String {
        let mut s = String::from("| parameter | default | meaning |\n|---|---|---|\n");
        for p in Config::params() {
            s.push_str(&format!("| `{}` | {} | {} |\n", p.key, p.default, p.doc));
        }
        s
    }

    /// Sets one parameter from text, e.g. `("regions.pixel_budget", "0.5")`: the value is
    /// read as the JSON type of the parameter's default and the whole config checked again
    /// (an error names the parameter).
    pub fn set(&mut self, key: &str, value: &str) -> Result<()> {
        if let Some(moved) = Config::moved(key) {
            return Err(Error::invalid("set", moved));
        }
        let set = crate::params::set_field(self, key, value, || {
            Config::params().into_iter().map(|p| p.key).collect()
        })?;
        set.check()?;
        *self = set;
        Ok(())
    }

    /// Refuses values the stages cannot run with, naming the parameter: a negative length,
    /// angle, share or scale in the geometric stages (segmentation, ROIs, regions), a range
    /// past what the ground grid holds, a scale past what a crop can be resized to.
    pub fn check(&self) -> Result<()> {
        let tree = serde_json::to_value(self).expect("parameters serialise");
        for stage in ["segment", "roi", "regions"] {
            let fields = tree[stage].as_object().into_iter().flatten();
            for (name, v) in fields {
                if v.as_f64().is_some_and(|x| x < 0.0) {
                    let key = format!("{stage}.{name}");
                    return Err(Error::invalid(key, format!("{v} is negative")));
                }
            }
        }
        let over = |key: &str, v: f32, max: f32| {
            (v > max).then(|| Error::invalid(key, format!("{v} is over {max}")))
        };
        let s = &self.segment;
        let r = &self.regions;
        [
            over("segment.max_range_m", s.max_range_m, segment::MAX_RANGE_M),
            over("segment.max_ground_slope_deg", s.max_ground_slope_deg, 89.0),
            over("regions.upscale", r.upscale, MAX_REGION_SCALE),
            over("regions.downscale", r.downscale, MAX_REGION_SCALE),
        ]
        .into_iter()
        .flatten()
        .next()
        .map_or(Ok(()), Err)
    }

    /// Why a parameter name of an earlier release is refused, naming what replaced it.
    fn moved(key: &str) -> Option<String> {
        use crate::params::Documented;
        let field = key.strip_prefix("regions.")?;
        if field == "stride" {
            return Some(
                "regions.stride is gone: regions follow the detector's own stride".to_string(),
            );
        }
        DetectParams::DOCS
            .iter()
            .any(|(f, _)| *f == field)
            .then(|| format!("regions.{field} is now detect.{field}"))
    }

    /// Applies `NAME=VALUE` settings in order.
    pub fn apply(&mut self, settings: &[String]) -> Result<()> {
        for s in settings {
            let (k, v) = crate::params::split_setting(s)?;
            self.set(k, v)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_edits_one_parameter_and_names_bad_ones() {
        let mut c = Config::default();
        c.set("regions.pixel_budget", "0.5").unwrap();
        assert_eq!(c.regions.pixel_budget, 0.5);
        c.set("segment.min_points", "7").unwrap();
        assert_eq!(c.segment.min_points, 7);
        c.set("fuse.complete_boxes", "false").unwrap();
        assert!(!c.fuse.complete_boxes);
        c.set("limits.max_points", "1000").unwrap();
        assert_eq!(c.limits.max_points, 1000);
        // Everything else kept its default.
        let d = Config::default();
        assert_eq!(c.segment.sensor_height_m, d.segment.sensor_height_m);
        assert_eq!(c.fuse.car_length_m, d.fuse.car_length_m);
        let err = |k: &str, v: &str| Config::default().set(k, v).unwrap_err().to_string();
        assert!(err("segment.nope", "1").contains("unknown parameter"));
        assert!(err("segment", "1").contains("unknown parameter"));
        assert!(err("regions.upscale", "abc").starts_with("regions.upscale:"));
        assert!(err("regions.upscale", "inf").starts_with("regions.upscale:"));
        // A fraction for an integer: the deserialiser names the path.
        assert!(err("segment.min_points", "2.5").starts_with("segment.min_points:"));
        assert!(err("fuse.complete_boxes", "1").starts_with("fuse.complete_boxes:"));
        // Detection's knobs moved out of `regions`: the old names say where to.
        c.set("detect.flip", "true").unwrap();
        assert!(c.detect.flip);
        assert_eq!(
            err("regions.flip", "true"),
            "set: regions.flip is now detect.flip"
        );
        assert_eq!(
            err("regions.cut_score_factor", "1"),
            "set: regions.cut_score_factor is now detect.cut_score_factor"
        );
        assert!(err("regions.stride", "16").contains("detector's own stride"));
    }

    #[test]
    fn every_field_is_documented_and_listed() {
        let params = Config::params();
        let tree = Config::default().tree();
        let leaves: usize = tree
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_object().unwrap().len())
            .sum();
        assert_eq!(params.len(), leaves);
        for p in &params {
            assert!(!p.doc.is_empty(), "{} has no doc", p.key);
        }
        assert!(Config::help().contains("segment.sensor_height_m = 1.73"));
    }

    #[test]
    fn readme_lists_every_parameter() {
        let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"))
            .expect("README.md");
        assert!(
            readme.contains(&Config::markdown_table()),
            "README.md's parameter table is out of date; paste `ryolo params --markdown`:\n{}",
            Config::markdown_table()
        );
    }
}
