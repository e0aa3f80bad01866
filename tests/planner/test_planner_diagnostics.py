"""genmos.planner.diagnostics on its own: roll against scipy, the unit hints, the frustum checks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from genmos.octree.camera import FrustumCamera
from genmos.octree.region import SearchRegion
from genmos.planner import diagnostics as D

REGION = SearchRegion((0.0, 0.0, 1.0), (3.0, 3.0, 2.0), 16, 0.2)
CAM = FrustumCamera(60.0, 1.0, 0.2, 2.0)


@pytest.mark.parametrize("seed", range(5))
def test_roll_matches_scipy_intrinsic_zyx(seed):
    rng = np.random.default_rng(seed)
    for _ in range(20):
        yaw, pitch, roll = rng.uniform(-np.pi, np.pi), rng.uniform(-1.2, 1.2), rng.uniform(-3.1, 3.1)
        q = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
        assert D.roll_deg([0, 0, 1, *q]) == pytest.approx(np.degrees(roll), abs=1e-6)
    assert D.roll_deg([0, 0, 1, *Rotation.from_euler("Y", 89, degrees=True).as_quat()]) is None


def test_no_warning_for_a_level_camera_in_the_region():
    pose = [-1.0, -1.0, 1.0, *Rotation.from_euler("Z", 45, degrees=True).as_quat()]
    assert D.camera_warnings(REGION, CAM, pose) == []


def test_cloud_hints():
    rng = np.random.default_rng(0)
    cloud = rng.uniform([-1.4, -1.4, 0.1], [1.4, 1.4, 1.9], size=(500, 3)).astype(np.float32)
    assert D.cloud_warnings(REGION, cloud, D.points_inside(REGION, cloud)) == []
    for scale, unit in ((1000.0, "millimetres"), (100.0, "centimetres")):
        scaled = cloud * scale
        (w,) = D.cloud_warnings(REGION, scaled, D.points_inside(REGION, scaled))
        assert D.code_of(w) == "cloud_outside_region" and unit in w
    shifted = cloud + np.float32(5.0)
    (w,) = D.cloud_warnings(REGION, shifted, D.points_inside(REGION, shifted))
    assert "Units?" in w and "millimetres" not in w


def test_unknown_code_is_a_bug():
    with pytest.raises(ValueError, match="unknown warning code"):
        D.warning("made_up", "x")
