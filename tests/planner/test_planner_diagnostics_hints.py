"""genmos.planner.diagnostics: which hint a cloud outside the region gets at the thresholds the
docstring states (half the points inside after scaling, 100x the region's side), the hints' fixes,
a box grazing the frustum on its far side, and an UpdateSearchRegion's warnings (cloud and camera
pose together). Scenes worked out by hand."""

from __future__ import annotations

import numpy as np
from planner_helpers import make_agent, two_tables_config
from scipy.spatial.transform import Rotation

from genmos.octree.camera import FrustumCamera
from genmos.octree.observation import Detection
from genmos.octree.region import SearchRegion
from genmos.planner import diagnostics as D

REGION = SearchRegion((0.0, 0.0, 1.0), (3.0, 3.0, 2.0), 16, 0.2)
CAM = FrustumCamera(60.0, 1.0, 0.2, 2.0)


def _pose(yaw=0.0, roll=0.0, at=(0.0, 0.0, 1.0)):
    return [*at, *Rotation.from_euler("ZYX", [yaw, 0.0, roll], degrees=True).as_quat()]


def test_a_scale_that_brings_in_under_half_the_points_is_no_unit_hint():
    """3 of 10 points inside after scaling by 1/100: more than twice the 0 inside, but not half: no
    'Scaled by' hint; the cloud spans ~10,000 units (over 100x the region's 3 m): millimetres?"""
    cm = np.tile([50.0, 0.0, 100.0], (3, 1))  # (0.5, 0, 1) m in centimetres
    far = np.tile([10000.0, 0.0, 100.0], (7, 1))
    cloud = np.vstack([cm, far])
    (w,) = D.cloud_warnings(REGION, cloud, 0)
    assert "Scaled by" not in w
    assert "x the region's largest side: millimetres?" in w
    # 6 of 10 in after scaling: the centimetre hint
    (w,) = D.cloud_warnings(REGION, np.vstack([np.tile(cm[0], (6, 1)), far[:4]]), 0)
    assert "Scaled by 0.01, 60% would be inside: the cloud is probably in centimetres; send metres." in w


def test_the_millimetre_hint_starts_at_exactly_100_times_the_region():
    x = np.array([5000.0, 5300.0, 5150.0])  # spans 300 = 100 x 3 m; scaled by 1/100 or 1/1000 still outside
    cloud = np.column_stack([x, np.zeros(3), np.ones(3)])
    (w,) = D.cloud_warnings(REGION, cloud, 0)
    assert "It spans 300 units, 100x the region's largest side: millimetres?" in w
    just_under = np.column_stack([np.array([5000.0, 5299.0, 5150.0]), np.zeros(3), np.ones(3)])
    (w,) = D.cloud_warnings(REGION, just_under, 0)
    assert "millimetres?" not in w and "Units? (GenMOS takes metres.)" in w


def test_the_frame_hint_names_the_fix():
    cloud = np.tile([4.0, 0.0, 1.0], (5, 1))  # 4 m away: no scale or size explains it
    (w,) = D.cloud_warnings(REGION, cloud, 0)
    assert w.endswith(" Units? (GenMOS takes metres.) Frame? (points must be in the world frame, z up: apply "
                      "world_tform_camera to a camera-frame cloud.) Or the region's center/size miss the scene"
                      " (expected only if the cloud is a map larger than the region).")
    (r,) = D.camera_warnings(REGION, CAM, _pose(roll=90.0))
    assert ("GenMOS cameras look along +x with +z up (roll 0). An optical-frame pose (z forward, y down) reads "
            "as roll 90 deg, a level (w, x, y, z) quaternion as roll 180 deg") in r


def test_a_box_grazing_the_frustum_only_with_its_far_corners():
    """Camera at x 1.5 looking along world -x; the box around (1.05, -0.06, 1.29), edge 0.06: its corner
    at x 1.02, z 1.26 is 0.48 m ahead and 0.26 m up, inside the top plane (0.48 tan 30 = 0.277), the
    corners at x 1.08 (0.42 ahead, limit 0.242) or z 1.32 are not, and no frustum cell overlaps it."""
    pose = _pose(yaw=180.0, at=(1.5, 0.0, 1.0))
    det = Detection("cup", box_center=(1.05, -0.06, 1.29), box_size=(0.06, 0.06, 0.06))
    ahead, up = 1.5 - 1.02, 1.26 - 1.0
    assert up <= ahead * np.tan(np.radians(30.0)) and 0.32 > 0.42 * np.tan(np.radians(30.0))
    (w,) = D.detection_warnings(REGION, {"cup": CAM}, pose, [det])
    assert "only grazes the frustum's edge" in w


def test_region_update_warnings_give_the_cloud_and_the_camera_pose_warnings():
    agent = make_agent(two_tables_config("uniform"))
    cloud = np.tile([40.0, 0.0, 1.0], (10, 1))
    rolled = [*agent.camera_pose7[:3], *Rotation.from_euler("ZYX", [0.0, 0.0, 90.0], degrees=True).as_quat()]
    ws = D.region_update_warnings(agent, cloud, 0, rolled)
    codes = [D.code_of(w) for w in ws]
    assert codes[0] == "cloud_outside_region" and "camera_rolled" in codes
    assert [D.code_of(w) for w in D.region_update_warnings(agent, cloud, 0)] == ["cloud_outside_region"]
