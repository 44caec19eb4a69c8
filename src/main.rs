//! The `ryolo` command line: detect, eval, serve, label.

use clap::{Args, Parser, Subcommand};
use ryolo::api::{Mode, Options};
use ryolo::detect::yolox::{default_model, default_ort_lib, YoloxConfig};
use ryolo::frame::{load_files, KittiPaths};
use ryolo::pipeline::{Config, Pipeline};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "ryolo",
    version,
    about = "LiDAR-guided R-YOLO: cars, pedestrians and cyclists from a LiDAR scan and a camera image"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the pipeline on one frame and print the JSON result.
    Detect(DetectArgs),
    /// Evaluate on a labelled KITTI folder: 2D AP, small objects, 3D error, timings per mode.
    Eval(EvalArgs),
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
    /// Override a pipeline parameter, NAME=VALUE (repeatable; `--set help` lists them).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
}

impl ModelArgs {
    fn config(&self) -> anyhow::Result<Config> {
        if self.set.iter().any(|s| s == "help") {
            anyhow::bail!("parameters: {}", Config::KEYS.join(", "));
        }
        let mut c = Config::default();
        c.apply(&self.set)?;
        Ok(c)
    }

    fn yolox(&self) -> YoloxConfig {
        YoloxConfig {
            model: self.model.clone(),
            ort_lib: self.ort_lib.clone(),
            intra_threads: self.intra_threads,
        }
    }
}

#[derive(Args)]
struct DetectArgs {
    /// KITTI-layout folder (DIR/velodyne, image_2, calib; or DIR/training/...).
    #[arg(long, requires = "frame", conflicts_with_all = ["points", "image", "calib"])]
    kitti: Option<PathBuf>,
    /// Frame id in the KITTI folder, e.g. 000008.
    #[arg(long)]
    frame: Option<String>,
    /// Velodyne .bin (float32 x,y,z,reflectance).
    #[arg(long, requires_all = ["image", "calib"])]
    points: Option<PathBuf>,
    /// PNG or JPEG image.
    #[arg(long)]
    image: Option<PathBuf>,
    /// KITTI calib .txt (P2, R0_rect, Tr_velo_to_cam).
    #[arg(long)]
    calib: Option<PathBuf>,
    #[arg(long, default_value = "ryolo")]
    mode: Mode,
    #[arg(long, default_value_t = Options::default().score_threshold)]
    score_threshold: f32,
    #[arg(long, default_value_t = Options::default().nms_threshold)]
    nms_threshold: f32,
    /// Gate detections by the LiDAR clusters (default: on for ryolo, off for full modes).
    #[arg(long)]
    gate: Option<bool>,
    /// Include one label per input point in the JSON.
    #[arg(long)]
    point_labels: bool,
    /// Draw the result (camera view with ROIs, regions, boxes; bird's-eye view below) to PNG.
    #[arg(long)]
    render: Option<PathBuf>,
    /// Print compact JSON on one line.
    #[arg(long)]
    compact: bool,
    #[command(flatten)]
    model: ModelArgs,
}

fn detect(a: DetectArgs) -> anyhow::Result<()> {
    let config = a.model.config()?;
    let frame = match (&a.kitti, &a.frame, &a.points) {
        (Some(dir), Some(id), _) => KittiPaths::new(dir, id)?.load(&config.limits)?,
        (None, _, Some(p)) => load_files(
            p,
            a.image.as_ref().unwrap(),
            a.calib.as_ref().unwrap(),
            &config.limits,
        )?,
        _ => anyhow::bail!("give --kitti DIR --frame ID, or --points F --image F --calib F"),
    };
    let mut pipeline = Pipeline::load(&a.model.yolox(), config)?;
    let opts = Options {
        mode: a.mode,
        score_threshold: a.score_threshold,
        nms_threshold: a.nms_threshold,
        gate: a.gate,
        point_labels: a.point_labels,
        ..Options::default()
    };
    let out = pipeline.run(&frame, &opts)?;
    if let Some(path) = &a.render {
        ryolo::render::render(&frame, &out.result, &out.labels)
            .save(path)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    let json = if a.compact {
        serde_json::to_string(&out.result)?
    } else {
        serde_json::to_string_pretty(&out.result)?
    };
    println!("{json}");
    Ok(())
}

#[derive(Args)]
struct EvalArgs {
    /// KITTI-layout folder with label_2.
    #[arg(long)]
    kitti: PathBuf,
    /// Comma-separated frame ids (default: every frame with a label file).
    #[arg(long, value_delimiter = ',')]
    frames: Vec<String>,
    /// Comma-separated modes.
    #[arg(long, value_delimiter = ',', default_value = "ryolo,full,full-native")]
    mode: Vec<Mode>,
    #[arg(long, default_value_t = Options::default().score_threshold)]
    score_threshold: f32,
    /// Print the report as JSON instead of markdown.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    model: ModelArgs,
}

fn eval(a: EvalArgs) -> anyhow::Result<()> {
    let config = a.model.config()?;
    let limits = config.limits;
    let frames = if a.frames.is_empty() {
        ryolo::frame::kitti_frame_ids(&a.kitti)?
    } else {
        a.frames.clone()
    };
    let mut pipeline = Pipeline::load(&a.model.yolox(), config)?;
    let opts = Options {
        score_threshold: a.score_threshold,
        ..Options::default()
    };
    let report = ryolo::eval::evaluate(
        &mut pipeline,
        &a.kitti,
        &frames,
        &a.mode,
        &opts,
        &limits,
        |id, mode, out| {
            eprintln!(
                "{id} {mode}: {} objects, {:.1} ms",
                out.result.objects.len(),
                out.result.timings_ms.total
            );
        },
    )?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{}", ryolo::eval::markdown(&report));
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Detect(a) => detect(a),
        Cmd::Eval(a) => eval(a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
