//! Where the drive's sensor motion comes from: OXTS poses where every frame has a record,
//! and how far the scans' registration strays from them.

use super::super::Job;
use crate::error::Result;
use crate::track::ego::Pose2;
use crate::track::geometry::wrap;
use serde::Serialize;

/// The scan registration's error against the OXTS poses over a drive.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct EgoError {
    /// Per frame-to-frame step: the median and worst distance between the two steps' shifts
    /// (metres) and the worst difference of their turns (degrees) ...
    pub step_median_m: f64,
    pub step_max_m: f64,
    pub step_yaw_max_deg: f64,
    /// ... and where the two paths end apart (metres).
    pub end_m: f64,
}

/// The drive's OXTS poses in the first frame's Velodyne axes, when every frame has a record.
pub(super) fn oxts_poses(jobs: &[Job]) -> Result<Option<Vec<Pose2>>> {
    let Some(refs) = jobs
        .iter()
        .map(|j| j.frame.oxts.as_ref())
        .collect::<Option<Vec<_>>>()
    else {
        return Ok(None);
    };
    let Some(first) = refs.first() else {
        return Ok(None);
    };
    let imu_to_velo = crate::frame::read_imu_to_velo(&first.imu_to_velo)?;
    let records = crate::frame::read_records(&refs)?;
    Ok(Some(crate::frame::velo_poses(&records, &imu_to_velo)))
}

/// How far the scans' poses stray from the OXTS ones, step by step and at the end.
pub(super) fn scan_error(scans: &[Pose2], oxts: &[Pose2]) -> EgoError {
    let step = |p: &[Pose2], k: usize| p[k - 1].inverse().compose(&p[k]);
    let mut shift: Vec<f64> = Vec::new();
    let mut turn: f64 = 0.0;
    for k in 1..scans.len().min(oxts.len()) {
        let (a, b) = (step(scans, k), step(oxts, k));
        shift.push((a.x - b.x).hypot(a.y - b.y));
        turn = turn.max(wrap(a.yaw - b.yaw).abs().to_degrees());
    }
    shift.sort_by(f64::total_cmp);
    let end = match (scans.last(), oxts.last()) {
        (Some(a), Some(b)) => (a.x - b.x).hypot(a.y - b.y),
        _ => 0.0,
    };
    EgoError {
        step_median_m: shift.get(shift.len() / 2).copied().unwrap_or(0.0),
        step_max_m: shift.last().copied().unwrap_or(0.0),
        step_yaw_max_deg: turn,
        end_m: end,
    }
}
