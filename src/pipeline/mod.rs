//! The stages in order, with timings. Plain synchronous code: no async, no server types.

use crate::api::{
    self, Class, DetectResult, ImageSize, Mode, ModelInfo, Options, Region, Roi, Timings,
};
use crate::detect::preprocess::Preprocessor;
use crate::detect::yolox::{Yolox, YoloxConfig};
use crate::detect::{nms, pool_vehicles, Detector, RawDetection};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::fuse::{fuse, FuseInput, Fused};
use crate::project::with_margin;
use crate::roi::{plan, Canvas, PlannedRegion, RoiInput};
use crate::segment::{self, Segmentation};
use std::time::Instant;

mod config;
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
        let regions = timed(&mut t.regions, || self.plan(&seg, opts, w, h));
        deadline.check("regions")?;
        let detections = self.detect(frame, &regions, opts, deadline, &mut t)?;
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
            regions: regions.iter().map(region).collect(),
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
            n_points: frame.points.len(),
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
    fn plan(&self, seg: &Segmentation, opts: &Options, w: u32, h: u32) -> Vec<PlannedRegion> {
        let stride = self.detector.stride() as u32;
        let regions = self.plan_uncapped(seg, opts, w, h);
        crate::roi::fit(regions, self.config.limits.max_detector_pixels, stride)
    }

    fn plan_uncapped(
        &self,
        seg: &Segmentation,
        opts: &Options,
        w: u32,
        h: u32,
    ) -> Vec<PlannedRegion> {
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
                    })
                    .collect();
                let canvas = Canvas {
                    width: w,
                    height: h,
                    stride: self.detector.stride() as u32,
                };
                plan(&inputs, &canvas, opts.max_regions, &self.config.regions)
            }
            Mode::Full => vec![PlannedRegion::letterbox(w, h, self.detector.native_input())],
            Mode::FullNative => vec![PlannedRegion::whole(w, h, self.detector.stride() as u32)],
        }
    }

    /// The detector again on the mirrored tensor of `crop`; each pass's detections after NMS
    /// merged with `found` by weighted box fusion (tensor pixels).
    fn flip_pass(
        &mut self,
        found: Vec<RawDetection>,
        crop: &crate::detect::preprocess::Crop,
        opts: &Options,
        floor: f32,
        deadline: Deadline,
        t: &mut Timings,
    ) -> Result<Vec<RawDetection>> {
        deadline.check("detection")?;
        timed(&mut t.preprocess, || self.pre.mirror(crop));
        let mirrored = timed(&mut t.inference, || {
            self.detector.infer(&self.pre.tensor, crop.tensor, floor)
        })?;
        Ok(timed(&mut t.postprocess, || {
            let unmirrored = mirrored
                .into_iter()
                .map(|d| RawDetection {
                    bbox: crop.unmirrored(&d.bbox),
                    ..d
                })
                .collect();
            let passes = [
                nms(found, opts.nms_threshold),
                nms(unmirrored, opts.nms_threshold),
            ];
            crate::detect::weighted_box_fusion(&passes, self.config.detect.wbf_iou)
        }))
    }

    /// The detector on each region, detections mapped back to the image (a detection at a crop
    /// edge inside the image scored down), then class-aware NMS.
    fn detect(
        &mut self,
        frame: &Frame,
        regions: &[PlannedRegion],
        opts: &Options,
        deadline: Deadline,
        t: &mut Timings,
    ) -> Result<Vec<RawDetection>> {
        let (w, h) = frame.image.dimensions();
        let rp = self.config.detect.clone();
        let limits = self.config.limits;
        let floor = self
            .config
            .fuse
            .detector_floor(opts.gate_enabled(), opts.score_threshold);
        let mut raw: Vec<RawDetection> = Vec::new();
        for r in regions {
            deadline.check("detection")?;
            let crop = r.crop();
            timed(&mut t.preprocess, || self.pre.fill(&frame.image, &crop));
            let mut found = timed(&mut t.inference, || {
                self.detector.infer(&self.pre.tensor, r.tensor, floor)
            })?;
            if rp.flip && r.scale >= rp.flip_min_scale {
                found = self.flip_pass(found, &crop, opts, floor, deadline, t)?;
            }
            timed(&mut t.postprocess, || {
                raw.extend(found.into_iter().filter_map(|d| {
                    let bbox = r.to_image(&d.bbox).clip(w, h);
                    // Where a finer region saw the whole box, its own detections stand.
                    if regions.iter().any(|o| o.scale > r.scale && o.holds(&bbox)) {
                        return None;
                    }
                    let mut score = d.score;
                    if r.cuts(&bbox, w, h, rp.cut_edge_px) {
                        score *= rp.cut_score_factor;
                    }
                    (score >= floor).then_some(RawDetection { bbox, score, ..d })
                }))
            });
        }
        let kept = timed(&mut t.postprocess, || {
            if raw.len() > limits.max_candidates {
                let k = limits.max_candidates;
                raw.select_nth_unstable_by(k, |a, b| b.score.total_cmp(&a.score));
                raw.truncate(k);
            }
            let mut kept = pool_vehicles(nms(raw, opts.nms_threshold), rp.vehicle_pool_iou);
            kept.retain(|d| d.bbox.is_proper());
            kept.truncate(limits.max_detections);
            kept
        });
        t.detection = t.preprocess + t.inference + t.postprocess;
        Ok(kept)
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

fn region(r: &PlannedRegion) -> Region {
    Region {
        box_2d: r.crop_box(),
        scale: r.scale,
        input: [r.tensor.width as u32, r.tensor.height as u32],
        look: r.look,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::Box2;

    /// Where a 2x region holds a 0.5x region's detection whole, the finer look stands; the
    /// coarse region's detection elsewhere is kept.
    #[test]
    fn a_coarser_regions_detection_inside_a_finer_region_is_dropped() {
        let frame = Frame {
            points: crate::frame::PointCloud::from_points(vec![]),
            image: image::RgbImage::new(1242, 375),
            calib: crate::segment::synthetic::camera(),
        };
        let fine = PlannedRegion::new(320, 128, 480, 256, 2.0, 32);
        let coarse = PlannedRegion::new(0, 0, 1242, 375, 0.5, 32);
        // The same two boxes, in tensor pixels, from each region.
        let car = |x1, y1, x2, y2| RawDetection {
            bbox: Box2::new(x1, y1, x2, y2),
            score: 0.9,
            coco: crate::class::CocoClass::CAR,
        };
        let two = vec![car(200.0, 80.0, 220.0, 100.0), car(10.0, 10.0, 30.0, 30.0)];
        let mut p = Pipeline::new(Box::new(crate::detect::Canned(two)), Config::default());
        let mut t = Timings::default();
        let opts = Options::default();
        let dets = p
            .detect(&frame, &[coarse, fine], &opts, Deadline::NONE, &mut t)
            .unwrap();
        let mut boxes: Vec<[f32; 4]> = dets.iter().map(|d| d.bbox.to_array()).collect();
        boxes.sort_by(|a, b| a[0].total_cmp(&b[0]));
        // By hand: image = tensor / scale + origin. Coarse: (200, 80, 220, 100) -> (400, 160,
        // 440, 200), inside the fine crop (320-480 x 128-256): dropped; (10, 10, 30, 30) ->
        // (20, 20, 60, 60), outside it: kept. Fine: (420, 168, 430, 178), (325, 133, 335, 143).
        assert_eq!(
            boxes,
            [
                [20.0, 20.0, 60.0, 60.0],
                [325.0, 133.0, 335.0, 143.0],
                [420.0, 168.0, 430.0, 178.0]
            ]
        );
    }
}
