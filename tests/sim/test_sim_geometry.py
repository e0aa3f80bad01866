"""Exact ray-box intersection, frustum, rotations and the voxel ray march on hand cases."""

import numpy as np

from genmos.sim import geometry as geo

UNIT_MIN = np.array([[0.0, 0.0, 0.0]])
UNIT_MAX = np.array([[1.0, 1.0, 1.0]])


def test_ray_box_hand_cases():
    o = np.array([[-1.0, 0.5, 0.5], [0.5, 0.5, 0.5], [-1.0, 2.0, 0.5], [2.0, 0.5, 0.5], [-1.0, 0.0, 0.0],
                  [-1.0, -1.0, 0.5], [0.5, 0.5, 3.0]])
    d = np.array([[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0],
                  [1.0, 1.0, 0], [0, 0, -2.0]])
    t = geo.ray_box_entry(o, d, UNIT_MIN, UNIT_MAX)[:, 0]
    assert t[0] == 1.0          # enters the -x face
    assert t[1] == 0.0          # starts inside
    assert np.isinf(t[2])       # parallel, outside the y slab
    assert np.isinf(t[3])       # box behind the ray
    assert t[4] == 1.0          # along an edge (closed box)
    assert t[5] == 1.0          # diagonal, through the corner edge at (0, 0)
    assert t[6] == 1.0          # non-unit direction: t in units of |d|


def test_ray_box_many_boxes_first_hit():
    bmin = np.array([[2.0, -1, -1], [5.0, -1, -1], [1.0, 3, 3]])
    bmax = np.array([[3.0, 1, 1], [6.0, 1, 1], [2.0, 4, 4]])
    o = np.zeros((3, 3))
    d = np.array([[1.0, 0, 0], [-1.0, 0, 0], [1.0, 3.5, 3.5]])
    t, idx = geo.first_box_hit(o, d, bmin, bmax)
    assert t[0] == 2.0 and idx[0] == 0
    assert np.isinf(t[1]) and idx[1] == -1
    assert np.isclose(t[2], 1.0) and idx[2] == 2


def test_rotations_and_frustum():
    q = geo.quat_from_yaw_pitch(np.pi / 2, 0.0)  # looking along +y
    assert np.allclose(geo.quat_to_matrix(q) @ [1, 0, 0], [0, 1, 0])
    down = geo.quat_from_yaw_pitch(0.0, np.pi / 2)
    assert np.allclose(geo.quat_to_matrix(down) @ [1, 0, 0], [0, 0, -1])
    assert np.isclose(geo.rotation_angle(q, (0, 0, 0, 1)), np.pi / 2)
    la = geo.look_at_quat([0, 0, 1], [1, 1, 0])
    assert np.allclose(geo.quat_to_matrix(la) @ [1, 0, 0], np.array([1, 1, -1]) / np.sqrt(3))
    pts = np.array([[1.0, 0, 0], [1.0, 0.57, 0], [1.0, 0.58, 0], [0.1, 0, 0], [2.1, 0, 0], [-1.0, 0, 0],
                    [1.0, 0, 0.57], [1.0, 0, 0.28]])
    inside = geo.in_frustum(pts, [0, 0, 0], (0, 0, 0, 1), 60, 2.0, 0.2, 2.0)
    # tan(30 deg) = 0.577; aspect 2 halves the vertical extent
    assert inside.tolist() == [True, True, False, False, False, False, False, True]


def test_frustum_rays_unit_depth():
    q = geo.quat_from_yaw_pitch(0.3, 0.2)
    r = geo.frustum_rays(q, 60, 1.0, 5, 5)
    depth = r @ (geo.quat_to_matrix(q) @ [1, 0, 0])
    assert r.shape == (25, 3) and np.allclose(depth, 1.0)


def test_voxel_march():
    pts = np.array([[1.05, 0.05, 0.05]])
    g = geo.VoxelGrid(pts, 0.1)
    o = np.array([[0.0, 0.05, 0.05], [0.0, 0.25, 0.05], [0.0, 0.05, 0.05]])
    d = np.array([[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    t = g.march(o, d, np.array([2.0, 2.0, 0.9]))
    assert 0.99 <= t[0] <= 1.03 and np.isinf(t[1]) and np.isinf(t[2])
    t_ign = g.march(o[:1], d[:1], 2.0, ignore_min=np.array([[0.9, -1, -1]]), ignore_max=np.array([[1.2, 1, 1]]))
    assert np.isinf(t_ign[0])
    assert g.is_occupied(np.array([[1.01, 0.01, 0.01], [0.5, 0.5, 0.5]])).tolist() == [True, False]


def test_box_surface_points_lie_on_faces():
    pts = geo.box_surface_points(np.array([0.0, 0, 0]), np.array([1.0, 0.5, 0.2]), 0.1)
    on_face = np.isclose(pts, 0).any(axis=1) | np.isclose(pts, [1.0, 0.5, 0.2]).any(axis=1)
    assert on_face.all()
    assert geo.points_in_boxes(pts, np.array([[0.0, 0, 0]]), np.array([[1.0, 0.5, 0.2]])).all()
    assert not geo.points_in_boxes(pts, np.array([[0.0, 0, 0]]), np.array([[1.0, 0.5, 0.2]]), strict=True).any()
    # spacing: neighbouring points on the top face are at most 0.1 apart
    top = pts[np.isclose(pts[:, 2], 0.2)]
    assert len(np.unique(top[:, 0].round(6))) == 11


def test_ray_box_matches_brute_force_sampling():
    rng = np.random.default_rng(5)
    n_rays, n_boxes = 200, 6
    o = rng.uniform(-2, 2, (n_rays, 3))
    d = rng.normal(size=(n_rays, 3))
    d[::7, 0] = 0.0  # some rays parallel to a slab
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = rng.uniform(-1, 1, (n_boxes, 3))
    h = rng.uniform(0.1, 0.6, (n_boxes, 3))
    t = geo.ray_box_entry(o, d, c - h, c + h)
    ts = np.arange(0, 6, 1e-3)
    p = o[:, None, :] + ts[None, :, None] * d[:, None, :]  # (R, T, 3)
    for b in range(n_boxes):
        inside = ((p >= c[b] - h[b]) & (p <= c[b] + h[b])).all(axis=2)
        hit = inside.any(axis=1)
        first = np.where(hit, ts[np.argmax(inside, axis=1)], np.inf)
        both = hit & np.isfinite(t[:, b])
        assert np.all(np.abs(first[both] - t[both, b]) <= 1.5e-3)
        # a sampled hit always means an exact hit
        assert np.all(np.isfinite(t[hit, b]))
        # an exact hit the sampling missed is beyond the sampled range or a graze: the ray point at t
        # lies on the box (within float tolerance)
        exact_only = np.flatnonzero(np.isfinite(t[:, b]) & ~hit)
        for r in exact_only:
            if t[r, b] < 5.99:
                q = o[r] + t[r, b] * d[r]
                assert np.all(q >= c[b] - h[b] - 1e-9) and np.all(q <= c[b] + h[b] + 1e-9)
