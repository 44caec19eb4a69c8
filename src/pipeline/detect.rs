//! The detection stage: the detector on each region (and the flip pass), detections mapped
//! back to the image, the second looks at what a region's edge cut, NMS.

use super::{timed, Deadline, Pipeline};
use crate::api::{Box2, Class, Options, Timings};
use crate::detect::{nms, pool_vehicles, RawDetection, TensorShape};
use crate::error::Result;
use crate::frame::Frame;
use crate::roi::pack::{pack, PackLimits, Run};
use crate::roi::second::{second_looks, Cut, SecondLook, SecondLookLimits};
use crate::roi::PlannedRegion;

/// One region's detections in image pixels, each with its score before the cut rule when
/// the region's edge cut it.
type Seen = Vec<(RawDetection, Option<f32>)>;

/// What the detection stage found.
pub(super) struct Detected {
    pub detections: Vec<RawDetection>,
    /// The second looks taken, after the planned regions.
    pub looks: Vec<SecondLook>,
    /// The detector run of each planned region, then of each second look, and its tensor:
    /// packed regions share one.
    pub runs: Vec<(usize, TensorShape)>,
}

impl Pipeline {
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
    /// edge inside the image scored down), then a second look around the road users a region's
    /// edge cut (`roi::second`), then class-aware NMS. Regions of about one height share a run
    /// (`roi::pack`).
    pub(super) fn detect(
        &mut self,
        frame: &Frame,
        regions: &[PlannedRegion],
        opts: &Options,
        deadline: Deadline,
        t: &mut Timings,
    ) -> Result<Detected> {
        let (w, h) = frame.image.dimensions();
        let rp = self.config.detect.clone();
        let limits = self.config.limits;
        let floor = self
            .config
            .fuse
            .detector_floor(opts.gate_enabled(), opts.score_threshold);
        let mut raw: Vec<RawDetection> = Vec::new();
        // For each of `raw`, the cut when a region's edge cut it.
        let mut cut_by: Vec<Option<Cut>> = Vec::new();
        let mut cuts: Vec<Cut> = Vec::new();
        // The road users a region saw uncut, with their region: a cut one of them completes
        // needs no second look.
        let mut whole: Vec<(Box2, usize)> = Vec::new();
        let stride = self.detector.stride();
        let limits_pack = PackLimits {
            gutter: stride,
            max_added_px: if rp.pack_runs {
                self.config.regions.run_overhead_px as usize
            } else {
                0
            },
            // No run wider than the whole image's at scale 1 (`full-native`).
            max_width: PlannedRegion::whole(w, h, stride as u32).tensor.width,
            max_total_px: self.pixel_cap(w, h) as usize,
        };
        // The flip pass mirrors a region's own tensor: such regions run alone.
        let alone = |i: usize| rp.flip && regions[i].scale >= rp.flip_min_scale;
        let mut seen: Vec<(usize, Seen)> = Vec::new();
        let canvases = pack(regions, alone, &limits_pack);
        let mut runs = vec![(0, TensorShape::default()); regions.len()];
        for (run, c) in canvases.iter().enumerate() {
            for &(i, _) in &c.slots {
                runs[i] = (run, c.tensor);
            }
        }
        for c in &canvases {
            if let [(i, _)] = c.slots[..] {
                seen.push((
                    i,
                    self.look(frame, &regions[i], regions, opts, floor, deadline, t)?,
                ));
            } else {
                seen.extend(self.look_packed(frame, c, regions, floor, deadline, t)?);
            }
        }
        seen.sort_by_key(|s| s.0);
        for (i, found) in seen {
            for (d, cut) in found {
                let road_user = matches!(
                    d.class(),
                    Class::Car | Class::Truck | Class::Pedestrian | Class::Cyclist
                );
                let cut = cut.map(|score| Cut {
                    bbox: d.bbox,
                    score,
                    region: i,
                });
                let score = cut.map_or(d.score, |c| c.score);
                if road_user && score >= rp.second_look_min_score {
                    match cut {
                        Some(c) => cuts.push(c),
                        None => whole.push((d.bbox, i)),
                    }
                }
                cut_by.push(cut);
                raw.push(d);
            }
        }
        // Gutters and padding count against the cap as the regions do.
        let used = canvases.iter().map(|c| c.tensor.pixels() as u64).sum();
        let looks = self.second_looks(&cuts, &whole, regions, used, (w, h));
        runs.extend(
            looks
                .iter()
                .enumerate()
                .map(|(k, (l, _))| (canvases.len() + k, l.tensor)),
        );
        for (l, cut) in &looks {
            for (d, _) in self.look(frame, l, regions, opts, floor, deadline, t)? {
                if cut.completed_by(&d.bbox, regions) {
                    cut_by.push(None);
                    raw.push(d);
                }
            }
        }
        let kept = timed(&mut t.postprocess, || {
            if rp.completed_cut_cover > 0.0 {
                let bar = (rp.completed_cut_cover, rp.completed_cut_score_ratio);
                raw = drop_completed_cuts(raw, &cut_by, regions, bar);
            }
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
        Ok(Detected {
            detections: kept,
            looks,
            runs,
        })
    }

    /// The second looks for `cuts`, within the pixels the frame has left under
    /// `regions.max_share` of the whole image and `limits.max_detector_pixels` after the runs
    /// that took `used` pixels.
    fn second_looks(
        &self,
        cuts: &[Cut],
        whole: &[(Box2, usize)],
        regions: &[PlannedRegion],
        used: u64,
        (w, h): (u32, u32),
    ) -> Vec<SecondLook> {
        let rp = &self.config.detect;
        if cuts.is_empty() || rp.second_look_runs == 0 {
            return Vec::new();
        }
        let stride = self.detector.stride() as u32;
        let limits = SecondLookLimits {
            runs: rp.second_look_runs as usize,
            max_px: rp.second_look_max_px as usize,
            budget_px: self.pixel_cap(w, h).saturating_sub(used),
            edge_px: rp.cut_edge_px,
        };
        second_looks(cuts, whole, regions, (w, h), stride, &limits)
    }

    /// The frame's detector pixel cap: `limits.max_detector_pixels`, and `regions.max_share` of
    /// the whole image's tensor at scale 1.
    fn pixel_cap(&self, w: u32, h: u32) -> u64 {
        let cap = self.config.limits.max_detector_pixels;
        let share = self.config.regions.max_share;
        if share > 0.0 {
            let stride = self.detector.stride() as u32;
            let whole = PlannedRegion::whole(w, h, stride).pixels() as f32;
            cap.min((share * whole) as u64)
        } else {
            cap
        }
    }

    /// The detector on one region: its detections in image pixels, each with its score before
    /// the cut rule when the region's edge cut it. A detection a finer region holds whole is
    /// left to that region.
    #[allow(clippy::too_many_arguments)]
    fn look(
        &mut self,
        frame: &Frame,
        r: &PlannedRegion,
        regions: &[PlannedRegion],
        opts: &Options,
        floor: f32,
        deadline: Deadline,
        t: &mut Timings,
    ) -> Result<Vec<(RawDetection, Option<f32>)>> {
        let (w, h) = frame.image.dimensions();
        let rp = self.config.detect.clone();
        deadline.check("detection")?;
        let crop = r.crop();
        timed(&mut t.preprocess, || self.pre.fill(&frame.image, &crop));
        let mut found = timed(&mut t.inference, || {
            self.detector.infer(&self.pre.tensor, r.tensor, floor)
        })?;
        if rp.flip && r.scale >= rp.flip_min_scale {
            found = self.flip_pass(found, &crop, opts, floor, deadline, t)?;
        }
        Ok(timed(&mut t.postprocess, || {
            self.read_back(found, r, regions, (w, h), floor)
        }))
    }

    /// The detector once on the canvas `c` of several regions (`roi::pack`): each region's
    /// detections as `look` gives them, with its index.
    fn look_packed(
        &mut self,
        frame: &Frame,
        c: &Run,
        regions: &[PlannedRegion],
        floor: f32,
        deadline: Deadline,
        t: &mut Timings,
    ) -> Result<Vec<(usize, Seen)>> {
        let (w, h) = frame.image.dimensions();
        deadline.check("detection")?;
        timed(&mut t.preprocess, || {
            self.pre.canvas(c.tensor);
            for &(i, x) in &c.slots {
                self.pre
                    .paste(&frame.image, &regions[i].crop(), c.tensor, x);
            }
        });
        let found = timed(&mut t.inference, || {
            self.detector.infer(&self.pre.tensor, c.tensor, floor)
        })?;
        Ok(timed(&mut t.postprocess, || {
            let mut by_slot: Vec<Vec<RawDetection>> = vec![Vec::new(); c.slots.len()];
            for d in found {
                if let Some((k, bbox)) = c.slot_of(&d.bbox, regions) {
                    by_slot[k].push(RawDetection { bbox, ..d });
                }
            }
            c.slots
                .iter()
                .zip(by_slot)
                .map(|(&(i, _), found)| {
                    (
                        i,
                        self.read_back(found, &regions[i], regions, (w, h), floor),
                    )
                })
                .collect()
        }))
    }

    /// A region's detections (in its tensor's pixels) in image pixels, each with its score
    /// before the cut rule when the region's edge cut it. A detection a finer region holds
    /// whole is left to that region.
    fn read_back(
        &self,
        found: Vec<RawDetection>,
        r: &PlannedRegion,
        regions: &[PlannedRegion],
        (w, h): (u32, u32),
        floor: f32,
    ) -> Vec<(RawDetection, Option<f32>)> {
        let rp = &self.config.detect;
        found
            .into_iter()
            .filter_map(|d| {
                let bbox = r.to_image(&d.bbox).clip(w, h);
                // Where a finer region saw the whole box, its own detections stand.
                if regions.iter().any(|o| o.scale > r.scale && o.holds(&bbox)) {
                    return None;
                }
                let cut = r.cuts(&bbox, w, h, rp.cut_edge_px).then_some(d.score);
                let score = d.score
                    * if cut.is_some() {
                        rp.cut_score_factor
                    } else {
                        1.0
                    };
                (score >= floor).then_some((RawDetection { bbox, score, ..d }, cut))
            })
            .collect()
    }
}

/// `raw` without each box a region's edge cut (`cut_by`) that an uncut box of its COCO class
/// completes (`Cut::completed_at`, `cover` of the cut box inside it), scored at least `ratio`
/// times the cut box before the cut rule: another look saw that object whole
/// (`detect.completed_cut_cover`, `completed_cut_score_ratio`). Only uncut boxes complete
/// others, so two parts of one object never drop each other.
fn drop_completed_cuts(
    raw: Vec<RawDetection>,
    cut_by: &[Option<Cut>],
    regions: &[PlannedRegion],
    (cover, ratio): (f32, f32),
) -> Vec<RawDetection> {
    let completed = |d: &RawDetection, cut: &Cut| {
        raw.iter().zip(cut_by).any(|(o, o_cut)| {
            o_cut.is_none()
                && o.coco == d.coco
                && o.score >= ratio * cut.score
                && cut.completed_at(&o.bbox, regions, cover)
        })
    };
    let keep: Vec<bool> = raw
        .iter()
        .zip(cut_by)
        .map(|(d, cut)| cut.as_ref().is_none_or(|cut| !completed(d, cut)))
        .collect();
    raw.into_iter()
        .zip(keep)
        .filter_map(|(d, k)| k.then_some(d))
        .collect()
}

#[cfg(test)]
#[path = "detect_tests.rs"]
mod tests;
