//! Batch labelling of whole drives (`ryolo label`): a list of frames in, per frame a KITTI
//! `label_2` text file, a per-point label file and the JSON result out, in-process or against
//! ryolo servers over gRPC streaming.
//!
//! What it promises a fleet labelling service:
//! - **no half-written file**: every output goes to a temporary file in `OUT/.tmp`, is synced,
//!   then renamed into place and its folder synced; the JSON result is written last and marks
//!   the frame finished;
//! - **resumable**: a rerun skips frames whose three outputs exist;
//! - **no overlap, no gap** between shards: `Shard` splits the sorted frame list into N
//!   contiguous ranges that cover it exactly;
//! - a failed frame is reported with its error and does not stop the run.
//!
//! Output layout under `OUT/<drive>/` for drives (`--input`), under `OUT/` itself for `--kitti`
//! and frame lists:
//! - `label_2/ID.txt`: KITTI label lines with the score as 16th field (see `kitti_lines`);
//! - `labels/ID.label`: one byte per input point, in the order of the `.bin`, with the values
//!   of `Class` (0 none, 1 ground, 2 background, 3 obstacle, 4 car, 5 pedestrian,
//!   6 cyclist, 7 truck, 8 other) — SemanticKITTI's idea (a flat file beside the scan, one
//!   entry per point) with one byte, since our label set is small;
//! - `json/ID.json`: the `DetectResult` (without the point labels, which are in `labels/`);
//! - `render/ID.png` with `--render-every N`: the rendered view of every Nth frame;
//! - `OUT/summary.json` (or `summary-I-of-N.json` for a shard): counts, failures, speed, and
//!   the same per drive.

mod jobs;
mod kitti;
mod local;
mod out;
mod remote;
mod report;
pub mod track;

pub use jobs::{drive_jobs, kitti_jobs, list_jobs, Job, Shard};
pub use kitti::kitti_lines;
pub use local::run_local;
pub use out::OutDir;
pub use remote::{run_remote, RemoteConfig};
pub use report::{pending, DrivePart, Failure, Outcome, Status, Summary};

use crate::api::Options;
use crate::frame::Limits;

/// What every frame of a run is labelled with.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    pub options: Options,
    pub limits: Limits,
    /// Write the rendered view of every Nth frame of a drive to `OUT/<drive>/render/`
    /// (0: none).
    pub render_every: usize,
}

impl RunOptions {
    /// Is `job` one of the frames to render?
    pub fn renders(&self, job: &Job) -> bool {
        self.render_every > 0 && job.index % self.render_every == 0
    }
}
