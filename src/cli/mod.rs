//! The command line's subcommands, one module each; `main` only parses and dispatches.

pub mod detect;
pub mod eval;
pub mod health;
pub mod label;
pub mod serve;
pub mod track;

use clap::{Args, Parser, Subcommand};
use ryolo::detect::yolox::{default_model, default_ort_lib, YoloxConfig};
use ryolo::pipeline::Config;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "ryolo",
    version,
    about = "LiDAR-guided R-YOLO: cars, pedestrians and cyclists from a LiDAR scan and a camera image"
)]
pub struct Cli {
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(Subcommand)]
pub enum Cmd {
    /// Run the pipeline on one frame and print the JSON result.
    Detect(detect::DetectArgs),
    /// Evaluate on a labelled KITTI folder: 2D AP, small objects, 3D error, timings per mode.
    Eval(eval::EvalArgs),
    /// Serve the pipeline over HTTP and gRPC.
    Serve(serve::ServeArgs),
    /// Label many frames (a whole drive): KITTI label_2, per-point labels and JSON per frame;
    /// in-process or on ryolo servers; resumable, shardable. Exit 0: all done, 1: some frames
    /// failed (listed in the summary), 2: could not start.
    Label(label::LabelArgs),
    /// Exit 0 if a ryolo server answers ready (for container HEALTHCHECKs: no curl needed).
    Healthcheck(health::HealthArgs),
    /// Track 3D detections over sequences (the KITTI tracking benchmark's format) and write
    /// KITTI tracking results.
    Track(track::TrackArgs),
    /// Score tracking results against KITTI tracking labels: CLEAR MOT and sAMOTA per class.
    EvalTrack(track::EvalTrackArgs),
    /// List every pipeline parameter (`--set NAME=VALUE`) with its default and meaning.
    Params(ParamsArgs),
}

#[derive(Args)]
pub struct ParamsArgs {
    /// As the README's markdown table.
    #[arg(long)]
    pub markdown: bool,
}

/// Model and runtime options shared by every command that runs the pipeline.
#[derive(Args, Clone)]
pub struct ModelArgs {
    /// The YOLOX ONNX model.
    #[arg(long, env = "RYOLO_MODEL", default_value_os_t = default_model())]
    model: PathBuf,
    /// ONNX Runtime shared library (libonnxruntime.so.1.x).
    #[arg(long, env = "ORT_DYLIB_PATH", default_value_os_t = default_ort_lib())]
    ort_lib: PathBuf,
    /// Threads ONNX Runtime uses inside one inference.
    #[arg(long, env = "RYOLO_INTRA_THREADS", default_value_t = 1)]
    intra_threads: usize,
    /// ONNX Runtime's CPU memory arena: `large` (kept, shrunk after an input over 1248 x 384
    /// tensor pixels), `shrink` (shrunk after every run), `off`, or `keep` (a worker then
    /// keeps the peak memory of its largest input).
    #[arg(long, env = "RYOLO_ORT_ARENA", default_value = "large")]
    ort_arena: ryolo::detect::yolox::Arena,
    /// Override a pipeline parameter, NAME=VALUE (repeatable; `--set help` lists them).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
}

impl ModelArgs {
    pub fn config(&self) -> anyhow::Result<Config> {
        if self.set.iter().any(|s| s == "help") {
            print!("{}", Config::help());
            std::process::exit(0);
        }
        let mut c = Config::default();
        c.apply(&self.set)?;
        Ok(c)
    }

    pub fn yolox(&self) -> YoloxConfig {
        YoloxConfig {
            model: self.model.clone(),
            ort_lib: self.ort_lib.clone(),
            intra_threads: self.intra_threads,
            arena: self.ort_arena,
        }
    }
}
