//! Golden snapshot: the whole pipeline on all 22 shared KITTI frames in every mode, reduced to
//! a digest of the per-point labels and the objects (class, source, box rounded to whole
//! pixels, point count) and compared with `tests/golden/snapshot.txt`.
//!
//! A change that alters results on purpose updates the file in its own commit and says why:
//!
//! ```sh
//! RYOLO_UPDATE_GOLDEN=1 cargo test --test golden
//! ```
//!
//! The model runs on one ONNX Runtime thread, so the same machine gives the same bytes; on a
//! processor with other SIMD kernels a box may round the other way, and the diff shows it.

mod common;

use ryolo::api::{Mode, Options};
use sha2::{Digest, Sha256};
use std::fmt::Write;
use std::path::PathBuf;

fn snapshot_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/snapshot.txt")
}

fn describe(id: &str, mode: Mode, r: &ryolo::api::DetectResult, labels: &[u8]) -> String {
    let digest = Sha256::digest(labels);
    let hex: String = digest[..8].iter().map(|b| format!("{b:02x}")).collect();
    let mut s = format!(
        "{id} {mode} labels={hex} points={} clusters={} regions={} objects={}\n",
        labels.len(),
        r.segmentation.clusters_kept,
        r.regions.len(),
        r.objects.len()
    );
    for reg in &r.regions {
        let b = reg.box_2d;
        writeln!(
            s,
            "  region [{} {} {} {}] x{}",
            b.x1, b.y1, b.x2, b.y2, reg.scale
        )
        .unwrap();
    }
    for o in &r.objects {
        let b = o.box_2d;
        writeln!(
            s,
            "  {} {:?} [{:.0} {:.0} {:.0} {:.0}] pts={} clusters={:?}",
            o.class, o.source, b.x1, b.y1, b.x2, b.y2, o.num_points, o.clusters
        )
        .unwrap();
    }
    s
}

#[test]
fn all_frames_all_modes_match_the_snapshot() {
    let Some(a) = common::assets() else { return };
    let mut p = a.pipeline();
    let ids = ryolo::frame::kitti_frame_ids(&a.kitti).unwrap();
    assert_eq!(ids.len(), 22, "the shared set has 22 frames");
    let mut got = String::new();
    for id in &ids {
        let frame = a.paths(id).load(&Default::default()).unwrap();
        for mode in Mode::ALL {
            let opts = Options {
                mode,
                ..Options::default()
            };
            let out = p.run(&frame, &opts).unwrap();
            let labels = ryolo::class::label_bytes(&out.labels);
            got.push_str(&describe(id, mode, &out.result, &labels));
        }
    }
    let path = snapshot_path();
    if std::env::var("RYOLO_UPDATE_GOLDEN").as_deref() == Ok("1") {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &got).unwrap();
        eprintln!("wrote {}", path.display());
        return;
    }
    let want = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e}; create it with RYOLO_UPDATE_GOLDEN=1",
            path.display()
        )
    });
    if got != want {
        let diff: Vec<String> = want
            .lines()
            .zip(got.lines())
            .filter(|(w, g)| w != g)
            .take(20)
            .map(|(w, g)| format!("- {w}\n+ {g}"))
            .collect();
        panic!(
            "results differ from {} ({} vs {} lines); first differences:\n{}\n\
             If the change is on purpose: RYOLO_UPDATE_GOLDEN=1 and commit the file alone, \
             saying why.",
            path.display(),
            want.lines().count(),
            got.lines().count(),
            diff.join("\n")
        );
    }
}
