# syntax=docker/dockerfile:1
# ryolo service image. Build from the repository root:
#   docker build -f deploy/Dockerfile -t ryolo .
# The model is downloaded and checked at build time (MODEL_URL, MODEL_SHA256); build with
# --build-arg MODEL_URL= to leave it out and mount it instead (RYOLO_MODEL=/models/...).
# ORT_VERSION, MODEL_URL and MODEL_SHA256 match scripts/setup.sh (tests/deploy.rs checks).

ARG RUST_VERSION=1.95

FROM rust:${RUST_VERSION}-slim-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin ryolo \
    && cp target/release/ryolo /ryolo

# ONNX Runtime's shared library comes from the onnxruntime wheel, as in scripts/setup.sh.
FROM python:3.11-slim-bookworm AS assets
ARG ORT_VERSION=1.32.0
ARG MODEL_URL=https://github.com/Megvii-BaseDetection/YOLOX/releases/download/0.1.1rc0/yolox_nano.onnx
ARG MODEL_SHA256=4903c9058f6e2553834e9905be1ae5d67e262cb6321964dbc57a49edc6fa10da
WORKDIR /assets
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
RUN pip download --no-cache-dir --quiet --no-deps --only-binary=:all: -d /tmp/whl "onnxruntime==${ORT_VERSION}" \
    && python -c "import glob, re, shutil, zipfile; z = zipfile.ZipFile(glob.glob('/tmp/whl/*.whl')[0]); n = [m for m in z.namelist() if re.search(r'capi/libonnxruntime[.]so[.]1[.][0-9.]+$', m)][0]; shutil.copyfileobj(z.open(n), open('/assets/libonnxruntime.so', 'wb'))" \
    && rm -rf /tmp/whl
RUN mkdir -p /assets/models \
    && if [ -n "${MODEL_URL}" ]; then \
         python -c "import sys, urllib.request; urllib.request.urlretrieve(sys.argv[1], '/assets/models/yolox_nano.onnx')" "${MODEL_URL}" \
         && echo "${MODEL_SHA256}  /assets/models/yolox_nano.onnx" | sha256sum -c - ; \
       fi

FROM debian:bookworm-slim
RUN groupadd --system --gid 10001 ryolo \
    && useradd --system --uid 10001 --gid ryolo --no-create-home --shell /usr/sbin/nologin ryolo
COPY --from=build /ryolo /usr/local/bin/ryolo
COPY --from=assets /assets/libonnxruntime.so /opt/ryolo/lib/libonnxruntime.so
COPY --from=assets /assets/models/ /opt/ryolo/models/
ENV ORT_DYLIB_PATH=/opt/ryolo/lib/libonnxruntime.so \
    RYOLO_MODEL=/opt/ryolo/models/yolox_nano.onnx \
    RYOLO_HTTP_ADDR=0.0.0.0:8080 \
    RYOLO_GRPC_ADDR=0.0.0.0:50051 \
    RYOLO_LOG_JSON=true
USER 10001:10001
EXPOSE 8080 50051
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s --retries=3 \
    CMD ["/usr/local/bin/ryolo", "healthcheck", "--url", "http://127.0.0.1:8080/readyz"]
ENTRYPOINT ["/usr/local/bin/ryolo"]
CMD ["serve"]
