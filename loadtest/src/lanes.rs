//! `--lane NAME=RATE`: several API keys loading one server at once, each at its own open-loop
//! rate with its own budgets and report, so a key's share can be measured under another
//! key's flood.

use crate::load::run_once;
use crate::report::{table, Report};
use crate::target::{connect, Frame};
use crate::Args;
use std::sync::Arc;

/// One lane as given on the command line: `NAME=RATE[,p99=MS][,errors=SHARE]`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Lane {
    pub name: String,
    pub rate: f64,
    pub p99_ms: Option<f64>,
    pub max_error_rate: Option<f64>,
}

impl std::str::FromStr for Lane {
    type Err = String;

    fn from_str(s: &str) -> Result<Lane, String> {
        let mut parts = s.split(',');
        let head = parts.next().unwrap_or_default();
        let (name, rate) = head
            .split_once('=')
            .ok_or_else(|| format!("--lane {s:?}: not NAME=RATE[,p99=MS][,errors=SHARE]"))?;
        let number = |what: &str, v: &str| {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x >= 0.0)
                .ok_or_else(|| format!("--lane {s:?}: {what} {v:?} is not a number >= 0"))
        };
        let mut lane = Lane {
            name: name.trim().to_string(),
            rate: number("rate", rate)?,
            p99_ms: None,
            max_error_rate: None,
        };
        if lane.name.is_empty() || lane.rate <= 0.0 {
            return Err(format!(
                "--lane {s:?}: a name and a rate above 0 are needed"
            ));
        }
        for part in parts {
            match part.split_once('=') {
                Some(("p99", v)) => lane.p99_ms = Some(number("p99", v)?),
                Some(("errors", v)) => lane.max_error_rate = Some(number("errors", v)?),
                _ => {
                    return Err(format!(
                        "--lane {s:?}: {part:?} is not p99=MS or errors=SHARE"
                    ))
                }
            }
        }
        Ok(lane)
    }
}

/// The keys by name from `--keys FILE` (the server's key file format), read once.
fn key_file(args: &Args) -> anyhow::Result<Option<Vec<(String, String)>>> {
    let Some(path) = &args.keys else {
        return Ok(None);
    };
    let named = |e: String| anyhow::anyhow!("--keys {}: {e}", path.display());
    let text = std::fs::read_to_string(path).map_err(|e| named(e.to_string()))?;
    Ok(Some(ryolo::api::key_file_entries(&text).map_err(named)?))
}

/// The key a lane sends: its name's entry in the key file, else `--api-key` for every lane.
fn key_of(
    args: &Args,
    keys: Option<&[(String, String)]>,
    lane: &Lane,
) -> anyhow::Result<Option<String>> {
    let Some(keys) = keys else {
        return Ok(args.api_key.clone());
    };
    let key = keys
        .iter()
        .find(|(name, _)| *name == lane.name)
        .map(|(_, key)| key.clone())
        .ok_or_else(|| {
            let file = args
                .keys
                .as_deref()
                .unwrap_or(std::path::Path::new("--keys"));
            anyhow::anyhow!(
                "--lane {}: no key of that name in {}",
                lane.name,
                file.display()
            )
        })?;
    Ok(Some(key))
}

#[derive(serde::Serialize)]
struct LaneReport {
    lane: String,
    #[serde(flatten)]
    report: Report,
}

/// Runs every lane at once for `--duration`; true when each kept its budgets.
pub(crate) async fn run_lanes(args: &Args, frames: Arc<Vec<Frame>>) -> anyhow::Result<bool> {
    let keys = key_file(args)?;
    let mut runs = Vec::new();
    for (k, lane) in args.lanes.iter().enumerate() {
        let mut a = args.clone();
        a.api_key = key_of(args, keys.as_deref(), lane)?;
        a.rate = Some(lane.rate);
        a.p99_ms = lane.p99_ms.or(args.p99_ms);
        a.max_error_rate = lane.max_error_rate.or(args.max_error_rate);
        // The server's memory is one figure: the first lane samples it.
        if k > 0 {
            a.metrics_url = None;
            a.max_rss_growth_mb = None;
        }
        let client = connect(&a).await?;
        let frames = frames.clone();
        let name = lane.name.clone();
        runs.push(tokio::spawn(async move {
            let report = run_once(&a, frames, client, a.rate).await;
            LaneReport { lane: name, report }
        }));
    }
    let mut reports = Vec::new();
    for r in runs {
        reports.push(r.await?);
    }
    if args.json {
        let all = serde_json::json!({ "lanes": reports });
        println!("{}", serde_json::to_string_pretty(&all)?);
    } else {
        for r in &reports {
            print!("lane {}: {}", r.lane, table(&r.report));
        }
    }
    Ok(reports.iter().all(|r| r.report.budget_ok))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lane_parses_with_its_budgets_and_bad_ones_are_named() {
        let l: Lane = "light=3.5,p99=200,errors=0".parse().unwrap();
        assert_eq!(
            l,
            Lane {
                name: "light".into(),
                rate: 3.5,
                p99_ms: Some(200.0),
                max_error_rate: Some(0.0),
            }
        );
        let flood: Lane = "flood=150".parse().unwrap();
        assert_eq!((flood.p99_ms, flood.max_error_rate), (None, None));
        for bad in [
            "light",
            "=3",
            "light=0",
            "light=x",
            "light=3,p90=1",
            "light=3,p99=-1",
        ] {
            assert!(bad.parse::<Lane>().is_err(), "{bad}");
        }
    }
}
