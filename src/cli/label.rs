//! `ryolo label`: the arguments, the jobs and shard they name, progress and the summary;
//! the labelling itself is `ryolo::label`.

use clap::Args;
use ryolo::api::Options;
use ryolo::pipeline::{Config, Pipeline};
use std::path::PathBuf;
use std::process::ExitCode;

use super::ModelArgs;

#[derive(Args)]
pub struct LabelArgs {
    /// A folder of drives in any KITTI layout (object, a raw date folder or drive, tracking
    /// sequences): outputs go to OUT/<drive>/, frames in recording order.
    #[arg(long, conflicts_with_all = ["kitti", "frames", "frames_file"])]
    input: Option<PathBuf>,
    /// KITTI object-layout folder (DIR/velodyne, image_2, calib; or DIR/training/...):
    /// outputs go to OUT/ itself.
    #[arg(long)]
    kitti: Option<PathBuf>,
    /// Comma-separated frame ids (default: every scan in DIR/velodyne).
    #[arg(long, value_delimiter = ',', conflicts_with = "frames_file")]
    frames: Vec<String>,
    /// Frame list: a line per frame, `ID` (with --kitti) or `POINTS IMAGE CALIB` (paths
    /// relative to the list's folder); `-` reads standard input.
    #[arg(long)]
    frames_file: Option<PathBuf>,
    /// Output folder (label_2/, labels/, json/, summary.json).
    #[arg(long)]
    out: PathBuf,
    /// This worker's part of the sorted frame list, I/N (0-based).
    #[arg(long, conflicts_with = "shards")]
    shard: Option<ryolo::label::Shard>,
    /// Number of shards; this worker's index comes from JOB_COMPLETION_INDEX (a Kubernetes
    /// Indexed Job sets it).
    #[arg(long, env = "RYOLO_SHARDS")]
    shards: Option<usize>,
    /// A ryolo server's gRPC URL (repeatable); without it the pipeline runs in-process.
    #[arg(long = "server", value_name = "URL")]
    servers: Vec<String>,
    /// The API key sent to --server (`authorization: Bearer KEY`).
    #[arg(long, env = "RYOLO_API_KEY", hide_env_values = true)]
    api_key: Option<String>,
    /// Frames in flight on each server's stream.
    #[arg(long, default_value_t = 4)]
    depth: usize,
    /// In-process pipelines, each a thread with its own ONNX Runtime session
    /// (default: cores / intra-threads).
    #[arg(long)]
    workers: Option<usize>,
    /// Retries of a frame refused with 429/503 or lost on a broken stream, and reconnects to
    /// a server before it is given up.
    #[arg(long, default_value_t = 5)]
    retries: u32,
    /// First retry delay in ms (doubles each time).
    #[arg(long, default_value_t = 200)]
    backoff_ms: u64,
    /// Longest wait for a server's next answer before its stream counts as broken (its frames
    /// are retried).
    #[arg(long, default_value_t = 60_000)]
    timeout_ms: u64,
    /// A mode, with its own gate default (on for ryolo), or `MODE+gate` / `MODE+nogate`
    /// (`full-native+gate`: the whole image, its detections gated by the LiDAR clusters).
    #[arg(long, default_value = "ryolo")]
    mode: ryolo::eval::Run,
    #[arg(long, default_value_t = Options::default().score_threshold)]
    score_threshold: f32,
    /// Label frames again even if their outputs exist.
    #[arg(long)]
    force: bool,
    /// Also write the rendered view of every Nth frame of each drive to OUT/<drive>/render/
    /// (0: none).
    #[arg(long, default_value_t = 0)]
    render_every: usize,
    /// Then track each drive's objects over its frames (needs --input): OUT/<drive>/
    /// label_02.txt, tracked/{label_2,json}/, tracks.json; shards are whole drives.
    #[arg(long)]
    track: bool,
    /// With --track: a track faster than this over the ground (m/s) faces the way it moves.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    track_min_speed: f64,
    /// With --track: each tracked object's velocity is the slope of its track's positions
    /// over this many seconds either side (0: the tracking filter's own estimate).
    #[arg(long, default_value_t = 0.3, allow_negative_numbers = true)]
    track_velocity_window: f64,
    /// No progress bar, only errors and the summary.
    #[arg(long)]
    quiet: bool,
    /// One JSON line per frame on stderr instead of the progress bar.
    #[arg(long)]
    log_json: bool,
    #[command(flatten)]
    model: ModelArgs,
}

fn label_jobs(a: &LabelArgs) -> anyhow::Result<Vec<ryolo::label::Job>> {
    use ryolo::label::{drive_jobs, kitti_jobs, list_jobs};
    if let Some(dir) = &a.input {
        return Ok(drive_jobs(&ryolo::frame::discover(dir)?)?);
    }
    Ok(match (&a.frames_file, &a.kitti) {
        (Some(f), kitti) => {
            let (text, base) = if f.as_os_str() == "-" {
                (
                    std::io::read_to_string(std::io::stdin())?,
                    std::env::current_dir()?,
                )
            } else {
                (
                    std::fs::read_to_string(f)
                        .map_err(|e| anyhow::anyhow!("--frames-file {}: {e}", f.display()))?,
                    f.parent().map(PathBuf::from).unwrap_or_default(),
                )
            };
            list_jobs(&text, &base, kitti.as_deref())?
        }
        (None, Some(dir)) => kitti_jobs(dir, &a.frames)?,
        (None, None) => anyhow::bail!("give --input DIR, --kitti DIR, or --frames-file F"),
    })
}

fn label_shard(a: &LabelArgs) -> anyhow::Result<ryolo::label::Shard> {
    if let Some(s) = a.shard {
        return Ok(s);
    }
    let Some(count) = a.shards else {
        return Ok(Default::default());
    };
    let index = std::env::var("JOB_COMPLETION_INDEX").map_err(|_| {
        anyhow::anyhow!("--shards {count} needs JOB_COMPLETION_INDEX (or use --shard I/N)")
    })?;
    format!("{index}/{count}")
        .parse()
        .map_err(|e: String| anyhow::anyhow!("JOB_COMPLETION_INDEX: {e}"))
}

/// What `label` settles before any frame runs; an error here is a usage or setup error.
pub struct LabelSetup {
    jobs: Vec<ryolo::label::Job>,
    shard: ryolo::label::Shard,
    out: ryolo::label::OutDir,
    config: Config,
    run: ryolo::label::RunOptions,
}

fn label_setup(a: &LabelArgs) -> anyhow::Result<LabelSetup> {
    let shard = label_shard(a)?;
    if a.track && a.input.is_none() {
        anyhow::bail!(
            "--track needs --input (drives in recording order), not --kitti or a frame list"
        );
    }
    for (name, v) in [
        ("--track-min-speed", a.track_min_speed),
        ("--track-velocity-window", a.track_velocity_window),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            anyhow::bail!("{name} {v}: a finite number of 0 or more");
        }
    }
    let jobs = if a.track {
        shard.select_drives(label_jobs(a)?)
    } else {
        shard.select(label_jobs(a)?)
    };
    let out = ryolo::label::OutDir::create(&a.out)?;
    let config = a.model.config()?;
    let options = Options {
        mode: a.mode.mode,
        gate: Some(a.mode.gate),
        score_threshold: a.score_threshold,
        ..Options::default()
    };
    options.validate()?;
    let run = ryolo::label::RunOptions {
        options,
        limits: config.limits,
        render_every: a.render_every,
    };
    Ok(LabelSetup {
        jobs,
        shard,
        out,
        config,
        run,
    })
}

pub fn label(a: LabelArgs) -> anyhow::Result<ExitCode> {
    use ryolo::label as lb;
    let setup = |e: anyhow::Error| -> anyhow::Result<ExitCode> {
        eprintln!("error: {e:#}");
        Ok(ExitCode::from(2))
    };
    let filter =
        tracing_subscriber::EnvFilter::try_from_env("RYOLO_LOG").unwrap_or_else(|_| "warn".into());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    let s = match label_setup(&a) {
        Ok(s) => s,
        Err(e) => return setup(e),
    };
    let bar = progress_bar(s.jobs.len(), a.quiet || a.log_json);
    let report = outcome_reporter(bar.clone(), a.log_json, a.quiet);
    let t0 = std::time::Instant::now();
    let total = s.jobs.len();
    let track_jobs = if a.track { s.jobs.clone() } else { Vec::new() };
    let (todo, mut outcomes) = lb::pending(s.jobs, &s.out, a.force, &report);
    let backend = if a.servers.is_empty() {
        let pipelines = match label_pipelines(&a, &s.config, todo.len()) {
            Ok(p) => p,
            Err(e) => return setup(e),
        };
        outcomes.extend(lb::run_local(&todo, &s.out, pipelines, &s.run, &report));
        "in-process".to_string()
    } else {
        let rt = tokio::runtime::Runtime::new()?;
        let out = std::sync::Arc::new(s.out.clone());
        let remote = lb::run_remote(
            todo,
            out,
            remote_config(&a),
            s.run,
            std::sync::Arc::new(report),
        );
        outcomes.extend(rt.block_on(remote));
        a.servers.join(",")
    };
    bar.finish_and_clear();
    let summary = lb::Summary::new(s.shard, backend, &outcomes, t0.elapsed());
    if let Some(why) = s.out.full() {
        // One error for the run: the summary is written if it still fits.
        let _ = write_summary(&s.out, s.shard, &summary, true);
        eprintln!(
            "error: the output folder is full, the run stopped: {why}; {} frames labelled, {} \
             not attempted. Free space and run the same command again to resume.",
            summary.totals.labelled,
            total.saturating_sub(outcomes.len())
        );
        return Ok(ExitCode::from(2));
    }
    write_summary(&s.out, s.shard, &summary, a.quiet)?;
    let mut untracked = false;
    if a.track {
        let o = lb::track::TrackOptions {
            min_speed_mps: a.track_min_speed,
            velocity_window_s: a.track_velocity_window,
            limits: s.config.limits,
            render_every: a.render_every,
            ..Default::default()
        };
        for (drive, r) in lb::track::track_drives(&s.out, &track_jobs, &o) {
            match r {
                Ok(t) => {
                    let against = t.ego_scan_error.map_or(String::new(), |e| {
                        format!(
                            "; scans against OXTS: step error median {:.3} m, worst {:.3} m, \
                             end {:.2} m apart",
                            e.step_median_m, e.step_max_m, e.end_m
                        )
                    });
                    eprintln!(
                        "tracked {drive}: {} tracks over {} frames, {} objects; {} classes \
                         changed, {} facings set by motion, {} boxes turned to their track's; \
                         ego path {:.1} m from {}, scan fit rms median {:.3} m{against}",
                        t.tracks,
                        t.frames,
                        t.tracked_objects,
                        t.classes_changed,
                        t.facing_from_motion,
                        t.facing_turned,
                        t.ego_path_m,
                        t.ego_source,
                        t.ego_rms_median_m
                    )
                }
                Err(e) => {
                    untracked = true;
                    eprintln!("error: tracking {drive}: {e}");
                }
            }
        }
    }
    Ok(if summary.totals.failed > 0 || untracked {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// The in-process pipelines for `label` (none when nothing is left to do).
fn label_pipelines(a: &LabelArgs, config: &Config, todo: usize) -> anyhow::Result<Vec<Pipeline>> {
    if todo == 0 {
        return Ok(Vec::new());
    }
    (0..label_workers(a, todo))
        .map(|_| Ok(Pipeline::load(&a.model.yolox(), config.clone())?))
        .collect()
}

fn remote_config(a: &LabelArgs) -> ryolo::label::RemoteConfig {
    ryolo::label::RemoteConfig {
        servers: a.servers.clone(),
        depth: a.depth,
        retries: a.retries,
        backoff: std::time::Duration::from_millis(a.backoff_ms),
        timeout: std::time::Duration::from_millis(a.timeout_ms),
        api_key: a.api_key.clone(),
    }
}

/// The run's summary: written beside the labels, printed as JSON, told in a line on stderr.
fn write_summary(
    out: &ryolo::label::OutDir,
    shard: ryolo::label::Shard,
    summary: &ryolo::label::Summary,
    quiet: bool,
) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(summary)?;
    let file = out.root.join(ryolo::label::Summary::file_name(shard));
    out.atomic_write(&file, json.as_bytes())?;
    println!("{json}");
    if !quiet {
        let t = &summary.totals;
        eprintln!(
            "{} labelled, {} skipped, {} failed in {:.1} s ({:.2} frames/s; {:.2} frames/s \
             from the first frame's start, without the model loads)",
            t.labelled,
            t.skipped,
            t.failed,
            t.elapsed_s,
            t.frames_per_s,
            summary.labelling_frames_per_s
        );
    }
    Ok(())
}

/// In-process pipelines for `label`: `--workers`, else one per `--intra-threads` cores, never
/// more than frames to do.
fn label_workers(a: &LabelArgs, todo: usize) -> usize {
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    a.workers
        .unwrap_or((cores / a.model.intra_threads.max(1)).max(1))
        .clamp(1, todo.max(1))
}

fn progress_bar(len: usize, hidden: bool) -> indicatif::ProgressBar {
    if hidden {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len as u64);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} frames  {per_sec}  ETA {eta}  {msg}",
        )
        .expect("template"),
    );
    b
}

/// What `label` says of each frame as it ends: a JSON line with `--log-json`, else failures
/// only (over the progress bar unless `--quiet`).
fn outcome_reporter(
    bar: indicatif::ProgressBar,
    log_json: bool,
    quiet: bool,
) -> impl Fn(&ryolo::label::Outcome) + Send + Sync + 'static {
    use ryolo::label::Status;
    move |o| {
        bar.inc(1);
        if log_json {
            let (status, objects, ms, error) = match &o.status {
                Status::Done { objects, ms } => ("labelled", Some(objects), Some(ms), None),
                Status::Skipped => ("skipped", None, None, None),
                Status::Failed(e) => ("failed", None, None, Some(e)),
            };
            eprintln!(
                "{}",
                serde_json::json!({"frame": o.id, "status": status, "objects": objects, "ms": ms, "attempts": o.attempts, "error": error})
            );
        } else if let Status::Failed(e) = &o.status {
            if quiet {
                eprintln!("frame {} failed: {e}", o.id);
            } else {
                bar.println(format!("frame {} failed: {e}", o.id));
            }
        }
    }
}
