#!/usr/bin/env python3
"""Writes a changed copy of a KITTI object folder (DIR/training/{image_2,velodyne,calib,label_2})
for the README's robustness table: the images re-encoded as JPEG or re-exposed, or every input
mirrored left to right. Needs numpy and Pillow (`.local/venv/bin/python`).

  scripts/kitti_variant.py SRC DST --mirror          # then: ryolo eval --kitti DST --explain
  scripts/kitti_variant.py SRC DST --jpeg 90          #   (--set fuse.facing_oncoming_left_m=-2
  scripts/kitti_variant.py SRC DST --brightness 0.8   #    for the mirror: its lanes are too)
  scripts/kitti_variant.py SRC DST --calib-turn 0.5 0  # yaw, pitch (deg) of a miscalibration

A re-encoded or re-exposed copy links the scans, calibrations and labels and writes the new
image bytes under the PNG names (ryolo decodes by content). A miscalibrated copy links all
but the calibrations, whose Tr_velo_to_cam is turned in the camera frame by the yaw (about
its y axis) and then the pitch (about its x axis): a positive yaw projects the scan right of
where it belongs, a positive pitch above it. The mirror maps u -> W - 1 - u
(KITTI's pixel centres are integers): the image flipped; the scan's y negated and its order
reversed, so each ring still sweeps in the same direction of azimuth; P's cx and tx moved,
R0_rect and Tr_velo_to_cam conjugated by the camera's and the LiDAR's mirrors; the labels'
boxes, x, rotation_y and alpha mirrored.
"""
import argparse
import math
import os

import numpy as np
from PIL import Image

MIRROR_CAM = np.diag([-1.0, 1.0, 1.0])
MIRROR_VELO = np.diag([1.0, -1.0, 1.0])


def fmt(a):
    return " ".join("%.12e" % v for v in np.asarray(a).ravel())


def turned(a):
    """pi - a, in [-pi, pi): a heading or observation angle seen in the mirror."""
    return (math.pi - a + math.pi) % (2 * math.pi) - math.pi


def mirror_calib(text, width):
    out = []
    for line in text.splitlines():
        if ":" not in line:
            out.append(line)
            continue
        key, vals = line.split(":", 1)
        a = np.array(vals.split(), dtype=float)
        if key.startswith("P"):
            p = a.reshape(3, 4).copy()
            p[0, 2] = (width - 1) - p[0, 2]
            p[0, 3] = (width - 1) * p[2, 3] - p[0, 3]
            a = p
        elif key == "R0_rect":
            a = MIRROR_CAM @ a.reshape(3, 3) @ MIRROR_CAM
        elif key in ("Tr_velo_to_cam", "Tr_imu_to_velo"):
            t = a.reshape(3, 4)
            left = MIRROR_CAM if key == "Tr_velo_to_cam" else MIRROR_VELO
            a = np.hstack([left @ t[:, :3] @ MIRROR_VELO, (left @ t[:, 3])[:, None]])
        out.append("%s: %s" % (key, fmt(a)))
    return "\n".join(out) + "\n"


def turned_calib(text, yaw_deg, pitch_deg):
    a, b = math.radians(yaw_deg), math.radians(pitch_deg)
    yaw = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    pitch = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
    turn = pitch @ yaw
    out = []
    for line in text.splitlines():
        if line.startswith("Tr_velo_to_cam:"):
            t = np.array(line.split(":", 1)[1].split(), dtype=float).reshape(3, 4)
            line = "Tr_velo_to_cam: " + fmt(np.hstack([turn @ t[:, :3], (turn @ t[:, 3])[:, None]]))
        out.append(line)
    return "\n".join(out) + "\n"


def mirror_labels(text, width):
    out = []
    for line in text.splitlines():
        t = line.split()
        if not t:
            continue
        x1, x2 = float(t[4]), float(t[6])
        t[4], t[6] = "%.2f" % (width - 1 - x2), "%.2f" % (width - 1 - x1)
        if float(t[3]) > -10:
            t[3] = "%.2f" % turned(float(t[3]))
        if float(t[11]) > -999:
            t[11] = "%.2f" % -float(t[11])
            t[14] = "%.2f" % turned(float(t[14]))
        out.append(" ".join(t))
    return "\n".join(out) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("src", help="KITTI object folder (holding training/)")
    ap.add_argument("dst")
    change = ap.add_mutually_exclusive_group(required=True)
    change.add_argument("--mirror", action="store_true")
    change.add_argument("--jpeg", type=int, metavar="QUALITY")
    change.add_argument("--brightness", type=float, metavar="FACTOR")
    change.add_argument("--calib-turn", type=float, nargs=2, metavar=("YAW", "PITCH"))
    args = ap.parse_args()
    src, dst = os.path.join(args.src, "training"), os.path.join(args.dst, "training")
    changed = "calib" if args.calib_turn else "image_2"
    for sub in ("image_2", "velodyne", "calib", "label_2"):
        if args.mirror or sub == changed:
            os.makedirs(os.path.join(dst, sub), exist_ok=True)
        elif not os.path.exists(os.path.join(dst, sub)):
            os.makedirs(dst, exist_ok=True)
            os.symlink(os.path.abspath(os.path.join(src, sub)), os.path.join(dst, sub))
    if args.calib_turn:
        for name in sorted(os.listdir(os.path.join(src, "calib"))):
            with open(os.path.join(src, "calib", name)) as f:
                text = turned_calib(f.read(), *args.calib_turn)
            with open(os.path.join(dst, "calib", name), "w") as f:
                f.write(text)
        return
    for name in sorted(os.listdir(os.path.join(src, "image_2"))):
        frame = os.path.splitext(name)[0]
        image = Image.open(os.path.join(src, "image_2", name)).convert("RGB")
        out = os.path.join(dst, "image_2", name)
        if args.jpeg is not None:
            image.save(out, format="JPEG", quality=args.jpeg)
        elif args.brightness is not None:
            scaled = np.round(np.asarray(image, dtype=float) * args.brightness)
            Image.fromarray(np.clip(scaled, 0, 255).astype(np.uint8)).save(out, format="PNG")
        else:
            width = image.size[0]
            image.transpose(Image.FLIP_LEFT_RIGHT).save(out, format="PNG")
            scan = np.fromfile(os.path.join(src, "velodyne", frame + ".bin"), dtype=np.float32)
            scan = scan.reshape(-1, 4).copy()
            scan[:, 1] *= -1
            scan[::-1].copy().tofile(os.path.join(dst, "velodyne", frame + ".bin"))
            for sub, fix in (("calib", mirror_calib), ("label_2", mirror_labels)):
                with open(os.path.join(src, sub, frame + ".txt")) as f:
                    text = fix(f.read(), width)
                with open(os.path.join(dst, sub, frame + ".txt"), "w") as f:
                    f.write(text)


if __name__ == "__main__":
    main()
