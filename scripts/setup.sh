#!/usr/bin/env bash
# Puts what ryolo needs at run time under .local/ (never committed):
#   .local/lib/libonnxruntime.so    from the `onnxruntime` wheel on PyPI (pip download)
#   .local/models/yolox_nano.onnx   from $RYOLO_MODEL, ../shared/models, or the YOLOX release
# Idempotent: a second run checks and returns at once.
set -euo pipefail
cd "$(dirname "$0")/.."
ORT_VERSION="${ORT_VERSION:-1.32.0}"
MODEL_SHA256="4903c9058f6e2553834e9905be1ae5d67e262cb6321964dbc57a49edc6fa10da"
MODEL_URL="${RYOLO_MODEL_URL:-https://github.com/Megvii-BaseDetection/YOLOX/releases/download/0.1.1rc0/yolox_nano.onnx}"
mkdir -p .local/lib .local/models

say() { printf 'setup: %s\n' "$*" >&2; }
sha() { sha256sum "$1" | cut -d' ' -f1; }

# --- ONNX Runtime --------------------------------------------------------------------------
lib=.local/lib/libonnxruntime.so
if [ ! -s "$lib" ]; then
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' EXIT
  py=$(command -v python3 || command -v python || true)
  [ -n "$py" ] || { say "python3 with pip is needed to fetch the onnxruntime wheel"; exit 1; }
  say "downloading the onnxruntime $ORT_VERSION wheel (for its libonnxruntime.so)"
  if ! "$py" -m pip download --quiet --no-deps --only-binary=:all: \
        --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
        --python-version 3.11 --implementation cp \
        -d "$tmp" "onnxruntime==$ORT_VERSION"; then
    say "could not download onnxruntime==$ORT_VERSION from PyPI; set ORT_DYLIB_PATH to an existing libonnxruntime.so.1.x instead"
    exit 1
  fi
  whl=$(ls "$tmp"/onnxruntime-*.whl | head -n1)
  so=$("$py" - "$whl" "$tmp" <<'PY'
import sys, zipfile, re
whl, out = sys.argv[1], sys.argv[2]
z = zipfile.ZipFile(whl)
names = [n for n in z.namelist() if re.search(r"onnxruntime/capi/libonnxruntime\.so\.1\.[0-9.]+$", n)]
if not names:
    sys.exit("no libonnxruntime.so.1.* in " + whl)
print(z.extract(names[0], out))
PY
)
  cp "$so" "$lib.tmp" && mv "$lib.tmp" "$lib"
  say "ONNX Runtime: $lib ($(basename "$so"))"
fi

# --- Model ---------------------------------------------------------------------------------
model=.local/models/yolox_nano.onnx
check_model() { # $1 file: known checksum, or at least an ONNX file of plausible size
  local s; s=$(sha "$1")
  if [ "$s" = "$MODEL_SHA256" ]; then return 0; fi
  if [ -n "${RYOLO_MODEL_SHA256:-}" ]; then
    [ "$s" = "$RYOLO_MODEL_SHA256" ] || { say "$1: sha256 $s != RYOLO_MODEL_SHA256"; return 1; }
    return 0
  fi
  local size; size=$(stat -c %s "$1")
  if [ "$size" -lt 1000000 ] || [ "$size" -gt 20000000 ]; then
    say "$1: $size bytes is not a YOLOX-Nano model"; return 1
  fi
  say "note: $1 has sha256 $s, not the reference copy's $MODEL_SHA256; ryolo checks its tensors at load"
  return 0
}
if [ ! -s "$model" ] || ! check_model "$model"; then
  src=""
  for cand in "${RYOLO_MODEL:-}" ../shared/models/yolox_nano.onnx; do
    if [ -n "$cand" ] && [ -s "$cand" ] && [ "$(realpath "$cand")" != "$(realpath -m "$model")" ]; then src=$cand; break; fi
  done
  if [ -n "$src" ]; then
    check_model "$src" || exit 1
    install -m 0644 "$src" "$model.tmp" && mv "$model.tmp" "$model"
    say "model: $model (from $src)"
  else
    say "downloading the model from $MODEL_URL"
    if command -v curl >/dev/null && curl -fsSL --retry 2 -o "$model.tmp" "$MODEL_URL" && check_model "$model.tmp"; then
      mv "$model.tmp" "$model"
      say "model: $model (downloaded)"
    else
      rm -f "$model.tmp"
      say "no model: set RYOLO_MODEL=/path/to/yolox_nano.onnx, or put it in ../shared/models, or allow the download of $MODEL_URL"
      exit 1
    fi
  fi
fi
say "ready: ORT_DYLIB_PATH=$PWD/$lib RYOLO_MODEL=$PWD/$model"
