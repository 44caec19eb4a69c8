//! `--explain` as markdown.

use super::{Counts, Explanation, Labelled, Stage, Support};
use std::collections::BTreeMap;

/// The explanation of every run as markdown: counts per stage and per support, runs side by
/// side, then the lost small objects of each run.
pub fn markdown(runs: &BTreeMap<String, Explanation>) -> String {
    let names: Vec<&String> = runs.keys().collect();
    let mut s = String::new();
    let mut table =
        |title: &str, first: &str, rows: &[&'static str], get: &dyn Fn(&Explanation) -> &Counts| {
            s.push_str(&format!("\n{title}\n\n| {first} |"));
            for n in &names {
                s.push_str(&format!(" {n} |"));
            }
            s.push_str(&format!("\n|---|{}\n", "---|".repeat(names.len())));
            for row in rows {
                s.push_str(&format!("| {row} |"));
                for n in &names {
                    let (a, b) = get(&runs[*n]).get(*row).copied().unwrap_or_default();
                    s.push_str(&format!(" {a} / {b} |"));
                }
                s.push('\n');
            }
        };
    table(
        "Where labelled objects were lost (all / small; first failing stage)",
        "stage",
        &Stage::ALL.map(Stage::key),
        &|e| &e.stages,
    );
    table(
        "What false positives sat on (all / small; score at or above the operating threshold)",
        "support",
        &Support::ALL.map(Support::key),
        &|e| &e.false_positives,
    );
    s.push_str("| of them over a label of another type (Van, DontCare, ...) |");
    for n in &names {
        let k = runs[*n]
            .false_positive_list
            .iter()
            .filter(|f| f.over_label.is_some())
            .count();
        s.push_str(&format!(" {k} |"));
    }
    s.push('\n');
    for n in &names {
        s.push_str(&lost_small(n, &runs[*n]));
    }
    s
}

/// The small labelled objects a run lost, as a markdown table (empty when none).
fn lost_small(run: &str, e: &Explanation) -> String {
    let lost: Vec<&Labelled> = e
        .labelled
        .iter()
        .filter(|l| l.small && l.stage != Stage::Found)
        .collect();
    if lost.is_empty() {
        return String::new();
    }
    let mut s = format!("\nSmall objects lost by {run}:\n\n| frame | type | px | points | stage | best detection |\n|---|---|---|---|---|---|\n");
    for l in lost {
        let best = l.best_detection.as_ref().map_or("-".to_string(), |d| {
            format!("{} {:.2} (IoU {:.2})", d.class, d.score, d.iou)
        });
        s.push_str(&format!(
            "| {} | {} | {:.0} | {} | {} | {} |\n",
            l.frame,
            l.kind,
            l.box_height_px,
            l.points,
            l.stage.key(),
            best
        ));
    }
    s
}
