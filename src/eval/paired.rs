//! The paired table of `--explain`: between `ryolo` and each other run, the labelled objects
//! one finds and the other loses, each with the stage where the loser lost it. The runs go
//! over the same frames and labels in the same order, so their explanations pair by position.

use super::explain::{Explanation, Labelled, Stage};
use serde::Serialize;
use std::collections::BTreeMap;

/// The run every other run is paired with.
pub const OURS: &str = "ryolo";

/// One labelled object found by one run of a pair and lost by the other.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PairedRow {
    pub frame: String,
    pub kind: String,
    pub box_height_px: f32,
    pub points: usize,
    pub found_by: String,
    pub lost_by: String,
    /// Where the run that lost it lost it.
    pub stage: Stage,
}

/// By pair (`ryolo vs RUN`): the objects one of the two finds and the other loses.
pub type Paired = BTreeMap<String, Vec<PairedRow>>;

pub fn paired(runs: &BTreeMap<String, Explanation>) -> Paired {
    let mut out = Paired::new();
    let Some(ours) = runs.get(OURS) else {
        return out;
    };
    for (name, theirs) in runs.iter().filter(|(n, _)| n.as_str() != OURS) {
        let mut rows = Vec::new();
        for (a, b) in ours.labelled.iter().zip(&theirs.labelled) {
            debug_assert_eq!((&a.frame, &a.kind), (&b.frame, &b.kind));
            let row = |found: &str, lost: (&str, &Labelled)| PairedRow {
                frame: lost.1.frame.clone(),
                kind: lost.1.kind.clone(),
                box_height_px: lost.1.box_height_px,
                points: lost.1.points,
                found_by: found.to_string(),
                lost_by: lost.0.to_string(),
                stage: lost.1.stage,
            };
            match (a.stage == Stage::Found, b.stage == Stage::Found) {
                (true, false) => rows.push(row(OURS, (name, b))),
                (false, true) => rows.push(row(name, (OURS, a))),
                _ => {}
            }
        }
        out.insert(format!("{OURS} vs {name}"), rows);
    }
    out
}

pub fn markdown(p: &Paired) -> String {
    let mut s = String::new();
    for (pair, rows) in p {
        s.push_str(&format!(
            "\nPaired, {pair}: labelled objects one finds and the other loses ({} found by {OURS} only, {} by the other only)\n\n",
            rows.iter().filter(|r| r.found_by == OURS).count(),
            rows.iter().filter(|r| r.found_by != OURS).count()
        ));
        if rows.is_empty() {
            continue;
        }
        s.push_str("| frame | type | px | points | found by | lost by | stage |\n|---|---|---|---|---|---|---|\n");
        for r in rows {
            s.push_str(&format!(
                "| {} | {} | {:.0} | {} | {} | {} | {} |\n",
                r.frame,
                r.kind,
                r.box_height_px,
                r.points,
                r.found_by,
                r.lost_by,
                r.stage.key()
            ));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labelled(frame: &str, kind: &str, stage: Stage) -> Labelled {
        Labelled {
            frame: frame.into(),
            kind: kind.into(),
            box_height_px: 30.0,
            small: true,
            points: 12,
            ground_points: 0,
            clustered_points: 12,
            cluster: None,
            priority: None,
            region: None,
            best_detection: None,
            stage,
        }
    }

    #[test]
    fn each_object_one_run_finds_and_the_other_loses_is_listed_once() {
        let run = |stages: [Stage; 3]| Explanation {
            labelled: vec![
                labelled("000001", "Car", stages[0]),
                labelled("000001", "Pedestrian", stages[1]),
                labelled("000002", "Cyclist", stages[2]),
            ],
            ..Explanation::default()
        };
        let mut runs = BTreeMap::new();
        runs.insert(
            "ryolo".to_string(),
            run([Stage::Found, Stage::WrongClass, Stage::Found]),
        );
        runs.insert(
            "full-native".to_string(),
            run([Stage::NoDetection, Stage::Found, Stage::Found]),
        );
        let p = paired(&runs);
        let rows = &p["ryolo vs full-native"];
        assert_eq!(rows.len(), 2, "{rows:?}");
        assert_eq!(
            (
                rows[0].kind.as_str(),
                rows[0].found_by.as_str(),
                rows[0].stage
            ),
            ("Car", "ryolo", Stage::NoDetection)
        );
        assert_eq!(
            (
                rows[1].kind.as_str(),
                rows[1].lost_by.as_str(),
                rows[1].stage
            ),
            ("Pedestrian", "ryolo", Stage::WrongClass)
        );
        let md = markdown(&p);
        assert!(
            md.contains("(1 found by ryolo only, 1 by the other only)"),
            "{md}"
        );
        assert!(
            md.contains("| 000001 | Pedestrian | 30 | 12 | full-native | ryolo | wrong_class |"),
            "{md}"
        );
    }
}
