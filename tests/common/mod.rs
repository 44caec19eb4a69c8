//! What the integration tests need from outside the repository: the KITTI frames in
//! `../shared`, the ONNX Runtime library and the model (put in `.local/` by scripts/setup.sh).
//! Missing under CI (`CI=true`): the test fails loudly. Elsewhere: it is skipped with a message.
#![allow(dead_code)]

use std::path::PathBuf;

pub struct Assets {
    pub kitti: PathBuf,
    pub model: PathBuf,
    pub ort_lib: PathBuf,
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn first(cands: &[Option<PathBuf>]) -> Option<PathBuf> {
    cands.iter().flatten().find(|p| p.exists()).cloned()
}

pub fn assets() -> Option<Assets> {
    let env = |k: &str| std::env::var_os(k).map(PathBuf::from);
    let kitti = first(&[
        env("RYOLO_KITTI"),
        Some(root().join("../shared/data/kitti")),
    ]);
    let model = first(&[
        env("RYOLO_MODEL"),
        Some(root().join(".local/models/yolox_nano.onnx")),
        Some(root().join("../shared/models/yolox_nano.onnx")),
    ]);
    let ort_lib = first(&[
        env("ORT_DYLIB_PATH"),
        Some(root().join(".local/lib/libonnxruntime.so")),
    ]);
    match (kitti, model, ort_lib) {
        (Some(kitti), Some(model), Some(ort_lib)) => Some(Assets {
            kitti,
            model,
            ort_lib,
        }),
        (k, m, o) => {
            missing(&format!(
                "test assets missing: kitti={k:?} model={m:?} onnxruntime={o:?} (run scripts/setup.sh; data comes from ../shared)"
            ));
            None
        }
    }
}

/// Something a test needs is missing: under CI (`CI=true`) the test fails with `msg`,
/// elsewhere it says it is skipped (the caller then returns).
pub fn missing(msg: &str) {
    assert!(std::env::var("CI").as_deref() != Ok("true"), "{msg}");
    eprintln!("SKIPPED: {msg}");
}

impl Assets {
    pub fn yolox(&self) -> ryolo::detect::yolox::YoloxConfig {
        ryolo::detect::yolox::YoloxConfig {
            model: self.model.clone(),
            ort_lib: self.ort_lib.clone(),
            intra_threads: 1,
            arena: Default::default(),
        }
    }
    pub fn pipeline(&self) -> ryolo::pipeline::Pipeline {
        ryolo::pipeline::Pipeline::load(&self.yolox(), Default::default()).expect("pipeline loads")
    }
    pub fn paths(&self, id: &str) -> ryolo::frame::KittiPaths {
        ryolo::frame::KittiPaths::new(&self.kitti, id).unwrap()
    }
    pub fn bytes(&self, id: &str) -> (Vec<u8>, Vec<u8>, String) {
        let p = self.paths(id);
        (
            std::fs::read(&p.velodyne).unwrap(),
            std::fs::read(&p.image).unwrap(),
            std::fs::read_to_string(&p.calib).unwrap(),
        )
    }
}

pub fn iou(a: &ryolo::api::Box2, b: &ryolo::api::Box2) -> f32 {
    a.iou(b)
}
