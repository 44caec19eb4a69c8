//! `ryolo eval`: the arguments of `ryolo::eval::evaluate` and its report on stdout.

use clap::Args;
use ryolo::api::Options;
use ryolo::pipeline::Pipeline;
use std::path::PathBuf;

use super::ModelArgs;

#[derive(Args)]
pub struct EvalArgs {
    /// KITTI-layout folder with label_2.
    #[arg(long)]
    kitti: PathBuf,
    /// Comma-separated frame ids (default: every frame with a label file).
    #[arg(long, value_delimiter = ',', conflicts_with = "fold")]
    frames: Vec<String>,
    /// One of the two fixed folds of the shared frames (`a` or `b`, README).
    #[arg(long)]
    fold: Option<String>,
    /// Comma-separated runs: a mode (with its own gate default: on for ryolo), MODE+gate or
    /// MODE+nogate.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "ryolo,full,full-native,full-native+gate"
    )]
    mode: Vec<ryolo::eval::Run>,
    /// The operating threshold: small objects, 3D, point labels and timings.
    #[arg(long, default_value_t = ryolo::eval::Thresholds::default().operating)]
    score_threshold: f32,
    /// The threshold of the AP runs (the whole precision-recall curve).
    #[arg(long, default_value_t = ryolo::eval::Thresholds::default().ap)]
    ap_threshold: f32,
    /// Most detector regions per frame in ryolo runs (the request option `max_regions`, 1-8).
    #[arg(long, default_value_t = Options::default().max_regions)]
    max_regions: usize,
    /// The detector's NMS IoU threshold in every run (the request option `nms_threshold`, 0-1).
    #[arg(long, default_value_t = Options::default().nms_threshold)]
    nms_threshold: f32,
    /// Print the report as JSON instead of markdown.
    #[arg(long)]
    json: bool,
    /// Also say, for each labelled object, the stage where it was lost or found, and for each
    /// false positive what it sat on.
    #[arg(long)]
    explain: bool,
    #[command(flatten)]
    model: ModelArgs,
}

pub fn eval(a: EvalArgs) -> anyhow::Result<()> {
    let config = a.model.config()?;
    let limits = config.limits;
    let frames = match (&a.fold, a.frames.is_empty()) {
        (Some(f), _) => ryolo::eval::fold(f)
            .ok_or_else(|| anyhow::anyhow!("--fold {f}: the folds are a and b"))?,
        (None, true) => ryolo::frame::kitti_frame_ids(&a.kitti)?,
        (None, false) => a.frames.clone(),
    };
    let base = Options {
        max_regions: a.max_regions,
        nms_threshold: a.nms_threshold,
        ..Options::default()
    };
    // The request option's field names the flag that set it: options.max_regions, --max-regions.
    base.validate().map_err(|e| match &e {
        ryolo::error::Error::Invalid { field, .. } => {
            let flag = field.trim_start_matches("options.").replace('_', "-");
            anyhow::anyhow!("--{flag}: {e}")
        }
        _ => anyhow::anyhow!("{e}"),
    })?;
    let mut pipeline = Pipeline::load(&a.model.yolox(), config)?;
    let thresholds = ryolo::eval::Thresholds {
        ap: a.ap_threshold,
        operating: a.score_threshold,
    };
    let evaluation = ryolo::eval::Evaluation {
        dir: &a.kitti,
        frames: &frames,
        runs: &a.mode,
        base,
        thresholds,
        explain: a.explain,
        limits,
    };
    let report = ryolo::eval::evaluate(&mut pipeline, &evaluation, |id, run, out| {
        eprintln!(
            "{id} {}: {} objects, {:.1} ms",
            run.label(),
            out.result.objects.len(),
            out.result.timings_ms.total
        );
    })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{}", ryolo::eval::markdown(&report));
        if let Some(e) = &report.explain {
            println!("{}", ryolo::eval::explain::markdown(e));
        }
        if let Some(p) = &report.paired {
            println!("{}", ryolo::eval::paired::markdown(p));
        }
    }
    Ok(())
}
