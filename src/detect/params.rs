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
        /// A second detector pass on the mirror image of each region at `flip_min_scale` or
        /// more, the two passes merged by weighted box fusion (off: it helped one fold and hurt
        /// the other, at 1.7x the detector time; README).
        pub flip: bool = false,
        /// The smallest region scale the flip pass runs at (2: only the upscaled far regions).
        pub flip_min_scale: f32 = 0.0,
        /// Boxes of the two passes overlapping by more than this IoU are one.
        pub wbf_iou: f32 = 0.55,
        /// A car, truck or bus box overlapping a better-scored box of another of these classes
        /// by at least this IoU is the same vehicle, named twice by the detector: it joins that
        /// box, whose score becomes the chance that either is right (more than 1: off).
        pub vehicle_pool_iou: f32 = 0.7,
    }
}
