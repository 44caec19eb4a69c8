#!/usr/bin/env python3
"""ryolo over gRPC from Python: one KITTI frame in, its objects out.

Stubs come from proto/ with grpcio-tools (nothing generated is committed):
    pip install grpcio grpcio-tools
    python examples/python/detect.py --server 127.0.0.1:50051 \
        --kitti ../shared/data/kitti/training --frame 000008
Prints one line per object and exits 1 if the server refused the frame.
"""
import argparse
import importlib
import json
import os
import pathlib
import sys
import tempfile

import grpc
from grpc_tools import protoc

ROOT = pathlib.Path(__file__).resolve().parents[2]


def stubs():
    """Generates ryolo/v1/ryolo_pb2*.py into a temporary folder and imports them."""
    out = tempfile.mkdtemp(prefix="ryolo-stubs-")
    proto = ROOT / "proto"
    rc = protoc.main(["protoc", f"-I{proto}", f"--python_out={out}", f"--grpc_python_out={out}",
                      str(proto / "ryolo/v1/ryolo.proto")])
    if rc != 0:
        sys.exit(f"protoc failed ({rc})")
    sys.path.insert(0, out)
    return (importlib.import_module("ryolo.v1.ryolo_pb2"),
            importlib.import_module("ryolo.v1.ryolo_pb2_grpc"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--server", default="127.0.0.1:50051")
    ap.add_argument("--kitti", required=True, help="folder with velodyne/, image_2/, calib/")
    ap.add_argument("--frame", required=True)
    ap.add_argument("--timeout", type=float, default=10.0, help="deadline, seconds")
    ap.add_argument("--api-key", default=os.environ.get("RYOLO_API_KEY"),
                    help="sent as authorization: Bearer KEY (default: $RYOLO_API_KEY)")
    a = ap.parse_args()
    pb, pb_grpc = stubs()
    k = pathlib.Path(a.kitti)
    req = pb.DetectRequest(
        frame_id=a.frame,
        points=(k / "velodyne" / f"{a.frame}.bin").read_bytes(),
        image=(k / "image_2" / f"{a.frame}.png").read_bytes(),
        calib=(k / "calib" / f"{a.frame}.txt").read_text(),
        options=pb.Options(mode="ryolo"),
    )
    with grpc.insecure_channel(a.server) as ch:
        try:
            md = [("authorization", f"Bearer {a.api_key}")] if a.api_key else None
            resp = pb_grpc.RyoloStub(ch).Detect(req, timeout=a.timeout, metadata=md)
        except grpc.RpcError as e:
            print(f"error: {e.code().name}: {e.details()}", file=sys.stderr)
            return 1
    for o in resp.objects:
        where = ""
        if o.HasField("box_3d"):
            x, y, z = o.box_3d.center
            where = f" at ({x:.1f}, {y:.1f}, {z:.1f}) m, {o.distance_m:.1f} m away"
        score = f" {o.score:.2f}" if o.HasField("score") else ""
        # `class` is a Python keyword: the generated field is reached with getattr.
        print(f"{getattr(o, 'class')}{score}{where}")
    print(json.dumps({"frame": resp.frame_id, "objects": len(resp.objects),
                      "total_ms": resp.timings_ms["total"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
