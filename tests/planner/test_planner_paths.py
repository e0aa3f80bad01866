"""PathMap: travel lengths through the agent's free space, against hand-computed geometry."""

import math

import numpy as np
import pytest

from genmos.config import MotionConfig
from genmos.octree.occupancy import OccupancyOctree
from genmos.octree.region import SearchRegion
from genmos.planner.paths import PathMap


def _region(size=16):
    # grid cell (i, j, k) spans world [i, i+1) * 0.1 - 0.8 (centre 0, 1.6 m cube)
    return SearchRegion(np.zeros(3), (1.6, 1.6, 1.6), size, 0.1)


def _wall_with_hole(region, hole_y):
    occ = OccupancyOctree(region)
    occ.occupied[8, :, :] = True
    occ.occupied[8, hole_y, :] = False  # a slot one cell wide, every height
    return occ


def test_free_base_straight_when_clear():
    region = _region()
    occ = OccupancyOctree(region)
    pm = PathMap(region, occ, MotionConfig())
    pos = np.array([[2.5, 2.5, 2.5], [12.5, 9.5, 6.5]])
    d = pm.distances(pos)
    assert d[0, 1] == pytest.approx(math.dist(pos[0], pos[1]) * 0.1)
    assert d[1, 0] == pytest.approx(d[0, 1])


def test_free_base_goes_through_the_hole():
    region = _region()
    occ = _wall_with_hole(region, hole_y=2)
    pm = PathMap(region, occ, MotionConfig())
    a, b = np.array([4.5, 8.5, 8.5]), np.array([12.5, 8.5, 8.5])
    d = pm.distances(np.stack([a, b]))[0, 1]
    hole = np.array([8.5, 2.5, 8.5])
    shortest = (math.dist(a, hole) + math.dist(hole, b)) * 0.1  # the Euclidean detour through the slot
    assert shortest <= d <= 1.12 * shortest
    assert d > 1.5 * math.dist(a, b) * 0.1


def test_sealed_wall_makes_the_other_side_unreachable():
    region = _region()
    occ = OccupancyOctree(region)
    occ.occupied[8, :, :] = True
    pm = PathMap(region, occ, MotionConfig())
    d = pm.distances(np.array([[4.5, 8.5, 8.5], [12.5, 8.5, 8.5], [5.5, 3.5, 3.5]]))
    assert np.isinf(d[0, 1]) and np.isinf(d[1, 0])
    assert np.isfinite(d[0, 2])


def test_mobile_base_drives_around_a_table_it_could_fly_over():
    region = _region()
    occ = OccupancyOctree(region)
    floor_k = 0  # world z -0.8 .. -0.7: the floor slab
    occ.occupied[:, :, floor_k] = True
    occ.occupied[5:11, 0:13, 1:5] = True  # a table block 0.4 m high, open only at y >= 13
    motion = MotionConfig(base="mobile", base_radius=0.0, base_height=0.5, floor_z=-0.7)
    pm = PathMap(region, occ, motion)
    a, b = np.array([2.5, 2.5, 10.5]), np.array([13.5, 2.5, 10.5])
    # the free camera flies straight over the table; the base must go round its end (y >= 13)
    fly = PathMap(region, occ, MotionConfig()).distances(np.stack([a, b]))[0, 1]
    assert fly == pytest.approx(1.1)
    d = pm.distances(np.stack([a, b]))[0, 1]
    corner1, corner2 = np.array([5.0, 13.0]), np.array([11.0, 13.0])
    detour = (math.dist(a[:2], corner1) + 6.0 + math.dist(corner2, b[:2])) * 0.1
    assert detour <= d + 1e-9 and d <= 1.12 * detour
    # standing above the table is impossible for the base
    assert not pm.reachable_cells(np.array([[7.5, 5.5, 10.5]]))[0]
    assert pm.reachable_cells(np.array([[7.5, 14.5, 10.5]]))[0]


def test_mobile_base_radius_and_height_band():
    region = _region()
    occ = OccupancyOctree(region)
    occ.occupied[:, :, 0] = True  # floor
    occ.occupied[8, 8, 1:3] = True  # a post 0.2 m high
    occ.occupied[3, 3, 12] = True  # a lamp 1.1 m above the floor: above the base
    low = PathMap(region, occ, MotionConfig(base="mobile", base_radius=0.0, base_height=0.5, floor_z=-0.7))
    wide = PathMap(region, occ, MotionConfig(base="mobile", base_radius=0.2, base_height=0.5, floor_z=-0.7))
    assert low.blocked.sum() == 1 and low.blocked[8, 8]
    # radius 0.2 m = 2 cells: every column whose centre is within 2 cells of the post's
    ij = np.argwhere(np.ones((16, 16), dtype=bool))
    want = (((ij - [8, 8]) ** 2).sum(axis=1) <= 4).reshape(16, 16)
    np.testing.assert_array_equal(wide.blocked, want)
    # the vertical move of the camera is added to a mobile base's length
    d = low.distances(np.array([[2.5, 2.5, 4.5], [2.5, 2.5, 10.5]]))[0, 1]
    assert d == pytest.approx(0.6)


def test_robot_inside_the_grown_obstacle_leaves_through_the_nearest_free_cell():
    region = _region()
    occ = OccupancyOctree(region)
    occ.occupied[:, :, 0] = True
    occ.occupied[8, 8, 1:3] = True
    pm = PathMap(region, occ, MotionConfig(base="mobile", base_radius=0.2, base_height=0.5, floor_z=-0.7))
    robot = np.array([9.5, 8.5, 6.5])  # one cell from the post, inside its grown footprint
    d = pm.distances(np.array([robot, [13.5, 8.5, 6.5]]), snap=0)
    assert np.isfinite(d[0, 1]) and d[0, 1] >= 0.3 - 1e-9
    assert np.isinf(pm.distances(np.array([[13.5, 8.5, 6.5], robot]), snap=None)[0, 1])
