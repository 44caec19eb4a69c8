//! What the fold studies share: `EXAMPLE a|b [NAME=VALUE ...]` on the shared KITTI frames (the
//! folder `RYOLO_KITTI` or `../shared/data/kitti/training`, the model `RYOLO_MODEL`).
#![allow(dead_code)] // each study uses what it needs
use ryolo::detect::yolox::YoloxConfig;
use ryolo::frame::{Frame, KittiPaths, LabelObject, Limits};
use ryolo::pipeline::{Config, Pipeline};
use std::path::PathBuf;

pub struct Study {
    pub kitti: PathBuf,
    pub ids: Vec<String>,
    pub config: Config,
    pub pipeline: Pipeline,
}

/// The fold named by the first argument, the settings after it, and the pipeline they make.
pub fn study() -> Study {
    let kitti = std::env::var_os("RYOLO_KITTI")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../shared/data/kitti/training"));
    let args: Vec<String> = std::env::args().skip(1).collect();
    let ids = ryolo::eval::fold(args.first().map_or("a", |s| s)).expect("fold a or b");
    let mut config = Config::default();
    config.apply(&args[1..]).expect("settings");
    let pipeline = Pipeline::load(&YoloxConfig::default(), config.clone()).expect("model");
    Study {
        kitti,
        ids,
        config,
        pipeline,
    }
}

impl Study {
    /// One frame and its labels.
    pub fn frame(&self, id: &str) -> (Frame, Vec<LabelObject>) {
        let paths = KittiPaths::new(&self.kitti, id).expect("frame paths");
        let frame = paths.load(&Limits::default()).expect("frame loads");
        (frame, paths.labels().expect("labels"))
    }
}
