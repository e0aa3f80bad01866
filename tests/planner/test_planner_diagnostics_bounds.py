"""genmos.planner.diagnostics at its thresholds, worked out by hand: half the cloud inside, roll
60 / 135 deg, 200 near points and 5% in front, where a dropped box detection lies (behind, past
the far plane, short of the near plane, off-axis angles), and the unreachable-node warnings."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from genmos.octree.camera import FrustumCamera
from genmos.octree.observation import Detection
from genmos.octree.region import SearchRegion
from genmos.planner import diagnostics as D
from genmos.planner.view_graph import ViewGraph

REGION = SearchRegion((0.0, 0.0, 1.0), (3.0, 3.0, 2.0), 16, 0.2)
CAM = FrustumCamera(60.0, 1.0, 0.2, 2.0)
LEVEL = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]  # at (0, 0, 1) looking along world +x


def test_cloud_outside_region_starts_below_half_inside():
    inside = np.zeros((5, 3)) + [0.0, 0.0, 1.0]
    outside = np.zeros((5, 3)) + [50.0, 0.0, 1.0]
    assert D.cloud_warnings(REGION, np.vstack([inside, outside]), 5) == []
    (w,) = D.cloud_warnings(REGION, np.vstack([inside[:4], outside, outside[:1]]), 4)
    assert w.startswith("cloud_outside_region: only 4 of 10 points (40.0%) lie inside the search region "
                        "(center (0, 0, 1), size (3, 3, 2) m); the cloud spans (0, 0, 1) to (50, 0, 1).")
    assert D.cloud_warnings(REGION, np.zeros((0, 3)), 0) == []


def test_cloud_far_larger_than_the_region_is_hinted_as_millimetres():
    rng = np.random.default_rng(1)
    cloud = rng.uniform(5000.0, 5400.0, size=(300, 3))  # spans ~400 units > 100 x 3 m; no scale brings it in
    (w,) = D.cloud_warnings(REGION, cloud, D.points_inside(REGION, cloud))
    assert "x the region's largest side: millimetres?" in w


def _pose(yaw=0.0, pitch=0.0, roll=0.0, at=(0.0, 0.0, 1.0)):
    return [*at, *Rotation.from_euler("ZYX", [yaw, pitch, roll], degrees=True).as_quat()]


@pytest.mark.parametrize("roll, side", [(59.5, None), (60.5, "sideways"), (-61.0, "sideways"), (134.0, "sideways"),
                                        (136.0, "down"), (-170.0, "down"), (0.0, None)])
def test_camera_rolled_above_60_degrees(roll, side):
    ws = [w for w in D.camera_warnings(REGION, CAM, _pose(roll=roll)) if D.code_of(w) == "camera_rolled"]
    if side is None:
        assert ws == []
    else:
        (w,) = ws
        assert w.startswith(f"camera_rolled: camera_pose is rolled {roll:.0f} deg about its view axis (its +z axis "
                            f"points {side});")


def test_camera_that_sees_no_region():
    away = _pose(yaw=180.0, at=(-1.6, 0.0, 1.0))  # on the region's -x face, looking out
    (w,) = D.camera_warnings(REGION, CAM, away, what="pose")
    assert w.startswith("camera_sees_no_region: pose at (-1.6, 0, 1) looking along (-1, 1.22e-16, 0) sees none")
    assert D.camera_warnings(REGION, CAM, _pose(yaw=180.0, at=(1.0, 0.0, 1.0))) == []


def _cloud(behind: int, ahead: int, far_away: int = 0) -> np.ndarray:
    """Points 1 m behind / ahead of the LEVEL camera, and some 2.5 m ahead (beyond far 2 m)."""
    return np.vstack([np.tile([-1.0, 0.0, 1.0], (behind, 1)), np.tile([1.0, 0.0, 1.0], (ahead, 1)),
                      np.tile([2.5, 0.0, 1.0], (far_away, 1))])


def test_camera_faces_away_needs_200_near_points_and_under_5_percent_ahead():
    assert D.facing_warnings(CAM, LEVEL, _cloud(199, 0, far_away=500)) == []  # only 199 near
    (w,) = D.facing_warnings(CAM, LEVEL, _cloud(200, 0, far_away=500))
    assert w.startswith("camera_faces_away: of the 200 cloud points within 2 m of camera_pose, only 0 lie in front")
    assert D.facing_warnings(CAM, LEVEL, _cloud(190, 10)) == []  # 10 of 200 = 5%: enough
    (w,) = D.facing_warnings(CAM, LEVEL, _cloud(191, 9))
    assert "of the 200 cloud points" in w and "only 9 lie in front" in w
    on_far = np.vstack([_cloud(200, 0), np.tile([-2.0, 0.0, 1.0], (5, 1))])  # exactly at far counts as near
    assert "of the 205 cloud points" in D.facing_warnings(CAM, LEVEL, on_far)[0]


def _det(center, size=0.1):
    return Detection("cup", box_center=tuple(center), box_size=(size, size, size))


@pytest.mark.parametrize("center, where", [
    ((-0.5, 0.0, 1.0), "(0.50 m away) is behind the camera (180 deg off its view axis)"),
    ((0.0, 0.0, 1.0), "(0.00 m away) is at the camera position"),
    ((1.3, 0.0, 1.0), "is 0.30 m beyond the far plane (2 m)"),  # cam far 1 m below
    ((0.1, 0.0, 1.0), "is 0.10 m short of the near plane (0.2 m)"),
    ((0.5, 0.5, 1.0), ("is 45 deg left / 0 deg up of the view axis (the frustum's half-angles are 30 deg "
                       "horizontal, 30 deg vertical)")),
    ((0.5, 0.0, 0.3), "is 0 deg left / -54 deg up of the view axis"),
])
def test_dropped_detection_says_where_it_is(center, where):
    cam = FrustumCamera(60.0, 1.0, 0.2, 1.0) if center[0] == 1.3 else CAM
    where = where.replace("(2 m)", "(1 m)") if center[0] == 1.3 else where
    (w,) = D.detection_warnings(REGION, {"cup": cam}, LEVEL, [_det(center, 0.02)])
    assert D.code_of(w) == "detection_outside_frustum" and where in w, w


def test_detections_in_the_frustum_label_only_or_of_other_objects_are_not_warned():
    assert D.detection_warnings(REGION, {"cup": CAM}, LEVEL, [_det((1.0, 0.0, 1.0))]) == []
    assert D.detection_warnings(REGION, {"cup": CAM}, LEVEL, [Detection("cup")]) == []
    assert D.detection_warnings(REGION, {"book": CAM}, LEVEL, [_det((-1.0, 0.0, 1.0))]) == []


def test_detection_outside_the_region_in_front():
    (w,) = D.detection_warnings(REGION, {"cup": CAM}, [0.0, 0.0, 1.0, 0, 0, 0, 1], [_det((1.8, 0.0, 1.0), 0.02)])
    assert "in front of the camera but outside the search region" in w


def _graph(n):
    pos = np.arange(n * 3, dtype=float).reshape(n, 3)
    return ViewGraph(pos, pos * 5, np.zeros((0, 2), dtype=np.int64), notes=["view_graph_small: a note"])


def test_graph_warnings_unreachable_nodes():
    g = _graph(8)
    assert D.graph_warnings(g, [], 0) == ["view_graph_small: a note"]
    assert D.graph_warnings(g, [0], 0) == ["view_graph_small: a note"]  # the robot's own node is not counted
    _, w = D.graph_warnings(g, [3, 1], 0)
    assert w == ("nodes_unreachable: 2 node(s) marked unreachable after an aborted move and avoided until the "
                 "graph is resampled or the occupancy there changes: 1 at (3, 4, 5), 3 at (9, 10, 11).")
    _, w = D.graph_warnings(g, [1, 2, 3, 4, 5, 6, 7], 0)
    assert w.startswith("all_nodes_unreachable: every view graph node but the robot's (7) is marked unreachable "
                        "after aborted moves (nodes 1 at (3, 4, 5), 2 at (6, 7, 8), 3 at (9, 10, 11), 4 at (12, 13, "
                        "14), 5 at (15, 16, 17));")
    _, w = D.graph_warnings(g, [0, 2, 3, 4, 5, 6, 7], 1)  # robot at node 1: the others are all marked
    assert D.code_of(w) == "all_nodes_unreachable"
    _, w = D.graph_warnings(g, [2, 3, 4, 5, 6, 7], 1)
    assert D.code_of(w) == "nodes_unreachable"


def test_widest_camera_is_the_farthest_then_the_widest():
    from types import SimpleNamespace

    cams = {"a": FrustumCamera(60.0, 1.0, 0.2, 2.0), "b": FrustumCamera(90.0, 1.0, 0.2, 2.0),
            "c": FrustumCamera(120.0, 1.0, 0.2, 1.5)}
    assert D.widest_camera(SimpleNamespace(cameras=cams)) is cams["b"]
