//! The stages in order, with timings. Plain synchronous code: no async, no server types.

use crate::api::{
    self, DetectResult, Detection, ImageSize, Mode, ModelInfo, Options, Region, Roi, Timings,
};
use crate::detect::preprocess::{Placement, Preprocessor};
use crate::detect::yolox::{Yolox, YoloxConfig};
use crate::detect::{nms, service_class, Detector, RawDetection, COCO_CLASSES};
use crate::error::{Error, Result};
use crate::frame::{Frame, Limits};
use crate::fuse::{fuse, FuseParams};
use crate::project::{clip, cluster_box, with_margin, RoiParams};
use crate::roi::{plan, PlannedRegion, RegionParams, RoiInput};
use crate::segment::{self, Segmentation};
use std::time::Instant;

/// Every tunable of the pipeline, with documented defaults.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Config {
    pub segment: segment::Params,
    pub roi: RoiParams,
    pub regions: RegionParams,
    pub fuse: FuseParams,
    pub limits: Limits,
}

/// The result plus what rendering and evaluation need beyond it.
pub struct Output {
    pub result: DetectResult,
    /// One label per input point (always computed; copied into the result when asked for).
    pub labels: Vec<u8>,
    pub segmentation: Segmentation,
}

pub struct Pipeline {
    detector: Box<dyn Detector>,
    config: Config,
    pre: Preprocessor,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Pipeline {
    pub fn new(detector: Box<dyn Detector>, config: Config) -> Pipeline {
        Pipeline {
            detector,
            config,
            pre: Preprocessor::default(),
        }
    }

    /// Loads YOLOX from `model` (see `YoloxConfig`) and builds the pipeline.
    pub fn load(model: &YoloxConfig, config: Config) -> Result<Pipeline> {
        Ok(Pipeline::new(Box::new(Yolox::load(model)?), config))
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    pub fn model_info(&self) -> ModelInfo {
        ModelInfo {
            name: self.detector.name().to_string(),
            sha256: self.detector.sha256().to_string(),
        }
    }

    /// Decodes the three parts of a frame bundle under the configured limits; returns the frame
    /// and the milliseconds it took.
    pub fn decode(&self, points: &[u8], image: &[u8], calib: &str) -> Result<(Frame, f64)> {
        let t = Instant::now();
        let frame = Frame::from_bytes(points, image, calib, &self.config.limits)?;
        Ok((frame, ms(t)))
    }

    /// Runs on a decoded frame and books `decode_ms` into the result's timings.
    pub fn run_decoded(&mut self, frame: &Frame, decode_ms: f64, opts: &Options) -> Result<Output> {
        let mut out = self.run(frame, opts)?;
        out.result.timings_ms.decode = decode_ms;
        out.result.timings_ms.total += decode_ms;
        Ok(out)
    }

    /// Decodes the three parts of a frame bundle (timed as `decode`) and runs the pipeline.
    pub fn run_bytes(
        &mut self,
        points: &[u8],
        image: &[u8],
        calib: &str,
        opts: &Options,
    ) -> Result<Output> {
        let (frame, decode_ms) = self.decode(points, image, calib)?;
        self.run_decoded(&frame, decode_ms, opts)
    }

    pub fn run(&mut self, frame: &Frame, opts: &Options) -> Result<Output> {
        opts.validate().map_err(|(f, m)| Error::invalid(f, m))?;
        frame.check()?;
        let t_all = Instant::now();
        let (w, h) = frame.image.dimensions();
        let mut t = Timings::default();

        let seg = segment::segment(
            &frame.points.points,
            &frame.calib,
            w,
            h,
            &self.config.segment,
        );
        t.fov = seg.times.fov;
        t.rings = seg.times.rings;
        t.ground = seg.times.ground;
        t.clusters = seg.times.clusters;
        t.segmentation = t.fov + t.rings + t.ground + t.clusters;

        let t0 = Instant::now();
        let boxes: Vec<[f32; 4]> = seg.clusters.iter().map(|c| cluster_box(c, w, h)).collect();
        let rois: Vec<Roi> = seg
            .clusters
            .iter()
            .zip(&boxes)
            .enumerate()
            .map(|(i, (c, b))| Roi {
                cluster: i as u32,
                box_2d: *b,
                num_points: c.points.len() as u32,
                distance_m: c.distance,
            })
            .collect();
        t.rois = ms(t0);

        let t0 = Instant::now();
        let regions: Vec<PlannedRegion> = match opts.mode {
            Mode::Ryolo => {
                let sp = &self.config.segment;
                let inputs: Vec<RoiInput> = seg
                    .clusters
                    .iter()
                    .zip(&boxes)
                    .map(|(c, b)| RoiInput {
                        ctx: with_margin(*b, &self.config.roi, w, h),
                        height: b[3] - b[1],
                        priority: c.priority(sp) as u8,
                    })
                    .collect();
                plan(&inputs, w, h, opts.max_regions, &self.config.regions)
            }
            Mode::Full => {
                let (tw, th) = self.detector.native_input();
                vec![PlannedRegion::letterbox(w, h, tw, th)]
            }
            Mode::FullNative => vec![PlannedRegion::whole(w, h, self.detector.stride() as u32)],
        };
        t.regions = ms(t0);

        let mut raw: Vec<RawDetection> = Vec::new();
        for r in &regions {
            let t0 = Instant::now();
            let (dw, dh) = r.resized();
            self.pre.fill(
                &frame.image,
                r.x0,
                r.y0,
                r.crop_w(),
                r.crop_h(),
                dw,
                dh,
                r.tensor_w,
                r.tensor_h,
            );
            t.preprocess += ms(t0);
            let t0 = Instant::now();
            let found = self.detector.infer(
                &self.pre.tensor,
                r.tensor_h,
                r.tensor_w,
                opts.score_threshold,
            )?;
            t.inference += ms(t0);
            let t0 = Instant::now();
            let place = Placement {
                x0: r.x0 as f32,
                y0: r.y0 as f32,
                scale: r.scale,
                tensor_w: r.tensor_w,
                tensor_h: r.tensor_h,
            };
            let rp = &self.config.regions;
            raw.extend(found.into_iter().filter_map(|d| {
                let bbox = clip(place.to_image(d.bbox), w, h);
                let mut score = d.score;
                if r.cuts(&bbox, w, h, rp.cut_edge_px) {
                    score *= rp.cut_score_factor;
                }
                (score >= opts.score_threshold).then_some(RawDetection { bbox, score, ..d })
            }));
            t.postprocess += ms(t0);
        }
        let t0 = Instant::now();
        let kept = nms(raw, opts.nms_threshold);
        let detections: Vec<Detection> = kept
            .iter()
            .filter(|d| d.bbox[2] > d.bbox[0] && d.bbox[3] > d.bbox[1])
            .map(|d| Detection {
                class: service_class(d.coco).0.to_string(),
                coco_class: COCO_CLASSES[d.coco].to_string(),
                score: d.score,
                box_2d: d.bbox,
            })
            .collect();
        t.postprocess += ms(t0);
        t.detection = t.preprocess + t.inference + t.postprocess;

        let t0 = Instant::now();
        let fused = fuse(
            &detections,
            &seg,
            &boxes,
            &frame.calib,
            frame.points.len(),
            opts.gate_enabled(),
            self.config.segment.min_points,
            &self.config.fuse,
        );
        t.fusion = ms(t0);
        t.total = ms(t_all);

        let result = DetectResult {
            version: api::VERSION.to_string(),
            model: self.model_info(),
            mode: opts.mode,
            image: ImageSize {
                width: w,
                height: h,
            },
            objects: fused.objects,
            rois,
            regions: regions
                .iter()
                .map(|r| Region {
                    box_2d: [r.x0 as f32, r.y0 as f32, r.x1 as f32, r.y1 as f32],
                    scale: r.scale,
                    input: [r.tensor_w as u32, r.tensor_h as u32],
                })
                .collect(),
            detections,
            segmentation: seg.stats.clone(),
            timings_ms: t,
            point_labels: opts.point_labels.then(|| fused.labels.clone()),
        };
        Ok(Output {
            result,
            labels: fused.labels,
            segmentation: seg,
        })
    }
}

impl Config {
    /// Every tunable by name, as `--set NAME=VALUE` takes them (see the README).
    pub const KEYS: &'static [&'static str] = &[
        "segment.sensor_height_m",
        "segment.min_range_m",
        "segment.max_range_m",
        "segment.max_ground_slope_deg",
        "segment.ground_thickness_m",
        "segment.ground_sector_deg",
        "segment.link_distance_m",
        "segment.link_distance_per_m",
        "segment.min_points",
        "segment.min_height_m",
        "segment.max_height_m",
        "segment.max_floor_gap_m",
        "segment.max_length_m",
        "segment.min_footprint_m",
        "segment.plausible_floor_gap_m",
        "segment.plausible_min_height_m",
        "segment.road_user_max_height_m",
        "segment.resplit_factor",
        "roi.margin_px",
        "roi.margin_ratio",
        "roi.top_margin_ratio",
        "regions.small_height_px",
        "regions.upscale",
        "regions.large_height_px",
        "regions.downscale",
        "regions.pixel_budget",
        "regions.min_side_px",
        "regions.run_overhead_px",
        "regions.cut_edge_px",
        "regions.cut_score_factor",
        "fuse.gate_iou",
        "fuse.gate_ios",
        "fuse.cover",
        "fuse.cyclist_min_length_m",
        "fuse.complete_boxes",
        "limits.max_points",
        "limits.max_image_pixels",
    ];

    /// Sets one parameter from text, e.g. `("regions.pixel_budget", "0.5")`.
    pub fn set(&mut self, key: &str, value: &str) -> Result<()> {
        let bad = || Error::invalid(key, format!("cannot parse {value:?}"));
        let f = || {
            value
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(bad)
        };
        let u = || value.parse::<u64>().map_err(|_| bad());
        let (s, r, g, fu) = (
            &mut self.segment,
            &mut self.roi,
            &mut self.regions,
            &mut self.fuse,
        );
        match key {
            "segment.sensor_height_m" => s.sensor_height_m = f()?,
            "segment.min_range_m" => s.min_range_m = f()?,
            "segment.max_range_m" => s.max_range_m = f()?,
            "segment.max_ground_slope_deg" => s.max_ground_slope_deg = f()?,
            "segment.ground_thickness_m" => s.ground_thickness_m = f()?,
            "segment.ground_sector_deg" => s.ground_sector_deg = f()?,
            "segment.link_distance_m" => s.link_distance_m = f()?,
            "segment.link_distance_per_m" => s.link_distance_per_m = f()?,
            "segment.min_points" => s.min_points = u()? as usize,
            "segment.min_height_m" => s.min_height_m = f()?,
            "segment.max_height_m" => s.max_height_m = f()?,
            "segment.max_floor_gap_m" => s.max_floor_gap_m = f()?,
            "segment.max_length_m" => s.max_length_m = f()?,
            "segment.min_footprint_m" => s.min_footprint_m = f()?,
            "segment.plausible_floor_gap_m" => s.plausible_floor_gap_m = f()?,
            "segment.plausible_min_height_m" => s.plausible_min_height_m = f()?,
            "segment.road_user_max_height_m" => s.road_user_max_height_m = f()?,
            "segment.resplit_factor" => s.resplit_factor = f()?,
            "roi.margin_px" => r.margin_px = f()?,
            "roi.margin_ratio" => r.margin_ratio = f()?,
            "roi.top_margin_ratio" => r.top_margin_ratio = f()?,
            "regions.small_height_px" => g.small_height_px = f()?,
            "regions.upscale" => g.upscale = f()?,
            "regions.large_height_px" => g.large_height_px = f()?,
            "regions.downscale" => g.downscale = f()?,
            "regions.pixel_budget" => g.pixel_budget = f()?,
            "regions.min_side_px" => g.min_side_px = f()?,
            "regions.run_overhead_px" => g.run_overhead_px = f()?,
            "regions.cut_edge_px" => g.cut_edge_px = f()?,
            "regions.cut_score_factor" => g.cut_score_factor = f()?,
            "fuse.gate_iou" => fu.gate_iou = f()?,
            "fuse.gate_ios" => fu.gate_ios = f()?,
            "fuse.cover" => fu.cover = f()?,
            "fuse.cyclist_min_length_m" => fu.cyclist_min_length_m = f()?,
            "fuse.complete_boxes" => fu.complete_boxes = value.parse().map_err(|_| bad())?,
            "limits.max_points" => self.limits.max_points = u()? as usize,
            "limits.max_image_pixels" => self.limits.max_image_pixels = u()?,
            _ => {
                return Err(Error::invalid(
                    "set",
                    format!(
                        "unknown parameter {key:?}; known: {}",
                        Config::KEYS.join(", ")
                    ),
                ))
            }
        }
        Ok(())
    }

    /// Applies `NAME=VALUE` settings in order.
    pub fn apply(&mut self, settings: &[String]) -> Result<()> {
        for s in settings {
            let (k, v) = s
                .split_once('=')
                .ok_or_else(|| Error::invalid("set", format!("{s:?} is not NAME=VALUE")))?;
            self.set(k.trim(), v.trim())?;
        }
        Ok(())
    }
}
