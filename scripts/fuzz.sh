#!/usr/bin/env bash
# Short fuzz runs: scripts/fuzz.sh [TARGET ...] [-- SECONDS]   (default: every target, 30 s each)
# Needs cargo-fuzz (`cargo install --locked cargo-fuzz`). The toolchain here is stable:
# RUSTC_BOOTSTRAP=1 lets it take the sanitizer flags cargo-fuzz passes.
# Seeds: fuzz/corpus/TARGET (small, committed); new inputs go to fuzz/corpus-new/TARGET
# (ignored); a crash is saved under fuzz/artifacts/TARGET and becomes a test in tests/fuzz_regressions.rs.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
targets=() secs=30
while [ $# -gt 0 ]; do
  case "$1" in
    --) secs=$2; shift 2 ;;
    *) targets+=("$1"); shift ;;
  esac
done
[ ${#targets[@]} -gt 0 ] || targets=(velodyne calib labels image http_request grpc_request pipeline)
export RUSTC_BOOTSTRAP=1
for t in "${targets[@]}"; do
  mkdir -p "corpus-new/$t" "corpus/$t"
  echo "fuzz: $t for ${secs}s" >&2
  cargo fuzz run "$t" "corpus-new/$t" "corpus/$t" -- -max_total_time="$secs" -rss_limit_mb=2048 -max_len=65536
done
