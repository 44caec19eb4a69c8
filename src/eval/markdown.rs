//! `ryolo eval`'s markdown: one table, a column per run.

use super::kitti_ap::{Difficulty, Evaluated};
use super::report::{ModeReport, Report, Table};

/// The report as markdown tables, modes side by side.
pub fn markdown(r: &Report) -> String {
    let mut t = Rows {
        report: r,
        modes: r.modes.keys().collect(),
        text: format!(
            "KITTI 2D AP on {} frames (percent; R40 = devkit 40-point, curve = 40-point over the whole PR curve; AP from score threshold {}, the rest at {})\n\n",
            r.frames, r.thresholds.ap, r.thresholds.operating
        ),
    };
    t.header();
    ap_rows(&mut t);
    small_object_rows(&mut t);
    box_rows(&mut t);
    visibility_rows(&mut t);
    cost_rows(&mut t);
    for (run, m) in &r.modes {
        t.text.push('\n');
        t.text
            .push_str(&super::confusion::markdown(run, &m.confusion));
    }
    t.text
}

/// A markdown table with a column per mode and a last `n_gt` column.
struct Rows<'a> {
    report: &'a Report,
    modes: Vec<&'a String>,
    text: String,
}

impl Rows<'_> {
    fn header(&mut self) {
        self.text.push_str("| metric |");
        for m in &self.modes {
            self.text.push_str(&format!(" {m} |"));
        }
        self.text.push_str(" n_gt |\n|---|");
        for _ in &self.modes {
            self.text.push_str("---|");
        }
        self.text.push_str("---|\n");
    }

    /// One row: `name`, `cell` of each mode, then `n_gt` (empty where it does not apply).
    fn row_n(&mut self, name: &str, cell: impl Fn(&ModeReport) -> String, n_gt: Option<usize>) {
        self.text.push_str(&format!("| {name} |"));
        for m in &self.modes {
            self.text
                .push_str(&format!(" {} |", cell(&self.report.modes[*m])));
        }
        match n_gt {
            Some(n) => self.text.push_str(&format!(" {n} |\n")),
            None => self.text.push_str(" |\n"),
        }
    }

    fn row(&mut self, name: &str, cell: impl Fn(&ModeReport) -> String) {
        self.row_n(name, cell, None);
    }
}

/// Which of a mode's AP tables a row shows.
type TableOf = fn(&ModeReport) -> &Table;

fn ap_rows(t: &mut Rows) {
    let at_op = format!("curve at {}", t.report.thresholds.operating);
    for class in Evaluated::ALL {
        for diff in Difficulty::ALL {
            let (k, d) = (class.key(), diff.key());
            let tables: [(&str, TableOf); 3] = [
                ("R40", |m| &m.ap),
                ("curve", |m| &m.ap_curve),
                (&at_op, |m| &m.ap_curve_operating),
            ];
            for (name, table) in tables {
                let n_gt = t.modes.last().map_or(0, |m| t.report.modes[*m].n_gt[k][d]);
                let name = format!("{} {d} AP {name}", class.kitti_name());
                t.row_n(&name, |m| format!("{:.1}", table(m)[k][d]), Some(n_gt));
            }
        }
    }
}

fn small_object_rows(t: &mut Rows) {
    t.row("small objects recall % (found / n)", |m| {
        let o = &m.small_objects;
        format!("{:.1} ({}/{})", o.recall, o.found, o.count)
    });
    t.row("small objects precision % (TP / TP+FP)", |m| {
        let o = &m.small_objects;
        format!("{:.1} ({}/{})", o.precision, o.tp, o.tp + o.fp)
    });
    t.row("small objects (count)", |m| {
        m.small_objects.count.to_string()
    });
}

fn box_rows(t: &mut Rows) {
    t.row("3D centre error median m", |m| {
        format!("{:.2}", m.center_error_m.median)
    });
    t.row("3D centre error p90 m", |m| {
        format!("{:.2}", m.center_error_m.p90)
    });
    t.row("3D matches (count)", |m| m.center_error_m.count.to_string());
    for class in Evaluated::ALL {
        let (k, name) = (class.key(), class.kitti_name());
        t.row(&format!("{name} BEV IoU >= 0.5 (of 3D matches)"), |m| {
            let b = &m.boxes_3d[k];
            format!("{}/{}", b.bev_iou_50, b.matched)
        });
        t.row(
            &format!("{name} heading within 30 deg % (n, >= 50 points)"),
            |m| {
                let b = &m.boxes_3d[k];
                format!("{:.0} ({})", b.heading_within_30, b.heading_count)
            },
        );
        t.row(&format!("{name} heading error median deg"), |m| {
            format!("{:.1}", m.boxes_3d[k].heading_median_deg)
        });
        t.row(
            &format!("{name} facing within 30 deg over the whole turn % (same n)"),
            |m| format!("{:.0}", m.boxes_3d[k].direction_within_30),
        );
        t.row(&format!("{name} facing known: within 30 deg / said"), |m| {
            let b = &m.boxes_3d[k];
            format!("{}/{}", b.facing_known_within_30, b.facing_known)
        });
    }
}

fn visibility_rows(t: &mut Rows) {
    let pair = |(a, b): (usize, usize)| format!("{a}/{b}");
    t.row("occlusion: labelled 0 estimated visible", |m| {
        pair(m.visibility.visible)
    });
    t.row("occlusion: labelled 1-2 estimated occluded", |m| {
        pair(m.visibility.occluded)
    });
    t.row("truncation: labelled 0 / over 0 estimated so", |m| {
        format!(
            "{} / {}",
            pair(m.visibility.whole),
            pair(m.visibility.truncated)
        )
    });
    t.row("truncation error median (labelled over 0)", |m| {
        format!("{:.2}", m.visibility.truncation_error_median)
    });
    t.row("points in boxes with right class %", |m| {
        format!("{:.1}", m.point_labels.inside_correct)
    });
    t.row("points outside boxes labelled object %", |m| {
        format!("{:.2}", m.point_labels.outside_as_object)
    });
}

fn cost_rows(t: &mut Rows) {
    t.row("detector tensor pixels per frame (mean)", |m| {
        format!("{:.0}", m.detector.pixels_per_frame)
    });
    t.row("detector tensor pixels, costliest frame", |m| {
        format!(
            "{} ({})",
            m.detector.max_pixels, m.detector.max_pixels_frame
        )
    });
    t.row("detector runs per frame (mean)", |m| {
        format!("{:.2}", m.detector.runs_per_frame)
    });
    for stage in [
        "segmentation",
        "regions",
        "preprocess",
        "inference",
        "detection",
        "fusion",
        "total",
    ] {
        t.row(&format!("median {stage} ms"), |m| {
            format!(
                "{:.2}",
                m.timings_ms.get(stage).copied().unwrap_or(f64::NAN)
            )
        });
    }
    let total = |m: &ModeReport| m.timings_ms.get("total").copied().unwrap_or(f64::NAN);
    if let Some(native) = t.report.modes.get("full-native") {
        let native = total(native);
        t.row("median total / full-native's", |m| {
            format!("{:.2}", total(m) / native)
        });
    }
    t.row("slowest total ms (frame)", |m| {
        format!("{:.2} ({})", m.tail.slowest_total_ms, m.tail.slowest_frame)
    });
    t.row("slowest / median total", |m| {
        format!("{:.2}", m.tail.slowest_over_median)
    });
}
