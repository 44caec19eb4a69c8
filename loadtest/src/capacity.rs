//! `--find-capacity`: the highest open-loop rate that keeps every budget.

use crate::load::run_once;
use crate::report::{table, Report};
use crate::target::{Client, Frame};
use crate::Args;
use std::sync::Arc;

/// `--find-capacity`: open-loop runs at rates 1.25x apart until one breaks a budget; true when
/// some rate kept them all.
pub(crate) async fn find_capacity(
    args: &Args,
    frames: Arc<Vec<Frame>>,
    client: Client,
) -> anyhow::Result<bool> {
    let mut rate = args.rate.unwrap_or(1.0);
    let mut best: Option<Report> = None;
    let mut steps = Vec::new();
    for _ in 0..20 {
        let r = run_once(args, frames.clone(), client.clone(), Some(rate)).await;
        if !args.json {
            print!("{}", table(&r));
        }
        steps.push(r.clone());
        if !r.budget_ok {
            break;
        }
        best = Some(r);
        rate *= 1.25;
    }
    let cap = best.as_ref().and_then(|b| b.target_rate);
    if args.json {
        let report = serde_json::json!({"capacity_rps": cap, "steps": steps});
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "capacity: {}",
            cap.map(|c| format!("{c:.2} req/s within the budget"))
                .unwrap_or("none".into())
        );
    }
    Ok(cap.is_some())
}
