//! The in-process runner: one thread per pipeline.

use super::report::{done, failed};
use super::{Job, OutDir, Outcome, RunOptions};
use crate::class::label_bytes;
use crate::error::Result;
use crate::pipeline::Pipeline;
use crate::render::render;
use std::panic::{catch_unwind, AssertUnwindSafe};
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
                // A full disk stops the run: the frames left are not attempted.
                if out.full().is_some() {
                    break;
                }
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(job) = jobs.get(i) else { break };
                let t0 = Instant::now();
                // A panic in one frame's pipeline fails that frame, as in the server's pool; the
                // thread and its pipeline go on with the next.
                let r = catch_unwind(AssertUnwindSafe(|| -> Result<Outcome> {
                    let frame = job.frame.load(&run.limits)?;
                    let o = p.run(&frame, &run.options)?;
                    if run.renders(job) {
                        out.write_render(job, &render(&frame, &o.result, &o.labels))?;
                    }
                    out.write(job, &o.result, &label_bytes(&o.labels))?;
                    Ok(done(job, &o.result, 1, t0))
                }));
                let o = match r {
                    Ok(r) => r.unwrap_or_else(|e| failed(job, 1, e)),
                    Err(panic) => failed(
                        job,
                        1,
                        format!(
                            "the pipeline failed on this frame: {}",
                            crate::error::panic_message(&*panic)
                        ),
                    ),
                };
                on(&o);
                results.lock().unwrap().push(o);
            });
        }
    });
    results.into_inner().unwrap()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::{Mode, Options};
    use crate::detect::{Detector, RawDetection, TensorShape};
    use crate::frame::FrameFiles;
    use crate::label::Status;
    use crate::pipeline::Config;
    use crate::segment::synthetic::{camera, flat, scan, CAR};
    use std::path::Path;

    /// Panics on its first inference, then sees nothing.
    struct PanicsOnce(bool);

    impl Detector for PanicsOnce {
        fn name(&self) -> &str {
            "panics-once"
        }
        fn sha256(&self) -> &str {
            "0"
        }
        fn infer(&mut self, _: &[f32], _: TensorShape, _: f32) -> Result<Vec<RawDetection>> {
            if !std::mem::replace(&mut self.0, true) {
                panic!("injected panic");
            }
            Ok(vec![])
        }
    }

    /// A synthetic frame (a car on flat ground, a grey image) written as KITTI files.
    fn write_frame(dir: &Path, name: &str) -> FrameFiles {
        let f = |ext: &str| dir.join(format!("{name}.{ext}"));
        let points: Vec<u8> = scan(flat, &[CAR], 720)
            .iter()
            .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
            .collect();
        std::fs::write(f("bin"), points).unwrap();
        image::RgbImage::from_pixel(1242, 375, image::Rgb([90, 90, 90]))
            .save(f("png"))
            .unwrap();
        std::fs::write(f("txt"), camera().to_kitti_text()).unwrap();
        FrameFiles {
            name: name.into(),
            points: f("bin"),
            image: f("png"),
            calib: vec![f("txt")],
            oxts: None,
        }
    }

    #[test]
    fn a_frame_whose_pipeline_panics_fails_and_the_next_is_labelled() {
        let dir = std::env::temp_dir().join(format!("ryolo-local-panic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let jobs: Vec<Job> = ["000000", "000001"]
            .iter()
            .enumerate()
            .map(|(index, name)| Job {
                drive: String::new(),
                index,
                frame: write_frame(&dir, name),
            })
            .collect();
        let out = OutDir::create(&dir.join("out")).unwrap();
        let config = Config::default();
        let run = RunOptions {
            options: Options {
                mode: Mode::FullNative,
                ..Options::default()
            },
            limits: config.limits,
            render_every: 0,
        };
        let pipeline = Pipeline::new(Box::new(PanicsOnce(false)), config);
        let outcomes = run_local(&jobs, &out, vec![pipeline], &run, &|_| {});
        let status: Vec<_> = outcomes
            .iter()
            .map(|o| (o.id.as_str(), &o.status))
            .collect();
        assert_eq!(outcomes.len(), 2, "{status:?}");
        assert!(
            matches!(&outcomes[0].status, Status::Failed(e) if e.contains("injected panic")),
            "{status:?}"
        );
        assert!(
            matches!(outcomes[1].status, Status::Done { .. }),
            "{status:?}"
        );
        assert!(out.is_done(&jobs[1]) && !out.is_done(&jobs[0]));
        std::fs::remove_dir_all(dir).unwrap();
    }
}
