#!/usr/bin/env bash
# The whole test suite: setup (ONNX Runtime + model into .local/), the test-only tools, every
# test of the workspace, then the supply-chain check. Tests that need ../shared fail under
# CI=true when it is missing, and skip with a message elsewhere.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
./scripts/dev-tools.sh
export ORT_DYLIB_PATH="$PWD/.local/lib/libonnxruntime.so"
export RYOLO_MODEL="$PWD/.local/models/yolox_nano.onnx"
cargo test --workspace --all-targets "$@"
# Licences, banned crates, sources (deny.toml). Advisories need GitHub, which CI cannot reach.
cargo deny --log-level error check licenses bans sources
