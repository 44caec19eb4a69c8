//! Detection's parameters, declared once (`--set detect.NAME=V`): how each region's
//! detections are read back, the flip pass, and the vehicle pooling. The stride is the
//! detector's own (`Detector::stride`), not a parameter.

crate::params! {
    /// Detection parameters.
    pub struct DetectParams {
        /// A detection reaching within this many pixels of a crop edge that lies inside the
        /// image may be an object the crop cut ...
        pub cut_edge_px: f32 = 2.0,
        /// ... and its score is multiplied by this (8 of 9 such detections on the 22 KITTI
        /// frames were false positives).
        pub cut_score_factor: f32 = 0.5,
        /// A road-user detection a fine region's edge cut, scored `second_look_min_score` or
        /// more before that factor, that no other region saw whole, is seen again: a crop
        /// grown past the cut side by the box's own size, at the region's scale; its box of the
        /// whole object joins the others. At most this many such looks a frame (0: none) ...
        pub second_look_runs: u32 = 1,
        /// ... each at most this many tensor pixels at its region's scale (a larger one is not
        /// taken), all within the frame's pixel cap (`regions.max_share`,
        /// `limits.max_detector_pixels`).
        pub second_look_max_px: u32 = 16384,
        /// The detector's score a cut box needs for a second look (the operating threshold's
        /// default; fixed, so that where the detector looks does not hang on the threshold a
        /// request asks for).
        pub second_look_min_score: f32 = 0.3,
        /// A box a region's edge cut is dropped when a box of its class from another look holds
        /// at least this share of it and reaches past that region's crop: the part of an
        /// object another look saw whole, which NMS keeps when the part is small beside the
        /// whole (0: off) ...
        pub completed_cut_cover: f32 = 0.8,
        /// ... and that box scores at least this times the cut box's score before
        /// `cut_score_factor` (one object seen in two crops scores within a few hundredths; a
        /// part the detector is much surer of may be a car of its own, half hidden behind the
        /// one the bigger box outlines).
        pub completed_cut_score_ratio: f32 = 0.9,
        /// A second detector pass on the mirror image of each region at `flip_min_scale` or
        /// more, the two passes merged by weighted box fusion (off: it helped one fold and hurt
        /// the other, at 1.7x the detector time; README).
        pub flip: bool = false,
        /// The smallest region scale the flip pass runs at (2: only the upscaled far regions).
        pub flip_min_scale: f32 = 0.0,
        /// Regions of about one height share a detector run, side by side on one canvas with
        /// a stride of padding between them (`roi::pack`), where that adds fewer pixels than a
        /// run costs (`regions.run_overhead_px`).
        pub pack_runs: bool = true,
        /// Boxes of the two passes overlapping by more than this IoU are one.
        pub wbf_iou: f32 = 0.55,
        /// A car, truck or bus box overlapping a better-scored box of another of these classes
        /// by at least this IoU is the same vehicle, named twice by the detector: it joins that
        /// box, whose score becomes the chance that either is right (more than 1: off).
        pub vehicle_pool_iou: f32 = 0.7,
    }
}
