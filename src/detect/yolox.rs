//! YOLOX on ONNX Runtime (`ort`, loaded dynamically).
//!
//! The model file is checked (sha256 recorded, the input `images` and output `output` must be
//! there) and its fixed 416x416 input dims are rewritten to symbolic height x width before the
//! session is built, so every region runs at its own size without a second model.

use super::{onnx_edit, Detector, RawDetection, TensorShape};
use crate::api::{Box2, CocoClass};
use crate::error::{Error, Result};
use ort::session::{builder::GraphOptimizationLevel, RunOptions, Session};
use ort::value::TensorRef;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

pub const INPUT: &str = "images";
pub const OUTPUT: &str = "output";
const STRIDES: [usize; 3] = [8, 16, 32];
const N_CLASSES: usize = 80;
const ROW: usize = 5 + N_CLASSES;

static ENV: OnceLock<std::result::Result<(PathBuf, ort::environment::Environment), String>> =
    OnceLock::new();

/// The one ONNX Runtime environment of this process, created from the library at `lib`.
pub fn environment(lib: &Path) -> Result<&'static ort::environment::Environment> {
    let got = ENV.get_or_init(|| {
        if !lib.is_file() {
            return Err(format!(
                "ONNX Runtime library not found at {} (run scripts/setup.sh, or set ORT_DYLIB_PATH)",
                lib.display()
            ));
        }
        let builder = ort::init_from(lib)
            .map_err(|e| format!("cannot load ONNX Runtime from {}: {e}", lib.display()))?;
        let env = builder
            .with_name("ryolo")
            .with_telemetry(false)
            .build()
            .map_err(|e| format!("cannot create the ONNX Runtime environment: {e}"))?;
        Ok((lib.to_path_buf(), env))
    });
    match got {
        Ok((_, env)) => Ok(env),
        Err(e) => Err(Error::setup(e.clone())),
    }
}

/// Where to find things when nothing is configured: what `scripts/setup.sh` writes.
pub fn default_ort_lib() -> PathBuf {
    std::env::var_os("ORT_DYLIB_PATH")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(".local/lib/libonnxruntime.so"))
}

pub fn default_model() -> PathBuf {
    std::env::var_os("RYOLO_MODEL")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(".local/models/yolox_nano.onnx"))
}

#[derive(Debug, Clone)]
pub struct YoloxConfig {
    pub model: PathBuf,
    pub ort_lib: PathBuf,
    /// Threads ONNX Runtime uses inside one inference.
    pub intra_threads: usize,
    /// What ONNX Runtime's CPU memory arena keeps between runs.
    pub arena: Arena,
}

/// Inputs up to this many tensor pixels are the usual sizes (KITTI's whole frame padded to the
/// stride, 1248 x 384): `Arena::Large` keeps the arena after them.
pub const USUAL_MAX_PIXELS: usize = 1248 * 384;

/// ONNX Runtime's CPU memory arena.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Arena {
    /// Kept after inputs of the usual sizes (up to `USUAL_MAX_PIXELS`), shrunk back after a
    /// larger one and when the worker goes idle (`Detector::release_memory`): traffic reuses
    /// it, and neither one large input nor a burst pins its peak for the life of the worker.
    #[default]
    Large,
    /// Kept, and shrunk back after every run.
    Shrink,
    /// No arena: every run allocates from the system.
    Off,
    /// Kept whole: fastest reuse, but a worker keeps the peak of its largest input.
    Keep,
}

impl std::str::FromStr for Arena {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Arena, String> {
        match s {
            "large" => Ok(Arena::Large),
            "shrink" => Ok(Arena::Shrink),
            "off" => Ok(Arena::Off),
            "keep" => Ok(Arena::Keep),
            o => Err(format!("arena {o:?}: expected large, shrink, off or keep")),
        }
    }
}

impl Default for YoloxConfig {
    fn default() -> Self {
        YoloxConfig {
            model: default_model(),
            ort_lib: default_ort_lib(),
            intra_threads: 1,
            arena: Arena::default(),
        }
    }
}

pub struct Yolox {
    session: Session,
    name: String,
    sha256: String,
    /// Run options that keep the arena, and ones that shrink it at the end of the run.
    run_options: RunOptions,
    shrink_options: RunOptions,
    arena: Arena,
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The model file's bytes as an ORT-loadable graph with symbolic input and output sizes, and
/// the file's SHA-256.
fn read_model(cfg: &YoloxConfig) -> Result<(Vec<u8>, String)> {
    let bytes = std::fs::read(&cfg.model).map_err(|e| {
        Error::setup_from(
            format!(
                "cannot read model {} (run scripts/setup.sh, or set RYOLO_MODEL)",
                cfg.model.display()
            ),
            e,
        )
    })?;
    let edited = onnx_edit::make_dims_symbolic(
        &bytes,
        &[(INPUT, &[(2, "height"), (3, "width")])],
        &[(OUTPUT, &[(1, "cells")])],
    )
    .map_err(|e| {
        Error::setup(format!(
            "model {} is not a YOLOX ONNX export with input `{INPUT}` and output `{OUTPUT}`: {}",
            cfg.model.display(),
            e.0
        ))
    })?;
    Ok((edited, sha256_hex(&bytes)))
}

fn session(
    env: &'static ort::environment::Environment,
    cfg: &YoloxConfig,
    graph: &[u8],
) -> Result<Session> {
    let model = cfg.model.display().to_string();
    let setup = |e: ort::Error| Error::setup_from(format!("model {model}"), e);
    Session::builder(env)
        .map_err(setup)?
        .with_optimization_level(GraphOptimizationLevel::Level3)
        .map_err(|e| setup(e.into()))?
        .with_intra_threads(cfg.intra_threads.max(1))
        .map_err(|e| setup(e.into()))?
        // The declared output shape stays 3549 cells; ORT would warn on every other size.
        .with_log_level(ort::logging::LogLevel::Error)
        .map_err(|e| setup(e.into()))?
        // Workers share the cores: a spinning thread pool would steal them from each other.
        .with_intra_op_spinning(false)
        .map_err(|e| setup(e.into()))?
        .with_memory_pattern(cfg.arena != Arena::Off)
        .map_err(|e| setup(e.into()))?
        .with_execution_providers([ort::ep::CPU::default()
            .with_arena_allocator(cfg.arena != Arena::Off)
            .build()])
        .map_err(|e| setup(e.into()))?
        .commit_from_memory(graph)
        .map_err(setup)
}

impl Yolox {
    pub fn load(cfg: &YoloxConfig) -> Result<Yolox> {
        let env = environment(&cfg.ort_lib)?;
        let (graph, sha256) = read_model(cfg)?;
        let session = session(env, cfg, &graph)?;
        let model = cfg.model.display().to_string();
        let setup = |e: ort::Error| Error::setup_from(format!("model {model}"), e);
        let name = cfg
            .model
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "yolox".into());
        let run_options = RunOptions::new().map_err(setup)?;
        let mut shrink_options = RunOptions::new().map_err(setup)?;
        shrink_options
            .set("memory.enable_memory_arena_shrinkage", "cpu:0")
            .map_err(setup)?;
        let mut me = Yolox {
            session,
            name,
            sha256,
            run_options,
            shrink_options,
            arena: cfg.arena,
        };
        // One small run proves the graph works at a non-native size, and warms it up.
        let probe = vec![114.0f32; 3 * 64 * 96];
        let probe_shape = TensorShape {
            width: 96,
            height: 64,
        };
        me.infer(&probe, probe_shape, 1.1)
            .map_err(|e| Error::Setup {
                message: format!("model {model}: warm-up run failed"),
                source: Some(Box::new(e)),
            })?;
        Ok(me)
    }
}

impl Detector for Yolox {
    fn name(&self) -> &str {
        &self.name
    }
    fn sha256(&self) -> &str {
        &self.sha256
    }

    fn infer(
        &mut self,
        chw: &[f32],
        shape: TensorShape,
        score_threshold: f32,
    ) -> Result<Vec<RawDetection>> {
        let TensorShape { width, height } = shape;
        if height % 32 != 0 || width % 32 != 0 || chw.len() != 3 * height * width {
            return Err(Error::detector(format!(
                "input {width}x{height} ({} values) is not 3 x multiples of 32",
                chw.len()
            )));
        }
        let input = TensorRef::from_array_view(([1usize, 3, height, width], chw))
            .map_err(|e| Error::detector_from("input tensor", e))?;
        let shrink = match self.arena {
            Arena::Shrink => true,
            Arena::Large => width * height > USUAL_MAX_PIXELS,
            Arena::Off | Arena::Keep => false,
        };
        let options = if shrink {
            &self.shrink_options
        } else {
            &self.run_options
        };
        let outputs = self
            .session
            .run_with_options(ort::inputs![INPUT => input], options)
            .map_err(|e| Error::detector_from("inference", e))?;
        let (out_shape, data) = outputs[OUTPUT]
            .try_extract_tensor::<f32>()
            .map_err(|e| Error::detector_from("output tensor", e))?;
        let cells: usize = STRIDES.iter().map(|s| (height / s) * (width / s)).sum();
        if data.len() != cells * ROW {
            return Err(Error::detector(format!(
                "output shape {out_shape:?}: expected [1, {cells}, {ROW}]"
            )));
        }
        Ok(decode(data, height, width, score_threshold))
    }

    /// With `Arena::Large`, a run on the smallest input with shrinkage on: ONNX Runtime shrinks
    /// its arena only at the end of a run, and an idle worker need not hold the arena of the
    /// last burst.
    fn release_memory(&mut self) {
        if self.arena != Arena::Large {
            return;
        }
        let probe = vec![114.0f32; 3 * 32 * 32];
        if let Ok(input) = TensorRef::from_array_view(([1usize, 3, 32, 32], &probe[..])) {
            let _ = self
                .session
                .run_with_options(ort::inputs![INPUT => input], &self.shrink_options);
        }
    }
}

/// YOLOX head decoding: per cell `cx = (dx + gx)·s, cy = (dy + gy)·s, w = e^lw·s, h = e^lh·s`;
/// score = objectness x best class probability (both already sigmoided in this export).
pub fn decode(
    data: &[f32],
    height: usize,
    width: usize,
    score_threshold: f32,
) -> Vec<RawDetection> {
    let mut out = Vec::new();
    let mut row = 0usize;
    for s in STRIDES {
        let (gh, gw) = (height / s, width / s);
        let sf = s as f32;
        for gy in 0..gh {
            for gx in 0..gw {
                let r = &data[row * ROW..(row + 1) * ROW];
                row += 1;
                let obj = r[4];
                // The score can only be lower than the objectness: skip the class scan.
                if obj < score_threshold {
                    continue;
                }
                let (coco, cls) =
                    r[5..]
                        .iter()
                        .enumerate()
                        .fold((0, f32::MIN), |b, (i, &v)| if v > b.1 { (i, v) } else { b });
                let score = obj * cls;
                if score < score_threshold {
                    continue;
                }
                let cx = (r[0] + gx as f32) * sf;
                let cy = (r[1] + gy as f32) * sf;
                let w = r[2].exp() * sf;
                let h = r[3].exp() * sf;
                out.push(RawDetection {
                    bbox: Box2::new(cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0),
                    score,
                    coco: CocoClass(coco as u8),
                });
            }
        }
    }
    out
}
