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
    /// Per API key (names are bounded by the key file): jobs held now, taken, and refused
    /// over the key's share or a full pool.
    pub key_jobs: IntGaugeVec,
    pub key_taken: IntCounterVec,
    pub key_refused: IntCounterVec,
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

/// Each metric is made and registered in one place, so none can be declared and left out of
/// the registry.
fn register<C: prometheus::core::Collector + Clone + 'static>(registry: &Registry, c: C) -> C {
    registry.register(Box::new(c.clone())).unwrap();
    c
}

fn counters(registry: &Registry, name: &str, help: &str, labels: &[&str]) -> IntCounterVec {
    register(
        registry,
        IntCounterVec::new(Opts::new(name, help), labels).unwrap(),
    )
}

fn gauge(registry: &Registry, name: &str, help: &str) -> IntGauge {
    register(registry, IntGauge::new(name, help).unwrap())
}

fn seconds(registry: &Registry, name: &str, help: &str) -> Gauge {
    register(registry, Gauge::new(name, help).unwrap())
}

fn gauges(registry: &Registry, name: &str, help: &str, labels: &[&str]) -> IntGaugeVec {
    register(
        registry,
        IntGaugeVec::new(Opts::new(name, help), labels).unwrap(),
    )
}

fn histograms(registry: &Registry, name: &str, help: &str, labels: &[&str]) -> HistogramVec {
    let buckets = exponential_buckets(0.002, 1.6, 20).unwrap();
    let opts = HistogramOpts::new(name, help).buckets(buckets);
    register(registry, HistogramVec::new(opts, labels).unwrap())
}

/// Open connections and those refused at `max_connections`, by listener.
fn connection_metrics(r: &Registry) -> (IntGaugeVec, IntCounterVec) {
    let open = gauges(
        r,
        "ryolo_connections",
        "Open connections, by listener",
        &["front"],
    );
    let refused = counters(
        r,
        "ryolo_connections_refused_total",
        "Connections closed at once because max_connections were open",
        &["front"],
    );
    (open, refused)
}

impl Metrics {
    pub fn new() -> Metrics {
        let r = Registry::new();
        let (connections, connections_refused) = connection_metrics(&r);
        let m = Metrics {
            requests: counters(
                &r,
                "ryolo_requests_total",
                "Requests by front end, route, method and status",
                &["protocol", "route", "method", "status"],
            ),
            latency: histograms(
                &r,
                "ryolo_request_duration_seconds",
                "End-to-end request latency",
                &["protocol", "route"],
            ),
            stage: histograms(
                &r,
                "ryolo_stage_duration_seconds",
                "Time per pipeline stage (and queue wait)",
                &["stage"],
            ),
            queue_depth: gauge(&r, "ryolo_queue_depth", "Jobs waiting for a worker"),
            in_flight: gauge(&r, "ryolo_jobs_in_flight", "Jobs running on a worker"),
            rejections: counters(
                &r,
                "ryolo_rejections_total",
                "Requests refused or failed, by reason",
                &["reason"],
            ),
            workers: gauge(&r, "ryolo_workers", "Pipeline workers alive"),
            model_load: seconds(
                &r,
                "ryolo_model_load_seconds",
                "Time to load and warm up the model (all workers)",
            ),
            frames: counters(
                &r,
                "ryolo_frames_total",
                "Frames processed, by mode",
                &["mode"],
            ),
            build: gauges(&r, "ryolo_build_info", "Build information", &["version"]),
            resident: gauge(
                &r,
                "process_resident_memory_bytes",
                "Resident memory size in bytes",
            ),
            connections,
            connections_refused,
            key_jobs: gauges(
                &r,
                "ryolo_key_jobs",
                "Jobs queued or running, by API key name",
                &["key"],
            ),
            key_taken: counters(
                &r,
                "ryolo_key_jobs_total",
                "Jobs admitted to the pool, by API key name",
                &["key"],
            ),
            key_refused: counters(
                &r,
                "ryolo_key_refused_total",
                "Requests refused (429) over the key's share or a full pool, by API key name",
                &["key"],
            ),
            registry: r,
        };
        m.start_series();
        m
    }

    /// Series that exist from the start, so dashboards and rate() see zeros, not gaps.
    fn start_series(&self) {
        for front in ["http", "grpc"] {
            self.connections.with_label_values(&[front]).set(0);
            self.connections_refused
                .with_label_values(&[front])
                .inc_by(0);
        }
        self.build.with_label_values(&[crate::api::VERSION]).set(1);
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
