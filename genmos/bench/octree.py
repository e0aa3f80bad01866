"""``genmos bench octree``: timings of the octree belief, occupancy and camera model.

Scene: a two-tables-like room sampled as points on box surfaces (floor, two
tables with legs, a standing board, a shelf) in a 3.2 x 3.2 x 2.4 m area,
100,000 points. At each octree size (32, 64, 128) res stays 0.1 m and the
region grows with the cube in x and y (3.2, 6.4, 12.8 m; height 2.4 m), the
scene sitting in its middle. Camera: 60 deg, aspect 1, 0.2-2.0 m, looking at
the tables from the room's edge. Each figure is the median over ``--repeats``.

JSON: ``{"sizes": {"32": {"frustum_ms", "update_ms", "sample_us", "prior_ms", "cloud_100k_ms"}, ...}}``.
"""

from __future__ import annotations

import json
import time

import numpy as np

# name, min corner, max corner (world m); the room's floor is z = 0, centered on (0, 0)
SCENE_BOXES = [
    ("floor", (-1.6, -1.6, -0.02), (1.6, 1.6, 0.0)),
    ("table1_top", (-0.2, -1.0, 0.70), (0.8, -0.3, 0.74)),
    ("table1_leg1", (-0.2, -1.0, 0.0), (-0.15, -0.95, 0.70)),
    ("table1_leg2", (0.75, -1.0, 0.0), (0.8, -0.95, 0.70)),
    ("table1_leg3", (-0.2, -0.35, 0.0), (-0.15, -0.3, 0.70)),
    ("table1_leg4", (0.75, -0.35, 0.0), (0.8, -0.3, 0.70)),
    ("table2_top", (-0.1, 0.4, 0.70), (0.9, 1.1, 0.74)),
    ("table2_leg1", (-0.1, 0.4, 0.0), (-0.05, 0.45, 0.70)),
    ("table2_leg2", (0.85, 0.4, 0.0), (0.9, 0.45, 0.70)),
    ("table2_leg3", (-0.1, 1.05, 0.0), (-0.05, 1.1, 0.70)),
    ("table2_leg4", (0.85, 1.05, 0.0), (0.9, 1.1, 0.70)),
    ("board", (1.3, -0.8, 0.3), (1.35, 0.8, 1.8)),
    ("shelf_back", (-1.3, 1.2, 0.0), (-0.2, 1.25, 1.6)),
    ("shelf_board1", (-1.3, 0.9, 0.5), (-0.2, 1.2, 0.53)),
    ("shelf_board2", (-1.3, 0.9, 1.0), (-0.2, 1.2, 1.03)),
]
CAMERA_POSE_YAW_PITCH = (
    (-1.2, -0.1, 1.3),
    0.0,
    20.0,
)  # position, yaw, pitch (deg; positive looks down)


def scene_cloud(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) float32 points uniformly distributed (by area) over the scene boxes' surfaces."""
    faces = []  # (origin, u, v) per face
    for _, lo, hi in SCENE_BOXES:
        lo, hi = np.array(lo), np.array(hi)
        ext = hi - lo
        for axis in range(3):
            u, v = [a for a in range(3) if a != axis]
            for side in (lo[axis], hi[axis]):
                o = lo.copy()
                o[axis] = side
                du, dv = np.zeros(3), np.zeros(3)
                du[u], dv[v] = ext[u], ext[v]
                faces.append((o, du, dv))
    area = np.array([np.linalg.norm(np.cross(du, dv)) for _, du, dv in faces])
    idx = rng.choice(len(faces), n, p=area / area.sum())
    o = np.array([f[0] for f in faces])[idx]
    du = np.array([f[1] for f in faces])[idx]
    dv = np.array([f[2] for f in faces])[idx]
    st = rng.random((n, 2))
    return (o + st[:, :1] * du + st[:, 1:] * dv).astype(np.float32)


def camera_pose() -> np.ndarray:
    from scipy.spatial.transform import Rotation

    pos, yaw, pitch = CAMERA_POSE_YAW_PITCH
    q = Rotation.from_euler("ZYX", [yaw, pitch, 0.0], degrees=True).as_quat()
    return np.array([*pos, *q])


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e3)


def bench_size(size: int, repeats: int, seed: int = 0) -> dict:
    """Timings at one octree size; also returns a few counts under "_info"."""
    from genmos.octree import (
        Detection,
        FrustumCamera,
        OccupancyOctree,
        SearchRegion,
        occupancy_prior,
    )
    from genmos.octree.observation import apply_observation, build_observations

    rng = np.random.default_rng(seed)
    res = 0.1
    region = SearchRegion(
        center=(0.0, 0.0, 1.2), region_size=(size * res, size * res, 2.4), octree_size=size, res=res
    )
    cloud = scene_cloud(100_000, rng)

    def insert():
        OccupancyOctree(region).insert_point_cloud(cloud)

    cloud_ms = _median_ms(insert, repeats)
    occ = OccupancyOctree(region)
    occ.insert_point_cloud(cloud)
    t = time.perf_counter()
    occ.raycasting_scene()
    scene_ms = (time.perf_counter() - t) * 1e3

    cam = FrustumCamera(60.0, 1.0, 0.2, 2.0)
    pose = camera_pose()
    frustum_ms = _median_ms(lambda: cam.visible_keys(region, occ, pose), repeats)
    vis, hidden = cam.visible_keys(region, occ, pose)

    prior_ms = _median_ms(lambda: occupancy_prior(region, occ), repeats)
    belief = occupancy_prior(region, occ)
    det = Detection("obj", box_center=(0.3, -0.6, 0.8), box_size=(0.12, 0.12, 0.12))
    obs = build_observations(region, occ, {"obj": cam}, pose, [det])["obj"]
    update_ms = _median_ms(lambda: apply_observation(belief, obs, 1e5, 0.1), repeats)
    sample_us = _median_ms(
        lambda: belief.sample(1000, rng=rng), repeats
    )  # ms per 1000 = us per sample
    return {
        "frustum_ms": round(frustum_ms, 3),
        "update_ms": round(update_ms, 3),
        "sample_us": round(sample_us, 3),
        "prior_ms": round(prior_ms, 3),
        "cloud_100k_ms": round(cloud_ms, 3),
        "_info": {
            "frustum_voxels": int(vis.shape[0] + hidden.shape[0]),
            "visible": int(vis.shape[0]),
            "labeled": obs.num_labeled,
            "occupied": occ.num_occupied,
            "scene_build_ms": round(scene_ms, 3),
        },
    }


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print only the JSON object")
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 64, 128], help="octree sizes")
    parser.add_argument("--repeats", type=int, default=20, help="repeats per figure (median)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the scene cloud and sampling")


def run(args) -> int:
    results = {str(s): bench_size(s, max(1, args.repeats), args.seed) for s in args.sizes}
    out = {"sizes": {k: {m: v for m, v in r.items() if m != "_info"} for k, r in results.items()}}
    if not args.json:
        print("octree benchmark (res 0.1 m, 60 deg 0.2-2.0 m frustum, medians)")
        for k, r in results.items():
            info = ", ".join(f"{m}={v}" for m, v in r["_info"].items())
            print(
                f"  {k}^3: "
                + ", ".join(f"{m}={v}" for m, v in out["sizes"][k].items())
                + f"  ({info})"
            )
    print(json.dumps(out))
    return 0
