//! `ryolo healthcheck`: the container HEALTHCHECK (no curl in the image).

use clap::Args;
use std::process::ExitCode;

#[derive(Args)]
pub struct HealthArgs {
    /// URL to GET; success is HTTP 200.
    #[arg(
        long,
        env = "RYOLO_HEALTH_URL",
        default_value = "http://127.0.0.1:8080/readyz"
    )]
    url: String,
    #[arg(long, default_value_t = 2000)]
    timeout_ms: u64,
}

pub fn healthcheck(a: HealthArgs) -> anyhow::Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let r = rt.block_on(async {
        reqwest::Client::new()
            .get(&a.url)
            .timeout(std::time::Duration::from_millis(a.timeout_ms))
            .send()
            .await
    });
    match r {
        Ok(r) if r.status().is_success() => Ok(ExitCode::SUCCESS),
        Ok(r) => {
            eprintln!("{}: HTTP {}", a.url, r.status());
            Ok(ExitCode::FAILURE)
        }
        Err(e) => {
            eprintln!("{}: {e}", a.url);
            Ok(ExitCode::FAILURE)
        }
    }
}
