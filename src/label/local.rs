//! The in-process runner: one thread per pipeline.

use super::report::{done, failed};
use super::{Job, OutDir, Outcome, RunOptions};
use crate::class::label_bytes;
use crate::error::Result;
use crate::pipeline::Pipeline;
use crate::render::render;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// Labels `jobs` in this process, one thread per pipeline (each has its own ONNX session).
pub fn run_local(
    jobs: &[Job],
    out: &OutDir,
    pipelines: Vec<Pipeline>,
    run: &RunOptions,
    on: &(dyn Fn(&Outcome) + Sync),
) -> Vec<Outcome> {
    let next = AtomicUsize::new(0);
    let results = Mutex::new(Vec::with_capacity(jobs.len()));
    std::thread::scope(|s| {
        let (next, results) = (&next, &results);
        for mut p in pipelines {
            s.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(job) = jobs.get(i) else { break };
                let t0 = Instant::now();
                let r = (|| -> Result<Outcome> {
                    let frame = job.frame.load(&run.limits)?;
                    let o = p.run(&frame, &run.options)?;
                    if run.renders(job) {
                        out.write_render(job, &render(&frame, &o.result, &o.labels))?;
                    }
                    out.write(job, &o.result, &label_bytes(&o.labels))?;
                    Ok(done(job, &o.result, 1, t0))
                })();
                let o = r.unwrap_or_else(|e| failed(job, 1, e));
                on(&o);
                results.lock().unwrap().push(o);
            });
        }
    });
    results.into_inner().unwrap()
}
