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
use crate::roi::{plan, PlannedRegion, RegionParams};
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

    /// Decodes the three parts of a frame bundle (timed as `decode`) and runs the pipeline.
    pub fn run_bytes(
        &mut self,
        points: &[u8],
        image: &[u8],
        calib: &str,
        opts: &Options,
    ) -> Result<Output> {
        let t = Instant::now();
        let frame = Frame::from_bytes(points, image, calib, &self.config.limits)?;
        let decode = ms(t);
        let mut out = self.run(&frame, opts)?;
        out.result.timings_ms.decode = decode;
        out.result.timings_ms.total += decode;
        Ok(out)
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
                let ctx: Vec<[f32; 4]> = boxes
                    .iter()
                    .map(|b| with_margin(*b, &self.config.roi, w, h))
                    .collect();
                let heights: Vec<f32> = boxes.iter().map(|b| b[3] - b[1]).collect();
                plan(&ctx, &heights, w, h, opts.max_regions, &self.config.regions)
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
            raw.extend(found.into_iter().map(|d| RawDetection {
                bbox: clip(place.to_image(d.bbox), w, h),
                ..d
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
