//! deploy/ checked offline: the Dockerfile lints clean and agrees with scripts/setup.sh, the
//! Kubernetes manifests validate against the 1.33 schemas, the Prometheus config and alerts
//! load, and every option the files set is one the binary has. (The dashboard's metric names
//! are checked against a live server's /metrics in tests/server.rs.)
//!
//! The linters come from scripts/dev-tools.sh (.local/venv); missing under CI they fail the
//! test, elsewhere it skips with a message. promtool is checked where installed.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// A tool from .local/venv/bin or PATH.
fn tool(name: &str) -> Option<PathBuf> {
    let venv = root().join(".local/venv/bin").join(name);
    if venv.is_file() {
        return Some(venv);
    }
    std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join(name))
            .find(|c| c.is_file())
    })
}

fn required_tool(name: &str) -> Option<PathBuf> {
    let t = tool(name);
    if t.is_none() {
        common::missing(&format!("{name} not installed (run scripts/dev-tools.sh)"));
    }
    t
}

fn check(cmd: &mut Command) {
    let o = cmd.output().expect("tool runs");
    assert!(
        o.status.success(),
        "{cmd:?} failed:\n{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

const MANIFESTS: [&str; 6] = [
    "deployment.yaml",
    "service.yaml",
    "hpa.yaml",
    "pdb.yaml",
    "label-job.yaml",
    "networkpolicy.yaml",
];

#[test]
fn dockerfile_lints_clean() {
    let Some(h) = required_tool("hadolint") else {
        return;
    };
    check(Command::new(h).arg(root().join("deploy/Dockerfile")));
}

#[test]
fn kubernetes_manifests_validate_strictly() {
    // kustomization.yaml lists exactly the manifests, so `kubectl apply -k` ships them all.
    let k = read("deploy/k8s/kustomization.yaml");
    let mut listed: Vec<&str> = k
        .lines()
        .filter_map(|l| l.trim().strip_prefix("- "))
        .filter(|l| l.ends_with(".yaml"))
        .collect();
    listed.sort();
    let mut want = MANIFESTS.to_vec();
    want.sort();
    assert_eq!(listed, want);
    let Some(kv) = required_tool("kubernetes-validate") else {
        return;
    };
    for m in MANIFESTS {
        check(
            Command::new(&kv)
                .args(["--strict", "-k", "1.33.0"])
                .arg(root().join("deploy/k8s").join(m)),
        );
    }
}

#[test]
fn prometheus_config_and_alerts_load() {
    let Some(p) = tool("promtool") else {
        eprintln!("SKIPPED: promtool not installed (Debian package prometheus)");
        return;
    };
    // The config names the rule file by its path in the Prometheus container.
    let dir = std::env::temp_dir().join(format!("ryolo-prom-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rules = dir.join("alerts.yml");
    std::fs::write(&rules, read("deploy/prometheus/alerts.yml")).unwrap();
    let cfg = read("deploy/prometheus/prometheus.yml");
    assert!(cfg.contains("/etc/prometheus/alerts.yml"));
    let cfg_path = dir.join("prometheus.yml");
    std::fs::write(
        &cfg_path,
        cfg.replace("/etc/prometheus/alerts.yml", rules.to_str().unwrap()),
    )
    .unwrap();
    check(Command::new(&p).args(["check", "config"]).arg(&cfg_path));
    check(Command::new(&p).args(["check", "rules"]).arg(&rules));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `ARG NAME=value` of the Dockerfile, `NAME="${NAME:-value}"` or `NAME="value"` of setup.sh.
fn value(text: &str, name: &str) -> String {
    for l in text.lines() {
        let l = l.trim();
        if let Some(v) = l.strip_prefix(&format!("ARG {name}=")) {
            return v.to_string();
        }
        if let Some(v) = l.strip_prefix(&format!("{name}=")) {
            let v = v.trim_matches('"');
            let v = v
                .rsplit_once(":-")
                .map(|(_, d)| d.trim_end_matches('}'))
                .unwrap_or(v);
            return v.to_string();
        }
    }
    panic!("{name} not found")
}

#[test]
fn dockerfile_agrees_with_the_setup_script() {
    let docker = read("deploy/Dockerfile");
    let setup = read("scripts/setup.sh");
    assert_eq!(value(&docker, "ORT_VERSION"), value(&setup, "ORT_VERSION"));
    assert_eq!(
        value(&docker, "MODEL_SHA256"),
        value(&setup, "MODEL_SHA256")
    );
    assert_eq!(value(&docker, "MODEL_URL"), value(&setup, "MODEL_URL"));
    assert!(docker.contains("USER 10001"), "runs as non-root");
    assert!(docker.contains("HEALTHCHECK"));
    let ignore = read(".dockerignore");
    for p in ["target/", ".local/", "*.onnx"] {
        assert!(ignore.lines().any(|l| l == p), ".dockerignore lacks {p}");
    }
}

fn help(sub: &str) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_ryolo"))
        .args([sub, "--help"])
        .output()
        .unwrap();
    assert!(o.status.success());
    String::from_utf8(o.stdout).unwrap()
}

/// Every `RYOLO_*` variable set in deploy/ is read by the binary, and the label Job's and the
/// image's arguments parse (`--help` after them succeeds only if clap knew all before it).
#[test]
fn deploy_files_set_only_real_options() {
    let helps = [
        help("serve"),
        help("label"),
        help("healthcheck"),
        help("detect"),
    ]
    .concat();
    let files = [
        "deploy/Dockerfile",
        "deploy/compose.yaml",
        "deploy/k8s/deployment.yaml",
        "deploy/k8s/label-job.yaml",
    ];
    let mut seen = 0;
    for f in files {
        let text = read(f);
        for (i, _) in text.match_indices("RYOLO_") {
            let name: String = text[i..]
                .chars()
                .take_while(|c| c.is_ascii_uppercase() || *c == '_' || c.is_ascii_digit())
                .collect();
            // `env: NAME=` shows its value; `env: NAME]` hides it (a key).
            assert!(
                helps.contains(&format!("env: {name}="))
                    || helps.contains(&format!("env: {name}]")),
                "{f} sets {name}, which no ryolo command reads"
            );
            seen += 1;
        }
    }
    assert!(seen >= 8, "{seen}");

    let job = read("deploy/k8s/label-job.yaml");
    let args: Vec<String> = job
        .split("args:")
        .nth(1)
        .unwrap()
        .lines()
        .skip(1)
        .map_while(|l| l.trim().strip_prefix("- ").map(str::to_string))
        .collect();
    assert_eq!(args[0], "label");
    let o = Command::new(env!("CARGO_BIN_EXE_ryolo"))
        .args(&args)
        .arg("--help")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "label job args {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(job.contains("completionMode: Indexed") && job.contains("RYOLO_SHARDS"));
    let healthcheck = Path::new("/usr/local/bin/ryolo");
    assert!(read("deploy/Dockerfile").contains(&format!(
        "CMD [\"{}\", \"healthcheck\"",
        healthcheck.display()
    )));
}
