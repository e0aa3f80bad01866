"""SimWorld / SimRobot: visibility with and without occlusion, motion time, reach clipping, clouds, detections."""

import numpy as np
import pytest

from genmos.client.robot import Robot
from genmos.client.types import Find, MoveViewpoint, Pose
from genmos.sim import geometry as geo
from genmos.sim.robot import SimRobot, SimWorld
from genmos.sim.scene import load_scene

# a wall between the start (x = -1) and target a (x = 1); target b off to the side, in plain view
SCENE = """\
version: 1
region: {{center: [0, 0, 1], size: [4, 4, 2]}}
robot:
  start: {{position: [-1, 0, 1], yaw_deg: 0}}
  camera: {{fov_deg: 90, aspect: 1.0, near: 0.1, far: 3.0}}
  speed: {{linear: 0.5, angular: 1.0}}
  reach: {{min: [-1.5, -1.5, 0.2], max: [1.5, 1.5, 1.8]}}
obstacles:
  - {{name: wall, min: [0, -0.5, 0], max: [0.1, 0.5, 2]}}
objects:
  - {{id: a, size: 0.2, position: [1, 0, 1]}}
  - {{id: b, size: 0.2, position: [0.5, 1.0, 1]}}
detector: {{true_positive: {tp}, false_positive: {fp}, boxes: {boxes}, occlusion: {occ}}}
"""


def make(tp=1.0, fp=0.0, boxes="true", occ="true", seed=0, depth_cloud=False):
    s = load_scene("s.yaml", text=SCENE.format(tp=tp, fp=fp, boxes=boxes, occ=occ))
    w = SimWorld(s, {"a": np.array([1.0, 0, 1]), "b": np.array([0.5, 1.0, 1])}, res=0.1)
    return SimRobot(w, np.random.default_rng(seed), depth_cloud=depth_cloud)


def move(robot, pos, quat=(0, 0, 0, 1)):
    return robot.move_to(MoveViewpoint("m", Pose(tuple(pos), tuple(quat)), 0, 0.0))


def test_implements_robot_protocol():
    assert isinstance(make(), Robot)


def test_visibility_with_and_without_occlusion():
    r = make(occ="true")
    assert r.world.visible(r.position, r.orientation) == {"a": False, "b": True}
    assert r.world.visible(r.position, r.orientation, occlusion=False) == {"a": True, "b": True}
    # from beside the wall the view to a is clear; looking away, nothing is in the frustum
    assert r.world.visible([0.2, -1.0, 1.0], geo.look_at_quat([0.2, -1, 1], [1, 0, 1]))["a"]
    assert r.world.visible([-1, 0, 1], geo.quat_from_yaw_pitch(np.pi, 0)) == {"a": False, "b": False}


def test_target_hidden_behind_other_target():
    s = load_scene("s.yaml", text=SCENE.format(tp=1.0, fp=0.0, boxes="true", occ="true"))
    # b lies between this camera and a (a at x=1, b halfway): a is hidden by b
    w = SimWorld(s, {"a": np.array([1.0, 0, 1]), "b": np.array([0.5, -1.0, 1.0])})
    cam = np.array([0.0, -2.0, 1.0])
    q = geo.look_at_quat(cam, [1, 0, 1])
    assert w.visible(cam, q) == {"a": False, "b": True}
    w = SimWorld(s, {"a": np.array([1.0, 0, 1]), "b": np.array([0.5, -1.5, 0.3])})  # b out of the way
    assert w.visible(cam, q)["a"]


def test_environment_cloud_occludes():
    s = load_scene("s.yaml", text=SCENE.format(tp=1.0, fp=0.0, boxes="true", occ="true").replace(
        "  - {name: wall, min: [0, -0.5, 0], max: [0.1, 0.5, 2]}\n", "  []\n").replace("obstacles:\n  []", "obstacles: []"))
    ys, zs = np.meshgrid(np.arange(-0.5, 0.5, 0.03), np.arange(0.5, 1.5, 0.03))
    wall = np.column_stack([np.full(ys.size, 0.0), ys.ravel(), zs.ravel()]).astype(np.float32)
    object.__setattr__(s, "environment_cloud", wall)
    w = SimWorld(s, {"a": np.array([1.0, 0, 1]), "b": np.array([0.5, 1.0, 1])})
    assert w.visible([-1, 0, 1], (0, 0, 0, 1)) == {"a": False, "b": True}
    assert w.visible([-1, 0, 1], (0, 0, 0, 1), occlusion=False)["a"]


def test_motion_time_path_and_reach_clipping():
    r = make()
    assert move(r, (-1.0, 0.0, 1.5))  # 0.5 m at 0.5 m/s, no turn
    assert np.isclose(r.motion_time_s, 1.0) and np.isclose(r.path_length_m, 0.5)
    q = geo.quat_from_yaw_pitch(np.pi / 2, 0.0)
    assert move(r, (-1.0, 0.0, 1.5), q)  # a quarter turn at 1 rad/s
    assert np.isclose(r.motion_time_s, 1.0 + np.pi / 2)
    assert move(r, (-1.0, 0.0, 5.0), q)  # above reach: clipped to z = 1.8, still a move
    assert r.clipped_moves == 1
    assert np.allclose(r.camera_pose().position, (-1.0, 0.0, 1.8))
    assert np.isclose(r.path_length_m, 0.8)
    assert len(r.trajectory) == 4


def test_observe_detections_boxes_and_label_only():
    r = make(occ="false")
    dets = {d.label: d for d in r.observe().detections}
    assert set(dets) == {"a", "b"}
    assert dets["a"].box.size == (0.2, 0.2, 0.2)
    assert np.linalg.norm(np.subtract(dets["a"].box.center.position, (1, 0, 1))) < 0.1
    r = make(boxes="false")
    (d,) = r.observe().detections
    assert d.label == "b" and d.box is None


def test_true_positive_rate():
    r = make(tp=0.5, seed=3)
    hits = sum(len(r.observe().detections) for _ in range(400))  # only b is visible
    assert 150 < hits < 250


def test_false_positives_land_in_view():
    r = make(tp=1.0, fp=0.5, seed=1)
    spurious = [d for _ in range(200) for d in r.observe().detections if d.label == "a"]
    assert 50 < len(spurious) < 150
    centers = np.array([d.box.center.position for d in spurious])
    assert geo.in_frustum(centers, r.position, r.orientation, 90, 1.0, 0.1, 3.0).all()


def test_signal_find_is_ground_truth():
    r = make()
    at = {"a": (1.0, 0.0, 1.0), "b": (0.5, 1.0, 1.0)}
    assert r.signal_find(Find("f", ("a", "b"), at)) == ["b"]  # a is behind the wall
    assert r.false_finds == 1 and r.found == ["b"]
    assert r.false_find_reasons == {"not_visible": 1, "wrong_location": 0}
    move(r, (0.2, -1.0, 1.0), geo.look_at_quat([0.2, -1, 1], [1, 0, 1]))
    assert r.signal_find(Find("f2", ("a",), at)) == ["a"]
    assert r.found == ["b", "a"]


def test_region_cloud_samples_surfaces_inside_region():
    r = make()
    c = r.region_cloud()
    assert c.dtype == np.float32 and c.shape[1] == 3
    wall_min, wall_max = np.array([0, -0.5, 0]), np.array([0.1, 0.5, 2])
    assert geo.points_in_boxes(c, wall_min[None] - 1e-6, wall_max[None] + 1e-6).all()
    assert not geo.points_in_boxes(c, wall_min[None], wall_max[None], strict=True).any()
    # spacing about res / 2: every 0.1 m cell of the wall's -x face holds a point
    face = c[np.isclose(c[:, 0], 0.0)]
    cells = {tuple(k) for k in np.floor(face[:, 1:] / 0.1 + 1e-6).astype(int)}
    assert len(cells) >= 10 * 20
    assert not (r.world.positions["a"] == c).all(axis=1).any()  # no target points in the map


def test_depth_cloud_hits_first_surface():
    r = make(depth_cloud=True)
    cloud = r.observe().cloud
    assert cloud is not None and len(cloud) > 100
    assert geo.in_frustum(cloud, r.position, r.orientation, 90, 1.0, 0.1, 3.0 + 1e-6).all()
    # the straight-ahead ray stops at the wall's -x face; nothing behind the wall is returned
    assert np.isclose(cloud[:, 0].min(), 0.0, atol=1e-5)
    behind = (cloud[:, 0] > 0.1) & (np.abs(cloud[:, 1]) < 0.3) & (np.abs(cloud[:, 2] - 1) < 0.3)
    assert not behind.any()


@pytest.mark.parametrize("dist, seen", [(2.8, True), (3.2, False)])
def test_target_range_limited_by_far(dist, seen):
    s = load_scene("s.yaml", text=SCENE.format(tp=1.0, fp=0.0, boxes="true", occ="true"))
    w = SimWorld(s, {"a": np.array([-1, -dist, 1]), "b": np.array([0.5, 1.0, 1])})
    q = geo.quat_from_yaw_pitch(-np.pi / 2, 0)  # looking along -y
    assert w.visible([-1, 0, 1], q)["a"] is seen


def test_lab121_world():

    from genmos.sim.scene import shared_data_dir

    lab = shared_data_dir() / "lab121" / "scene.yaml"
    if not lab.exists():
        pytest.skip(f"lab121 data not present at {lab.parent}")
    s = load_scene(lab)
    from genmos.sim.scene import place_objects

    w = SimWorld(s, place_objects(s, 0, trial=2), res=0.1)
    c = w.region_cloud()
    assert len(c) > 1000
    assert ((c >= s.region_min - 1e-5) & (c <= s.region_max + 1e-5)).all()
    assert not geo.points_in_boxes(c, w.object_min, w.object_max).any()  # the map has no targets
    # looking at a target from 1 m away: occlusion can only remove visibility, never add it
    for k, oid in enumerate(w.object_ids):
        t = w.positions[oid]
        cam = t + np.array([1.0, 0.0, 0.3])
        q = geo.look_at_quat(cam, t)
        assert w.visible(cam, q, occlusion=False)[oid]
        assert w.visible(cam, q, occlusion=True)[oid] <= w.visible(cam, q, occlusion=False)[oid]
    d = w.depth_cloud(np.array(s.start_position), geo.quat_from_yaw_pitch(np.pi / 2, 0.0))
    assert len(d) > 100  # the map's surfaces are seen by the depth camera


def test_partly_visible_target_counts_as_visible():
    s = load_scene("s.yaml", text=SCENE.format(tp=1.0, fp=0.0, boxes="true", occ="true"))
    cam, q = np.array([-1.5, -1.5, 1.0]), (0, 0, 0, 1)  # looking along +x, fov 90: |y - cam_y| <= depth
    # b's center is just outside the frustum (46 deg off axis), its near edge inside (42 deg)
    w = SimWorld(s, {"a": np.array([1.0, -1.5, 1.0]), "b": np.array([-0.5, -0.45, 1.0])})
    centers = np.array([[-0.5, -0.45, 1.0]])
    assert not geo.in_frustum(centers, cam, q, 90, 1.0, 0.1, 3.0)[0]
    assert w.visible(cam, q)["b"]
    # moved 0.2 m further out, no part of b is in view
    w = SimWorld(s, {"a": np.array([1.0, -1.5, 1.0]), "b": np.array([-0.5, -0.25, 1.0])})
    assert not w.visible(cam, q)["b"]


def test_environment_cloud_points_inside_a_target_are_ignored():
    # the map was recorded with target a in place: a dense blob of points fills a's box (and a wall stands
    # elsewhere); those points must not be in the region cloud, the depth image, or hide a
    s = load_scene("s.yaml", text=SCENE.format(tp=1.0, fp=0.0, boxes="true", occ="true").replace(
        "  - {name: wall, min: [0, -0.5, 0], max: [0.1, 0.5, 2]}\n", "  []\n").replace("obstacles:\n  []", "obstacles: []"))
    g = np.arange(-0.095, 0.1, 0.01)
    blob = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3) + [1.0, 0.0, 1.0]
    ys, zs = np.meshgrid(np.arange(-0.5, 0.5, 0.03), np.arange(0.5, 1.5, 0.03))
    wall = np.column_stack([np.full(ys.size, 0.0), ys.ravel(), zs.ravel()]) + [0.0, 1.5, 0.0]
    object.__setattr__(s, "environment_cloud", np.concatenate([blob, wall]).astype(np.float32))
    w = SimWorld(s, {"a": np.array([1.0, 0, 1]), "b": np.array([0.5, 1.0, 1])})
    c = w.region_cloud()
    assert len(c) == len(wall) and not geo.points_in_boxes(c, w.object_min, w.object_max).any()
    assert w.visible([-1, 0, 1], (0, 0, 0, 1))["a"]
    d = w.depth_cloud(np.array([-1.0, 0, 1]), (0, 0, 0, 1))
    front = d[(np.abs(d[:, 1]) < 0.05) & (np.abs(d[:, 2] - 1) < 0.05)]
    assert len(front) and np.allclose(front[:, 0], 0.9, atol=1e-6)  # the target's own -x face, not a voxel
