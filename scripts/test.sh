#!/usr/bin/env bash
# The whole test suite: setup (ONNX Runtime + model into .local/), then every test of the
# workspace. Tests that need ../shared fail under CI=true when it is missing, skip elsewhere.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
./scripts/dev-tools.sh
export ORT_DYLIB_PATH="$PWD/.local/lib/libonnxruntime.so"
export RYOLO_MODEL="$PWD/.local/models/yolox_nano.onnx"
cargo test --workspace --all-targets "$@"
