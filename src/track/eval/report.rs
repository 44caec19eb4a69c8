//! eval-track's tables.

use super::ClassResult;

/// One markdown row a class and setting.
pub fn markdown(results: &[ClassResult]) -> String {
    let mut s = String::from(
        "| class | IoU | sAMOTA | AMOTA | AMOTP | MOTA | MOTP | IDS | FRAG | FP | FN | TP | threshold |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in results {
        let b = &r.best;
        s.push_str(&format!(
            "| {} | {} {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} | {} | {} | {} | {:.3} |\n",
            r.class.name(),
            match r.space {
                super::Space::Box3d => "3D",
                super::Space::Box2d => "2D",
            },
            r.min_overlap,
            100.0 * r.samota,
            100.0 * r.amota,
            100.0 * r.amotp,
            100.0 * r.mota,
            100.0 * r.motp,
            b.ids,
            b.frag,
            b.fp,
            b.fn_,
            b.tp,
            r.best_threshold
        ));
    }
    s
}
