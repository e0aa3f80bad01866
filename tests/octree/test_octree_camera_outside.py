"""A camera just outside the grid (within a cell of its upper y and z faces, looking in) against the
exact voxel traversal of test_octree_raymarch: its grid cell lies outside the grid, so no cell is
"the camera's own" and every occupied cell occludes, including the bottom cell whose flat index the
camera's out-of-grid cell index would alias."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_octree_raymarch import random_occupancy, traverse

from genmos.octree import FrustumCamera, SearchRegion


@pytest.mark.parametrize("seed", [0, 1])
def test_a_camera_beyond_the_upper_faces_is_occluded_by_every_occupied_cell(seed):
    rng = np.random.default_rng(seed)
    S = 16
    region = SearchRegion((0.0, 0.0, 0.8), (1.6, 1.6, 1.6), S, 0.1)
    occ = random_occupancy(region, rng, 0.03)
    pg = np.array([5.37, S + 0.71, S + 0.29])  # grid coords: cell (5, 16, 16), outside the 16^3 grid
    alias = (6, 1, 0)  # flat index (5 * 16 + 16) * 16 + 16 = ((6 * 16) + 1) * 16 + 0
    behind = (6, 0, 0)
    occ.insert_point_cloud(region.grid_to_world(np.array([alias])))
    path = [c for c, _ in traverse(pg, np.array(behind) + 0.5, S)]
    assert alias in path[: path.index(behind)]  # the scene: the alias cell lies on the way to `behind`
    d = np.array(behind) + 0.5 - pg
    yaw, pitch = np.arctan2(d[1], d[0]), np.arctan2(-d[2], np.hypot(d[0], d[1]))
    q = Rotation.from_euler("ZYX", [yaw, pitch, 0.0]).as_quat()
    pose7 = np.array([*region.grid_coords_to_world(pg[None])[0], *q])
    cam = FrustumCamera(fov_deg=70.0, aspect=1.3, near=0.1, far=3.0)
    vis, hid = cam.visible_keys(region, occ, pose7)
    frustum = np.concatenate([vis, hid])
    near_corner = frustum[(frustum[:, 1] < 3) & (frustum[:, 2] < 3)]
    rest = frustum[rng.choice(len(frustum), size=min(300, len(frustum)), replace=False)]
    checked = {tuple(int(v) for v in k) for k in np.concatenate([near_corner, rest])}
    assert behind in checked
    want = set()
    for target in checked:
        cells = [c for c, _ in traverse(pg, np.array(target) + 0.5, S)]
        if not any(occ.occupied[c] for c in cells[: cells.index(target)]):
            want.add(target)
    got = {tuple(int(v) for v in k) for k in vis} & checked
    assert behind not in got
    assert 0 < len(want) < len(checked)
    assert got == want
