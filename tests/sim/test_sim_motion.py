"""Collision-free motion: the path planner against a brute-force BFS, walls and boards avoided,
unreachable goals are failed moves, a mobile base drives around footprints."""

from collections import deque

import numpy as np
import pytest

from genmos.client.types import MoveViewpoint, Pose
from genmos.sim import geometry as geo
from genmos.sim.motion import MotionPlanner
from genmos.sim.robot import SimRobot, SimWorld
from genmos.sim.scene import load_scene

# a 1.2 x 1.0 x 0.4 m reach box on a 0.1 m grid (12 x 10 x 4 cells); a wall across x = 0.8 with one
# gap at the +y end, and a closed 0.4 m pen (four full-height walls) in the -x half
N = (12, 10, 4)
TINY = """\
version: 1
region: {{center: [0.6, 0.5, 0.2], size: [1.2, 1.0, 0.4]}}
robot:
  start: {{position: [0.15, 0.15, 0.15]}}
  reach: {{min: [0.0, 0.0, 0.0], max: [1.2, 1.0, 0.4]}}
  clearance: {c}
  path_res: 0.1
obstacles:
  - {{name: wall, min: [0.78, 0.0, 0.0], max: [0.82, 0.78, 0.4]}}
  - {{name: pen_s, min: [0.1, 0.5, 0.0], max: [0.5, 0.52, 0.4]}}
  - {{name: pen_n, min: [0.1, 0.88, 0.0], max: [0.5, 0.9, 0.4]}}
  - {{name: pen_w, min: [0.1, 0.5, 0.0], max: [0.12, 0.9, 0.4]}}
  - {{name: pen_e, min: [0.48, 0.5, 0.0], max: [0.5, 0.9, 0.4]}}
objects:
  - {{id: a, size: 0.05, position: [1.1, 0.1, 0.1]}}
"""


def _tiny(c=0.0):
    return load_scene("tiny.yaml", text=TINY.format(c=c))


def _brute_force(scene, start):
    """Independent reference: free cells and BFS over the 26-neighbour grid, every test by dense sampling
    (100 points per edge, 1.7 mm apart at most) against the obstacle boxes grown by the clearance."""
    h, c = scene.path_res, scene.clearance
    bmin, bmax = scene.obstacle_arrays()
    g = c - 1e-6 if c > 0 else 0.0  # exactly the clearance away is free
    bmin, bmax = bmin - g, bmax + g
    n = N

    def blocked(p):
        return any(all(lo < x < hi for x, lo, hi in zip(p, a, b)) for a, b in zip(bmin, bmax))

    def center(k):
        return np.array([(k[i] + 0.5) * h for i in range(3)])

    free = {k for k in np.ndindex(*n) if not blocked(center(k))}
    ts = np.linspace(0.0, 1.0, 100)

    def edge_ok(a, b):
        pa, pb = center(a), center(b)
        pts = pa[None] + ts[:, None] * (pb - pa)[None]
        inside = ((pts[:, None, :] >= bmin[None]) & (pts[:, None, :] <= bmax[None])).all(axis=2).any()
        return not inside

    s = tuple(int(x) for x in np.floor(np.asarray(start) / h))
    seen = {s}
    q = deque([s])
    while q:
        k = q.popleft()
        for d in np.ndindex(3, 3, 3):
            nb = tuple(k[i] + d[i] - 1 for i in range(3))
            if nb != k and nb in free and nb not in seen and edge_ok(k, nb):
                seen.add(nb)
                q.append(nb)
    return free, seen, center


@pytest.mark.parametrize("clearance", [0.0, 0.05])
def test_reachability_matches_brute_force_bfs(clearance):
    scene = _tiny(clearance)
    mp = MotionPlanner(scene)
    start = np.array([0.15, 0.15, 0.15])
    free, reach, center = _brute_force(scene, start)
    assert 0 < len(reach) < len(free)  # the pen's inside is free but closed off
    cells = list(np.ndindex(*N))
    rng = np.random.default_rng(0)
    # every free cell BFS cannot reach, and a seeded sample of the others (blocked and reachable)
    picked = [k for k in cells if k in free and k not in reach]
    picked += [cells[i] for i in rng.choice(len(cells), 100, replace=False)]
    for k in picked:
        path = mp.plan(start, center(k))
        assert (path is not None) == (k in reach), (k, k in free)


def test_path_avoids_the_wall_and_is_shorter_than_the_grid_path():
    scene = _tiny(0.05)
    mp = MotionPlanner(scene)
    a, b = np.array([0.65, 0.15, 0.15]), np.array([0.95, 0.15, 0.15])  # either side of the wall
    path = mp.plan(a, b)
    assert path is not None
    assert np.allclose(path.points[0], a) and np.allclose(path.points[-1], b)
    # around the wall's end at y = 0.78 (+ clearance): much longer than the 0.5 m straight line
    assert path.length_m > 2 * (0.78 + 0.05 - 0.15) + 0.04
    assert path.length_m < 2 * (0.78 + 0.05 - 0.15) + 0.3 + 0.3
    seg = np.diff(path.points, axis=0)
    pts = (path.points[:-1, None, :] + np.linspace(0, 1, 400)[None, :, None] * seg[:, None, :]).reshape(-1, 3)
    bmin, bmax = scene.obstacle_arrays()
    assert not geo.points_in_boxes(pts, bmin - 0.05 + 1e-6, bmax + 0.05 - 1e-6, strict=True).any()
    assert np.isclose(path.length_m, np.linalg.norm(seg, axis=1).sum())


def test_straight_move_when_clear():
    mp = MotionPlanner(_tiny(0.05))
    path = mp.plan([0.95, 0.1, 0.1], [1.1, 0.6, 0.3])
    assert len(path.points) == 2 and np.isclose(path.length_m, np.linalg.norm([0.15, 0.5, 0.2]))


def _robot(scene):
    w = SimWorld(scene, {"a": np.array([1.1, 0.1, 0.1])}, res=0.1)
    return SimRobot(w, np.random.default_rng(0))


def test_robot_motion_time_is_measured_on_the_path_and_unreachable_goals_fail():
    r = _robot(_tiny(0.05))
    q = geo.quat_from_yaw_pitch(0.0, 0.0)
    r.position = np.array([0.65, 0.15, 0.15])
    assert r.move_to(MoveViewpoint("m", Pose((0.95, 0.15, 0.15), q), 0, 0.0))
    assert r.path_length_m > 1.3 and np.isclose(r.motion_time_s, r.path_length_m / r.scene.linear_speed)
    assert r.records[-1].path is not None and len(r.records[-1].path) > 2
    assert len(r.driven) == len(r.records[-1].path) and np.allclose(r.driven[-1], r.position)
    before = (r.position.copy(), r.motion_time_s, r.path_length_m)
    # inside the closed pen: free space, but no path reaches it
    assert not r.move_to(MoveViewpoint("m", Pose((0.25, 0.65, 0.2), q), 0, 0.0))
    # inside the wall grown by the clearance
    assert not r.move_to(MoveViewpoint("m", Pose((0.85, 0.3, 0.2), q), 0, 0.0))
    assert r.failed_moves == 2 and r.records[-1].failed
    assert np.array_equal(r.position, before[0]) and (r.motion_time_s, r.path_length_m) == before[1:]


MOBILE = """\
version: 1
region: {center: [0, 0, 1], size: [4, 4, 2]}
robot:
  start: {position: [-1.5, 0, 1.0]}
  reach: {min: [-1.9, -1.9, 0.3], max: [1.9, 1.9, 1.6]}
  base: {type: mobile, radius: 0.25, height: 0.5, floor: 0.0}
  clearance: 0.05
obstacles:
  - {name: floor, min: [-2, -2, -0.1], max: [2, 2, -0.01]}
  - {name: table, min: [-0.5, -1.0, 0.0], max: [0.5, 1.0, 0.75]}
  - {name: lamp, min: [1.0, 1.0, 1.2], max: [1.2, 1.2, 1.4]}
objects:
  - {id: a, size: 0.1, position: [0, 0, 0.8]}
"""


def test_mobile_base_drives_around_footprints_and_cannot_stand_over_a_table():
    scene = load_scene("m.yaml", text=MOBILE)
    mp = MotionPlanner(scene)
    assert mp.plan([-1.5, 0, 1.0], [0.0, 0.0, 1.5]) is None  # over the table
    assert mp.plan([-1.5, 0, 1.0], [-0.7, 0.0, 1.0]) is None  # base would touch the table (0.25 + 0.05)
    assert mp.plan([-1.5, 0, 1.0], [1.1, 1.1, 0.5]) is not None  # under a hanging lamp: above the base band
    path = mp.plan([-1.5, 0, 1.0], [1.5, 0.0, 0.6])
    assert path is not None
    xy = path.points[:, :2]
    # the base goes around the table's footprint grown by radius + clearance (1.0 + 0.3 in y)
    seg = np.diff(xy, axis=0)
    pts = (xy[:-1, None, :] + np.linspace(0, 1, 400)[None, :, None] * seg[:, None, :]).reshape(-1, 2)
    inside = (np.abs(pts[:, 0]) < 0.8 - 1e-6) & (np.abs(pts[:, 1]) < 1.3 - 1e-6)
    assert not inside.any()
    assert np.allclose(path.points[-1], [1.5, 0.0, 0.6])
    horizontal = np.linalg.norm(seg, axis=1).sum()
    assert np.isclose(path.length_m, horizontal + 0.4)  # + the mast's 0.4 m down
    assert horizontal > 2 * np.hypot(1.5 - 0.8, 1.3) - 0.1


def test_environment_cloud_blocks_paths(tmp_path):
    # a wall of lidar-like points at x = 0.81 (every 0.05 m) instead of a box
    ys, zs = np.meshgrid(np.arange(0.0, 0.8, 0.05), np.arange(0.0, 0.41, 0.05))
    pts = np.column_stack([np.full(ys.size, 0.81), ys.ravel(), zs.ravel()]).astype(np.float32)
    np.save(tmp_path / "wall.npy", pts)
    text = TINY.format(c=0.05).split("obstacles:")[0] + "environment_cloud: wall.npy\nobjects:\n" \
        "  - {id: a, size: 0.05, position: [1.1, 0.1, 0.1]}\n"
    (tmp_path / "s.yaml").write_text(text)
    scene = load_scene(tmp_path / "s.yaml")
    mp = MotionPlanner(scene, scene.environment_cloud)
    path = mp.plan([0.65, 0.15, 0.15], [0.95, 0.15, 0.15])
    assert path is not None and path.length_m > 1.2  # around the end of the point wall
    assert mp.plan([0.65, 0.15, 0.15], [0.85, 0.15, 0.15]) is None  # in the wall's cell
    assert mp.plan([0.65, 0.15, 0.15], [0.75, 0.15, 0.15]) is not None  # 0.05 m from that cell
