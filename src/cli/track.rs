//! `ryolo track` and `ryolo eval-track`: the KITTI tracking benchmark's detections tracked, and
//! tracking results scored against its labels.

use clap::Args;
use ryolo::track::eval::{report, Rules, Space};
use ryolo::track::{kitti, TrackParams};
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct TrackArgs {
    /// Detections in the benchmark's format: DIR/{Car,Pedestrian,Cyclist}/SSSS.txt.
    #[arg(long)]
    detections: PathBuf,
    /// Results go to OUT/data/SSSS.txt (KITTI tracking format, the score as an 18th field).
    #[arg(long)]
    out: PathBuf,
    /// The sequences and their frame counts (`SSSS empty 000000 COUNT` a line); without it,
    /// every sequence in the detections, as long as its last detection.
    #[arg(long)]
    seqmap: Option<PathBuf>,
    /// Only these sequences (comma-separated).
    #[arg(long, value_delimiter = ',')]
    seqs: Vec<String>,
    /// Override a tracking parameter, NAME=VALUE (repeatable; `--set help` lists them).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
}

#[derive(Args)]
pub struct EvalTrackArgs {
    /// Tracking results: SSSS.txt files (or their OUT folder, with data/ inside).
    #[arg(long)]
    results: PathBuf,
    /// The benchmark's labels: SSSS.txt files (label_02).
    #[arg(long)]
    labels: PathBuf,
    /// The sequences and their frame counts.
    #[arg(long)]
    seqmap: PathBuf,
    /// Only these sequences (comma-separated).
    #[arg(long, value_delimiter = ',')]
    seqs: Vec<String>,
    /// 3D IoU thresholds, each in (0, 1] (each class is scored at each; empty: none).
    #[arg(long, value_parser = overlaps, default_value = "0.25,0.5,0.7")]
    iou_3d: Overlaps,
    /// 2D IoU thresholds, each in (0, 1] (empty: none).
    #[arg(long, value_parser = overlaps, default_value = "0.5")]
    iou_2d: Overlaps,
    /// Print JSON (every class and setting with its recall sweep) instead of markdown.
    #[arg(long)]
    json: bool,
}

/// A comma-separated list of overlap thresholds; an empty list asks for none.
#[derive(Clone, Debug, PartialEq)]
struct Overlaps(Vec<f64>);

fn overlaps(s: &str) -> Result<Overlaps, String> {
    if s.trim().is_empty() {
        return Ok(Overlaps(Vec::new()));
    }
    s.split(',')
        .map(|t| match t.trim().parse::<f64>() {
            Ok(v) if v > 0.0 && v <= 1.0 => Ok(v),
            Ok(v) => Err(format!("{v} is not an overlap in (0, 1]")),
            Err(_) => Err(format!("{t:?} is not a number")),
        })
        .collect::<Result<_, _>>()
        .map(Overlaps)
}

fn read_seqmap(p: &Path) -> anyhow::Result<Vec<(String, u32)>> {
    Ok(kitti::parse_seqmap(
        &kitti::read(p)?,
        &p.display().to_string(),
    )?)
}

/// `seqs` cut to the `--seqs` named (each must be there), or all of them.
fn only(mut seqs: Vec<(String, u32)>, only: &[String]) -> anyhow::Result<Vec<(String, u32)>> {
    if !only.is_empty() {
        for s in only {
            if !seqs.iter().any(|(q, _)| q == s) {
                anyhow::bail!("--seqs: no sequence {s:?} in the sequence list");
            }
        }
        seqs.retain(|(s, _)| only.contains(s));
    }
    Ok(seqs)
}

pub fn track(a: TrackArgs) -> anyhow::Result<()> {
    if a.set.iter().any(|s| s == "help") {
        print!("{}", TrackParams::help());
        return Ok(());
    }
    let mut p = TrackParams::default();
    p.apply(&a.set)?;
    let all = match &a.seqmap {
        Some(p) => read_seqmap(p)?,
        None => ryolo::track::discover(&a.detections)?,
    };
    let seqs = only(all, &a.seqs)?;
    let run = ryolo::track::track_dir(&a.detections, &seqs, &a.out, &p)?;
    eprintln!(
        "{} sequences, {} frames, {} detections: {} tracks ({} boxes) in {:.3} s ({:.0} frames/s)",
        run.sequences,
        run.frames,
        run.detections,
        run.tracks,
        run.boxes_written,
        run.track_seconds,
        run.frames as f64 / run.track_seconds.max(1e-9)
    );
    println!("{}", serde_json::to_string_pretty(&run)?);
    Ok(())
}

pub fn eval_track(a: EvalTrackArgs) -> anyhow::Result<()> {
    let results = if a.results.join("data").is_dir() {
        a.results.join("data")
    } else {
        a.results.clone()
    };
    let seqs = only(read_seqmap(&a.seqmap)?, &a.seqs)?;
    if a.iou_3d.0.is_empty() && a.iou_2d.0.is_empty() {
        anyhow::bail!("--iou-3d and --iou-2d are both empty: no overlap to score at");
    }
    let rules: Vec<Rules> = a
        .iou_3d
        .0
        .iter()
        .map(|&t| (Space::Box3d, t))
        .chain(a.iou_2d.0.iter().map(|&t| (Space::Box2d, t)))
        .map(|(space, min_overlap)| Rules {
            space,
            min_overlap,
            ..Rules::default()
        })
        .collect();
    let out = ryolo::track::evaluate_dir(&a.labels, &results, &seqs, &rules)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print!("{}", report::markdown(&out));
    }
    Ok(())
}
