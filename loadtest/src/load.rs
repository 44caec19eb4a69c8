//! The request loops: open loop (a fixed arrival rate) and closed loop (N clients), each
//! request's outcome tallied from its scheduled start; `run_once` is one whole run.

use crate::memory::{memory_report, sample_memory};
use crate::report::Report;
use crate::target::{send, Client, Frame, Outcome};
use crate::Args;
use hdrhistogram::Histogram;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Default)]
pub(crate) struct Tally {
    pub hist: Option<Histogram<u64>>,
    pub status: BTreeMap<String, u64>,
    pub stages: BTreeMap<String, Vec<f64>>,
    pub over_time: Vec<(f64, f64)>,
    pub last_error: Option<String>,
}

pub(crate) fn record(t: &Mutex<Tally>, scheduled: Instant, start: Instant, o: Outcome) {
    let mut t = t.lock().unwrap();
    match o {
        Outcome::Ok { timings, .. } => {
            // From the scheduled start: waiting in the client counts.
            let us = scheduled.elapsed().as_micros().max(1) as u64;
            t.hist.as_mut().unwrap().record(us.min(3_600_000_000)).ok();
            *t.status.entry("200".into()).or_default() += 1;
            for (k, v) in timings {
                t.stages.entry(k).or_default().push(v);
            }
            t.over_time.push((
                scheduled.duration_since(start).as_secs_f64(),
                us as f64 / 1e3,
            ));
        }
        Outcome::Status(s) => *t.status.entry(s.to_string()).or_default() += 1,
        Outcome::Error(e) => {
            *t.status.entry("error".into()).or_default() += 1;
            t.last_error = Some(e);
        }
    }
}

/// What one run shares between its request tasks.
#[derive(Clone)]
pub(crate) struct Run {
    frames: Arc<Vec<Frame>>,
    client: Client,
    args: Args,
    tally: Arc<Mutex<Tally>>,
    start: Instant,
    end: Instant,
    max: u64,
}

impl Run {
    async fn send_and_record(&self, k: usize, scheduled: Instant) {
        let o = send(
            &self.client,
            &self.frames[k % self.frames.len()],
            &self.args,
        )
        .await;
        record(&self.tally, scheduled, self.start, o);
    }
}

/// Open loop: a request starts every 1/rate seconds whatever the earlier ones did; returns how
/// many were sent, once all have ended.
pub(crate) async fn open_loop(run: &Run, rate: f64) -> u64 {
    let mut handles = Vec::new();
    let mut i: u64 = 0;
    loop {
        let scheduled = run.start + arrival(i, rate);
        if scheduled >= run.end || i >= run.max {
            break;
        }
        tokio::time::sleep_until(scheduled.into()).await;
        let run = run.clone();
        handles.push(tokio::spawn(async move {
            run.send_and_record(i as usize, scheduled).await
        }));
        i += 1;
    }
    for h in handles {
        h.await.ok();
    }
    i
}

/// When the `i`-th request of an open loop starts, after the run's start: `i / rate` in one
/// division, so `rate * duration` requests fit the duration exactly (a rounded period times
/// `i` lands short of the end: 120 req/s for 1 s sent 121).
fn arrival(i: u64, rate: f64) -> Duration {
    Duration::from_secs_f64(i as f64 / rate.max(1e-3))
}

/// Closed loop: `clients` tasks, each sending its next request when its last returned; returns
/// how many were sent, once all have ended.
pub(crate) async fn closed_loop(run: &Run, clients: usize) -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering::SeqCst};
    let sent = Arc::new(AtomicU64::new(0));
    let handles: Vec<_> = (0..clients)
        .map(|w| {
            let (run, sent) = (run.clone(), sent.clone());
            tokio::spawn(async move {
                let mut k = w;
                while Instant::now() < run.end {
                    if sent.fetch_add(1, SeqCst) >= run.max {
                        sent.fetch_sub(1, SeqCst);
                        break;
                    }
                    run.send_and_record(k, Instant::now()).await;
                    k += clients;
                }
            })
        })
        .collect();
    for h in handles {
        h.await.ok();
    }
    sent.load(SeqCst)
}

/// One load run against the target, open loop at `rate` or closed loop, and its report.
pub(crate) async fn run_once(
    args: &Args,
    frames: Arc<Vec<Frame>>,
    client: Client,
    rate: Option<f64>,
) -> Report {
    let start = Instant::now();
    let run = Run {
        frames,
        client,
        args: args.clone(),
        tally: Arc::new(Mutex::new(Tally {
            hist: Some(Histogram::new_with_bounds(1, 3_600_000_000, 3).unwrap()),
            ..Default::default()
        })),
        start,
        end: start + Duration::from_secs_f64(args.duration),
        max: args.max_requests.unwrap_or(u64::MAX),
    };
    let sampling_stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sampler = args.metrics_url.clone().map(|url| {
        tokio::spawn(sample_memory(
            url,
            Duration::from_secs_f64(args.sample_every.max(0.1)),
            sampling_stop.clone(),
        ))
    });
    let sent = match rate {
        Some(rate) => open_loop(&run, rate).await,
        None => closed_loop(&run, args.concurrency.unwrap_or(1).max(1)).await,
    };
    let elapsed = start.elapsed().as_secs_f64();
    sampling_stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let memory = match sampler {
        Some(h) => Some(memory_report(h.await.unwrap_or_default(), elapsed)),
        None => None,
    };
    let t = run.tally.lock().unwrap();
    Report::of(args, rate, sent, elapsed, &t, memory)
}

#[cfg(test)]
mod tests {
    use super::arrival;
    use std::time::Duration;

    #[test]
    fn an_open_loop_fits_rate_times_duration_requests() {
        // Requests start while arrival < duration: rate * duration of them, for rates whose
        // period is no whole number of nanoseconds too.
        for (rate, secs, want) in [(120.0, 1, 120), (60.0, 2, 120), (7.0, 3, 21), (3.0, 1, 3)] {
            let end = Duration::from_secs(secs);
            let n = (0..10_000).take_while(|&i| arrival(i, rate) < end).count();
            assert_eq!(n, want, "{rate} req/s for {secs} s");
        }
        assert_eq!(arrival(0, 50.0), Duration::ZERO);
        assert_eq!(arrival(1, 4.0), Duration::from_millis(250));
    }
}
