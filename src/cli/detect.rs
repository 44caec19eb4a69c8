//! `ryolo detect`: one frame from any KITTI layout or three files, the JSON result on
//! stdout, optionally rendered.

use clap::Args;
use ryolo::api::Options;
use ryolo::frame::KittiPaths;
use ryolo::pipeline::Pipeline;
use std::path::PathBuf;

use super::ModelArgs;

#[derive(Args)]
pub struct DetectArgs {
    /// A folder in any KITTI layout (object, raw date folder or drive, tracking); with
    /// --frame NAME or DRIVE/NAME.
    #[arg(long, requires = "frame", conflicts_with_all = ["kitti", "points", "image", "calib"])]
    input: Option<PathBuf>,
    /// KITTI object-layout folder (DIR/velodyne, image_2, calib; or DIR/training/...).
    #[arg(long, requires = "frame", conflicts_with_all = ["points", "image", "calib"])]
    kitti: Option<PathBuf>,
    /// Frame in the folder, e.g. 000008 (or DRIVE/0000000017 with --input).
    #[arg(long)]
    frame: Option<String>,
    /// Velodyne .bin (float32 x,y,z,reflectance).
    #[arg(long, requires_all = ["image", "calib"])]
    points: Option<PathBuf>,
    /// PNG or JPEG image.
    #[arg(long)]
    image: Option<PathBuf>,
    /// KITTI calibration: an object or tracking calib .txt, or a raw drive's
    /// calib_cam_to_cam.txt (then with --calib-velo).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// A raw drive's calib_velo_to_cam.txt, read after --calib.
    #[arg(long, requires = "calib")]
    calib_velo: Option<PathBuf>,
    /// A mode, with its own gate default (on for ryolo), or `MODE+gate` / `MODE+nogate`.
    #[arg(long, default_value = "ryolo")]
    mode: ryolo::eval::Run,
    #[arg(long, default_value_t = Options::default().score_threshold)]
    score_threshold: f32,
    #[arg(long, default_value_t = Options::default().nms_threshold)]
    nms_threshold: f32,
    /// Gate detections by the LiDAR clusters (overrides the mode's gate).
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

pub fn detect(a: DetectArgs) -> anyhow::Result<()> {
    let config = a.model.config()?;
    let frame = match (&a.input, &a.kitti, &a.frame, &a.points) {
        (Some(dir), _, Some(name), _) => {
            let drives = ryolo::frame::discover(dir)?;
            let (_, files) = ryolo::frame::find_frame(&drives, name)?;
            files.load(&config.limits)?
        }
        (None, Some(dir), Some(id), _) => KittiPaths::new(dir, id)?.load(&config.limits)?,
        (None, None, _, Some(p)) => ryolo::frame::FrameFiles {
            name: String::new(),
            points: p.clone(),
            image: a.image.clone().unwrap_or_default(),
            calib: a.calib.iter().chain(&a.calib_velo).cloned().collect(),
            oxts: None,
        }
        .load(&config.limits)?,
        _ => anyhow::bail!(
            "give --input DIR --frame NAME, --kitti DIR --frame ID, or --points F --image F --calib F"
        ),
    };
    let mut pipeline = Pipeline::load(&a.model.yolox(), config)?;
    let opts = Options {
        mode: a.mode.mode,
        score_threshold: a.score_threshold,
        nms_threshold: a.nms_threshold,
        gate: Some(a.gate.unwrap_or(a.mode.gate)),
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
