//! The stages in order, with timings. Plain synchronous code: no async, no server types.

use crate::api::{
    self, Class, DetectResult, ImageSize, Mode, ModelInfo, Options, Region, Roi, Timings,
};
use crate::detect::preprocess::Preprocessor;
use crate::detect::yolox::{Yolox, YoloxConfig};
use crate::detect::{Detector, RawDetection, TensorShape};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::fuse::{fuse, FuseInput, Fused};
use crate::project::with_margin;
use crate::roi::{plan_capped, with_far_band, Canvas, FarBand, PlannedRegion, RoiInput};
use crate::segment::{self, Segmentation};
use std::time::Instant;

mod config;
mod detect;
pub use config::{Config, Param};

/// The largest `regions.upscale` or `downscale`: a crop resized past it would not fit a tensor
/// (and `limits.max_detector_pixels` shrinks any region set back anyway).
pub const MAX_REGION_SCALE: f32 = 16.0;

/// The result plus what rendering and evaluation need beyond it.
pub struct Output {
    pub result: DetectResult,
    /// One label per input point (always computed; copied into the result when asked for).
    pub labels: Vec<Class>,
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

/// When a run must stop: the caller's deadline, checked between the stages and before each
/// detector run (every stage's cost is bounded by `Limits`, so none runs long past it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Deadline(pub Option<Instant>);

impl Deadline {
    pub const NONE: Deadline = Deadline(None);

    /// `Error::Deadline` naming `stage` once the deadline has passed.
    pub fn check(&self, stage: &'static str) -> Result<()> {
        match self.0 {
            Some(d) if Instant::now() >= d => Err(Error::Deadline { stage }),
            _ => Ok(()),
        }
    }
}

/// Runs `f`, adding its milliseconds to `slot`.
fn timed<T>(slot: &mut f64, f: impl FnOnce() -> T) -> T {
    let t = Instant::now();
    let out = f();
    *slot += ms(t);
    out
}

impl Pipeline {
    /// Gives back what the detector keeps between runs (an idle server worker calls it).
    pub fn release_memory(&mut self) {
        self.detector.release_memory();
    }

    pub fn new(detector: Box<dyn Detector>, config: Config) -> Pipeline {
        Pipeline {
            detector,
            config,
            pre: Preprocessor::default(),
        }
    }

    /// Loads YOLOX from `model` (see `YoloxConfig`) and builds the pipeline.
    pub fn load(model: &YoloxConfig, config: Config) -> Result<Pipeline> {
        config.check()?;
        Ok(Pipeline::new(Box::new(Yolox::load(model)?), config))
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Runs on with `config` from the next frame (the model stays loaded), once it passes
    /// `Config::check`.
    pub fn set_config(&mut self, config: Config) -> Result<()> {
        config.check()?;
        self.config = config;
        Ok(())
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

    /// Runs on a decoded frame until `deadline` and books `decode_ms` into the result's
    /// timings.
    pub fn run_decoded(
        &mut self,
        frame: &Frame,
        decode_ms: f64,
        opts: &Options,
        deadline: Deadline,
    ) -> Result<Output> {
        let mut out = self.run_until(frame, opts, deadline)?;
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
        self.run_decoded(&frame, decode_ms, opts, Deadline::NONE)
    }

    /// Segmentation, ROIs, regions, detection, fusion.
    pub fn run(&mut self, frame: &Frame, opts: &Options) -> Result<Output> {
        self.run_until(frame, opts, Deadline::NONE)
    }

    /// `run`, stopping with `Error::Deadline` once `deadline` passes.
    pub fn run_until(
        &mut self,
        frame: &Frame,
        opts: &Options,
        deadline: Deadline,
    ) -> Result<Output> {
        opts.validate()?;
        self.config.limits.check_options(opts)?;
        frame.check()?;
        let t_all = Instant::now();
        let (w, h) = frame.image.dimensions();
        let mut t = Timings::default();
        let seg = self.segment(frame, &mut t);
        deadline.check("segmentation")?;
        let rois = timed(&mut t.rois, || rois(&seg));
        let regions = timed(&mut t.regions, || self.plan(frame, &seg, opts));
        deadline.check("regions")?;
        let detect::Detected {
            detections,
            looks,
            runs,
        } = self.detect(frame, &regions, opts, deadline, &mut t)?;
        deadline.check("detection")?;
        let fused = timed(&mut t.fusion, || self.fuse(frame, &seg, &detections, opts));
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
                .chain(looks.iter().map(|(l, _)| l))
                .zip(runs)
                .map(|(r, run)| region(r, run))
                .collect(),
            detections: detections
                .iter()
                .filter(|d| d.score >= opts.score_threshold)
                .map(RawDetection::to_api)
                .collect(),
            segmentation: seg.stats.clone(),
            timings_ms: t,
            point_labels: opts
                .point_labels
                .then(|| crate::class::label_bytes(&fused.labels)),
        };
        Ok(Output {
            result,
            labels: fused.labels,
            segmentation: seg,
        })
    }

    fn fuse(
        &self,
        frame: &Frame,
        seg: &Segmentation,
        detections: &[RawDetection],
        opts: &Options,
    ) -> Fused {
        let (width, height) = frame.image.dimensions();
        let input = FuseInput {
            detections,
            seg,
            calib: &frame.calib,
            scan: &frame.points.points,
            gate: opts.gate_enabled(),
            score_threshold: opts.score_threshold,
            image: ImageSize { width, height },
            min_points: self.config.segment.min_points,
        };
        fuse(&input, &self.config.fuse)
    }

    fn segment(&self, frame: &Frame, t: &mut Timings) -> Segmentation {
        let (w, h) = frame.image.dimensions();
        let p = &self.config.segment;
        let mut seg = segment::segment(&frame.points.points, &frame.calib, w, h, p);
        seg.keep_nearest(self.config.limits.max_clusters);
        t.fov = seg.times.fov;
        t.rings = seg.times.rings;
        t.ground = seg.times.ground;
        t.clusters = seg.times.clusters;
        t.segmentation = t.fov + t.rings + t.ground + t.clusters;
        seg
    }

    /// Where the detector looks in `mode`, within `limits.max_detector_pixels`.
    fn plan(&self, frame: &Frame, seg: &Segmentation, opts: &Options) -> Vec<PlannedRegion> {
        let stride = self.detector.stride() as u32;
        let regions = self.plan_uncapped(frame, seg, opts);
        crate::roi::fit(regions, self.config.limits.max_detector_pixels, stride)
    }

    fn plan_uncapped(
        &self,
        frame: &Frame,
        seg: &Segmentation,
        opts: &Options,
    ) -> Vec<PlannedRegion> {
        let (w, h) = frame.image.dimensions();
        match opts.mode {
            Mode::Ryolo => {
                let sp = &self.config.segment;
                let inputs: Vec<RoiInput> = seg
                    .clusters
                    .iter()
                    .take(self.config.limits.max_rois)
                    .map(|c| RoiInput {
                        ctx: with_margin(&c.image_box, &self.config.roi, w, h),
                        height: c.image_box.height(),
                        priority: c.priority(sp),
                        footprint_m: c.footprint_diagonal(),
                    })
                    .collect();
                let canvas = Canvas {
                    width: w,
                    height: h,
                    stride: self.detector.stride() as u32,
                };
                let rp = &self.config.regions;
                let (regions, capped) = plan_capped(&inputs, &canvas, opts.max_regions, rp);
                let rows = frame.calib.image_rows();
                let band = FarBand::of(seg, &rows, (w, h), rp, sp);
                with_far_band(regions, capped, band.as_ref(), &canvas, rp)
            }
            Mode::Full => vec![PlannedRegion::letterbox(w, h, self.detector.native_input())],
            Mode::FullNative => vec![PlannedRegion::whole(w, h, self.detector.stride() as u32)],
        }
    }
}

/// One ROI per kept cluster, in cluster order.
fn rois(seg: &Segmentation) -> Vec<Roi> {
    seg.clusters
        .iter()
        .enumerate()
        .map(|(i, c)| Roi {
            cluster: i as u32,
            box_2d: c.image_box,
            num_points: c.points.len() as u32,
            distance_m: c.distance,
        })
        .collect()
}

fn region(r: &PlannedRegion, (run, tensor): (usize, TensorShape)) -> Region {
    Region {
        box_2d: r.crop_box(),
        scale: r.scale,
        input: [r.tensor.width as u32, r.tensor.height as u32],
        look: r.look,
        run: run as u32,
        run_input: [tensor.width as u32, tensor.height as u32],
    }
}
