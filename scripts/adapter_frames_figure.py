#!/usr/bin/env python3
"""Draw docs/images/frames.png: the GenMOS camera frame vs the optical frame, yaw and pitch.

Usage: ``python scripts/adapter_frames_figure.py [--out PATH]``. The axes are computed with
``genmos.client.geometry`` (the helpers the doc describes), not drawn by hand.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from genmos.client.geometry import camera_to_optical, quat_from_yaw_pitch, quat_to_matrix
from genmos.client.types import Pose

OUT = Path(__file__).resolve().parents[1] / "docs" / "images" / "frames.png"
COLORS = ("tab:red", "tab:green", "tab:blue")


def _axes(ax, pose: Pose, names, length=0.8):
    o = np.array(pose.position)
    R = quat_to_matrix(pose.orientation)
    for i in range(3):
        d = R[:, i] * length
        ax.quiver(*o, *d, color=COLORS[i], arrow_length_ratio=0.15, linewidth=2)
        ax.text(*(o + d * 1.15), names[i], color=COLORS[i], fontsize=11, weight="bold")


def _world(ax):
    for i, n in enumerate(("world x", "world y", "world z")):
        d = np.eye(3)[i] * 0.5
        ax.quiver(0, 0, 0, *d, color="0.5", arrow_length_ratio=0.2, linewidth=1)
        ax.text(*(d * 1.25), n, color="0.4", fontsize=8)


def _style(ax, title):
    ax.set_title(title, fontsize=11)
    ax.set_xlim(-0.2, 1.8)
    ax.set_ylim(-0.2, 1.8)
    ax.set_zlim(0.0, 2.0)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=22, azim=-60)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_zticks([])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    yaw, pitch = np.radians(35.0), np.radians(20.0)
    cam = Pose((0.6, 0.4, 1.2), quat_from_yaw_pitch(yaw, pitch))
    fig = plt.figure(figsize=(10, 4.6))
    a = fig.add_subplot(1, 2, 1, projection="3d")
    _world(a)
    _axes(a, cam, ("+x forward", "+y left", "+z up"))
    f = quat_to_matrix(cam.orientation)[:, 0]
    o = np.array(cam.position)
    level = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    a.plot(*np.stack([o, o + 1.0 * level]).T, "k--", linewidth=1)
    a.plot(*np.stack([o, o + 1.0 * f]).T, "k:", linewidth=1)
    a.text(*(o + 1.05 * level), "yaw 35° from world x", fontsize=8)
    a.text(*(o + 1.05 * f - [0, 0, 0.15]), "pitch +20° = looks down", fontsize=8)
    _style(a, "GenMOS camera frame (what the wire takes)\nquat_from_yaw_pitch(yaw, pitch), (x, y, z, w)")
    b = fig.add_subplot(1, 2, 2, projection="3d")
    _world(b)
    _axes(b, camera_to_optical(cam), ("+x right", "+y down", "+z forward"))
    _style(b, "optical frame (OpenCV, ROS *_optical_frame)\nconvert: optical_to_camera(pose)")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
