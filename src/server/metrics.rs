//! Prometheus metrics of the service (names follow the conventions: `_total`, `_seconds`).

use prometheus::{
    exponential_buckets, Encoder, Gauge, HistogramOpts, HistogramVec, IntCounterVec, IntGauge,
    IntGaugeVec, Opts, Registry, TextEncoder,
};

pub struct Metrics {
    pub registry: Registry,
    pub requests: IntCounterVec,
    pub latency: HistogramVec,
    pub stage: HistogramVec,
    pub queue_depth: IntGauge,
    pub in_flight: IntGauge,
    pub rejections: IntCounterVec,
    pub workers: IntGauge,
    pub model_load: Gauge,
    pub frames: IntCounterVec,
    pub build: IntGaugeVec,
    /// Resident memory, read from /proc at each scrape (Linux), so soak tests and dashboards
    /// see leaks; the standard name, as Prometheus' process collectors use it.
    pub resident: IntGauge,
    /// Open connections by listener (`http`, `grpc`), and those closed at once over the cap.
    pub connections: IntGaugeVec,
    pub connections_refused: IntCounterVec,
}

/// VmRSS of this process in bytes (Linux; `None` elsewhere).
pub fn resident_bytes() -> Option<i64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: i64 = s
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb * 1024)
}

impl Metrics {
    pub fn new() -> Metrics {
        let registry = Registry::new();
        let requests = IntCounterVec::new(
            Opts::new(
                "ryolo_requests_total",
                "Requests by front end, route, method and status",
            ),
            &["protocol", "route", "method", "status"],
        )
        .unwrap();
        let buckets = exponential_buckets(0.002, 1.6, 20).unwrap();
        let latency = HistogramVec::new(
            HistogramOpts::new(
                "ryolo_request_duration_seconds",
                "End-to-end request latency",
            )
            .buckets(buckets.clone()),
            &["protocol", "route"],
        )
        .unwrap();
        let stage = HistogramVec::new(
            HistogramOpts::new(
                "ryolo_stage_duration_seconds",
                "Time per pipeline stage (and queue wait)",
            )
            .buckets(buckets),
            &["stage"],
        )
        .unwrap();
        let queue_depth = IntGauge::new("ryolo_queue_depth", "Jobs waiting for a worker").unwrap();
        let in_flight = IntGauge::new("ryolo_jobs_in_flight", "Jobs running on a worker").unwrap();
        let rejections = IntCounterVec::new(
            Opts::new(
                "ryolo_rejections_total",
                "Requests refused or failed, by reason",
            ),
            &["reason"],
        )
        .unwrap();
        let workers = IntGauge::new("ryolo_workers", "Pipeline workers alive").unwrap();
        let model_load = Gauge::new(
            "ryolo_model_load_seconds",
            "Time to load and warm up the model (all workers)",
        )
        .unwrap();
        let frames = IntCounterVec::new(
            Opts::new("ryolo_frames_total", "Frames processed, by mode"),
            &["mode"],
        )
        .unwrap();
        let build = IntGaugeVec::new(
            Opts::new("ryolo_build_info", "Build information"),
            &["version"],
        )
        .unwrap();
        let resident = IntGauge::new(
            "process_resident_memory_bytes",
            "Resident memory size in bytes",
        )
        .unwrap();
        let connections = IntGaugeVec::new(
            Opts::new("ryolo_connections", "Open connections, by listener"),
            &["front"],
        )
        .unwrap();
        let connections_refused = IntCounterVec::new(
            Opts::new(
                "ryolo_connections_refused_total",
                "Connections closed at once because max_connections were open",
            ),
            &["front"],
        )
        .unwrap();
        for front in ["http", "grpc"] {
            connections.with_label_values(&[front]).set(0);
            connections_refused.with_label_values(&[front]).inc_by(0);
        }
        for c in [
            Box::new(requests.clone()) as Box<dyn prometheus::core::Collector>,
            Box::new(latency.clone()),
            Box::new(stage.clone()),
            Box::new(queue_depth.clone()),
            Box::new(in_flight.clone()),
            Box::new(rejections.clone()),
            Box::new(workers.clone()),
            Box::new(model_load.clone()),
            Box::new(frames.clone()),
            Box::new(build.clone()),
            Box::new(resident.clone()),
            Box::new(connections.clone()),
            Box::new(connections_refused.clone()),
        ] {
            registry.register(c).unwrap();
        }
        build.with_label_values(&[crate::api::VERSION]).set(1);
        Metrics {
            registry,
            requests,
            latency,
            stage,
            queue_depth,
            in_flight,
            rejections,
            workers,
            model_load,
            frames,
            build,
            resident,
            connections,
            connections_refused,
        }
    }

    pub fn render(&self) -> String {
        if let Some(b) = resident_bytes() {
            self.resident.set(b);
        }
        let mut buf = Vec::new();
        TextEncoder::new()
            .encode(&self.registry.gather(), &mut buf)
            .unwrap();
        String::from_utf8(buf).unwrap()
    }

    pub fn observe_result(&self, r: &crate::api::DetectResult) {
        for (name, ms) in r.timings_ms.stages() {
            self.stage.with_label_values(&[name]).observe(ms / 1e3);
        }
        self.frames.with_label_values(&[r.mode.as_str()]).inc();
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Metrics::new()
    }
}
