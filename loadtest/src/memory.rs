//! The server's resident memory over a run, scraped from its `/metrics`.

use serde::Serialize;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The server's resident memory over the run.
#[derive(Serialize, Debug, Clone, Default)]
pub(crate) struct Memory {
    /// (seconds from start, MiB)
    pub samples: Vec<(f64, f64)>,
    pub baseline_mb: f64,
    pub last_mb: f64,
    pub max_mb: f64,
    pub growth_mb: f64,
}

pub(crate) async fn resident_mb(url: &str) -> Option<f64> {
    let text = reqwest::get(url).await.ok()?.text().await.ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix("process_resident_memory_bytes "))?
        .trim()
        .parse::<f64>()
        .ok()
        .map(|b| b / (1024.0 * 1024.0))
}

/// Samples until `stop` flips; returns the samples.
pub(crate) async fn sample_memory(
    url: String,
    every: Duration,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> Vec<(f64, f64)> {
    let t0 = Instant::now();
    let mut v = Vec::new();
    loop {
        if let Some(mb) = resident_mb(&url).await {
            v.push((t0.elapsed().as_secs_f64(), mb));
        }
        if stop.load(std::sync::atomic::Ordering::SeqCst) {
            return v;
        }
        tokio::time::sleep(every).await;
        if stop.load(std::sync::atomic::Ordering::SeqCst) {
            // One last sample at the end of the run.
            if let Some(mb) = resident_mb(&url).await {
                v.push((t0.elapsed().as_secs_f64(), mb));
            }
            return v;
        }
    }
}

pub(crate) fn memory_report(samples: Vec<(f64, f64)>, duration: f64) -> Memory {
    let base = samples
        .iter()
        .find(|(t, _)| *t >= duration / 10.0)
        .or(samples.first())
        .map(|s| s.1)
        .unwrap_or(0.0);
    let last = samples.last().map(|s| s.1).unwrap_or(0.0);
    Memory {
        baseline_mb: base,
        last_mb: last,
        max_mb: samples.iter().map(|s| s.1).fold(0.0, f64::max),
        growth_mb: last - base,
        samples,
    }
}
