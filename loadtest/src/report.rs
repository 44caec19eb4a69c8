//! A run's report: latency quantiles, the server's stage medians, the budgets it kept or
//! broke, as a table, JSON or an SVG plot.

use crate::load::Tally;
use crate::memory::Memory;
use crate::Args;
use hdrhistogram::Histogram;
use serde::Serialize;
use std::collections::BTreeMap;

#[derive(Serialize, Debug, Clone)]
pub(crate) struct Report {
    pub protocol: String,
    pub mode: String,
    pub target_rate: Option<f64>,
    pub concurrency: Option<usize>,
    pub duration_s: f64,
    pub sent: u64,
    pub completed: u64,
    pub throughput_rps: f64,
    /// Responses by outcome: "200", "429", "504", other statuses, "error".
    pub status: BTreeMap<String, u64>,
    pub error_rate: f64,
    /// Latency of the 200s, ms.
    pub latency_ms: BTreeMap<String, f64>,
    /// Median of the server's own per-stage timings (from the responses), ms.
    pub server_stages_ms: BTreeMap<String, f64>,
    pub budget_ok: bool,
    pub budget_failures: Vec<String>,
    /// The last transport error seen, if any.
    pub last_error: Option<String>,
    /// The server's resident memory, with --metrics-url.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memory: Option<Memory>,
    #[serde(skip)]
    pub over_time: Vec<(f64, f64)>,
}

pub(crate) fn latency_summary(h: &Histogram<u64>, ok: u64) -> BTreeMap<String, f64> {
    let mut latency = BTreeMap::new();
    if ok > 0 {
        for (name, q) in [("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("p99.9", 0.999)] {
            latency.insert(name.to_string(), h.value_at_quantile(q) as f64 / 1e3);
        }
        latency.insert("max".into(), h.max() as f64 / 1e3);
        latency.insert("mean".into(), h.mean() / 1e3);
    }
    latency
}

/// The server's median time per stage over the successful requests.
pub(crate) fn median_stages(stages: &BTreeMap<String, Vec<f64>>) -> BTreeMap<String, f64> {
    stages
        .iter()
        .map(|(k, v)| {
            let mut v = v.clone();
            v.sort_by(|a, b| a.total_cmp(b));
            (k.clone(), v[v.len() / 2])
        })
        .collect()
}

/// Each budget the run broke, in words (empty: within all of them).
pub(crate) fn budget_failures(
    args: &Args,
    latency: &BTreeMap<String, f64>,
    error_rate: f64,
    ok: u64,
    memory: Option<&Memory>,
) -> Vec<String> {
    let mut failures = Vec::new();
    if let (Some(b), Some(p99)) = (args.p99_ms, latency.get("p99")) {
        if *p99 > b {
            failures.push(format!("p99 {p99:.1} ms > {b} ms"));
        }
    }
    if let Some(b) = args.max_error_rate {
        if error_rate > b {
            failures.push(format!("error rate {error_rate:.3} > {b}"));
        }
    }
    if ok == 0 {
        failures.push("no successful request".into());
    }
    if let (Some(b), Some(m)) = (args.max_rss_growth_mb, memory) {
        if m.samples.len() < 2 {
            failures.push("no memory samples from --metrics-url".into());
        } else if m.growth_mb > b {
            failures.push(format!(
                "resident memory grew {:.1} MiB > {b} MiB",
                m.growth_mb
            ));
        }
    }
    failures
}

pub(crate) fn table(r: &Report) -> String {
    let mut s = format!(
        "{} {} | {} | {:.1} s: sent {}, completed {}, ok/s {:.2}, error rate {:.3}\n",
        r.protocol,
        r.mode,
        match (r.target_rate, r.concurrency) {
            (Some(x), _) => format!("open loop {x:.2} req/s"),
            (_, Some(c)) => format!("closed loop {c} clients"),
            _ => String::new(),
        },
        r.duration_s,
        r.sent,
        r.completed,
        r.throughput_rps,
        r.error_rate
    );
    s.push_str(&format!("  status: {:?}\n", r.status));
    s.push_str("  latency ms (200s, from scheduled start): ");
    s.push_str(
        &r.latency_ms
            .iter()
            .map(|(k, v)| format!("{k} {v:.1}"))
            .collect::<Vec<_>>()
            .join(", "),
    );
    s.push_str("\n  server stages ms (median): ");
    s.push_str(
        &[
            "queue",
            "decode",
            "segmentation",
            "detection",
            "fusion",
            "total",
        ]
        .iter()
        .filter_map(|k| r.server_stages_ms.get(*k).map(|v| format!("{k} {v:.1}")))
        .collect::<Vec<_>>()
        .join(", "),
    );
    if let Some(m) = &r.memory {
        s.push_str(&format!(
            "\n  server memory MiB: {:.1} after warm-up, {:.1} at the end (growth {:+.1}), max {:.1}, {} samples",
            m.baseline_mb,
            m.last_mb,
            m.growth_mb,
            m.max_mb,
            m.samples.len()
        ));
    }
    s.push_str(&format!(
        "\n  budget: {}\n",
        if r.budget_ok {
            "ok".to_string()
        } else {
            r.budget_failures.join("; ")
        }
    ));
    s
}

/// A dependency-free SVG scatter plot of latency (ms) against time (s).
pub(crate) fn svg(points: &[(f64, f64)], title: &str) -> String {
    let (w, h, m) = (800.0, 400.0, 50.0);
    let tmax = points.iter().map(|p| p.0).fold(1e-3, f64::max);
    let lmax = points.iter().map(|p| p.1).fold(1e-3, f64::max) * 1.05;
    let mut s = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{w}' height='{h}'><rect width='100%' height='100%' fill='white'/>\
         <text x='{m}' y='20' font-family='sans-serif' font-size='14'>{title}</text>\
         <line x1='{m}' y1='{}' x2='{}' y2='{}' stroke='black'/><line x1='{m}' y1='{m}' x2='{m}' y2='{}' stroke='black'/>\
         <text x='{}' y='{}' font-size='12' text-anchor='end'>{tmax:.1} s</text><text x='5' y='{}' font-size='12'>{lmax:.0} ms</text>",
        h - m, w - m, h - m, h - m, w - m, h - m + 15.0, m + 5.0
    );
    for (t, l) in points {
        let x = m + t / tmax * (w - 2.0 * m);
        let y = h - m - l / lmax * (h - 2.0 * m);
        s.push_str(&format!(
            "<circle cx='{x:.1}' cy='{y:.1}' r='1.5' fill='steelblue'/>"
        ));
    }
    s.push_str("</svg>\n");
    s
}

impl Report {
    /// The report of a run that sent `sent` requests in `elapsed` seconds, from its tally.
    pub(crate) fn of(
        args: &Args,
        rate: Option<f64>,
        sent: u64,
        elapsed: f64,
        t: &Tally,
        memory: Option<Memory>,
    ) -> Report {
        let completed: u64 = t.status.values().sum();
        let ok = t.status.get("200").copied().unwrap_or(0);
        let latency = latency_summary(t.hist.as_ref().unwrap(), ok);
        let error_rate = if completed > 0 {
            1.0 - ok as f64 / completed as f64
        } else {
            0.0
        };
        let failures = budget_failures(args, &latency, error_rate, ok, memory.as_ref());
        Report {
            protocol: format!("{:?}", args.protocol).to_lowercase(),
            mode: args.mode.clone(),
            target_rate: rate,
            concurrency: if rate.is_none() {
                args.concurrency.or(Some(1))
            } else {
                None
            },
            duration_s: elapsed,
            sent,
            completed,
            throughput_rps: ok as f64 / elapsed,
            status: t.status.clone(),
            error_rate,
            latency_ms: latency,
            server_stages_ms: median_stages(&t.stages),
            budget_ok: failures.is_empty(),
            budget_failures: failures,
            last_error: t.last_error.clone(),
            memory,
            over_time: t.over_time.clone(),
        }
    }
}
