"""The worked example of docs/robot-adapter.md, taken from the doc, against a live server.

The slider rig's driver is simulated: it renders a shelf scene with genmos.sim's ray casting
(``SimWorld``) and answers in the driver's own conventions (rail metres, pan/tilt radians,
millimetres in the optical frame), so the adapter's conversions are what is tested.
"""

from __future__ import annotations

import re
import types
from pathlib import Path

import numpy as np
import pytest

from genmos.client.client import GenMOSClient
from genmos.client.geometry import (
    camera_to_optical,
    quat_from_yaw_pitch,
    quat_to_matrix,
    quat_xyzw_to_wxyz,
)
from genmos.client.loop import SearchLoop
from genmos.client.types import Pose
from genmos.sim.robot import SimWorld
from genmos.sim.scene import load_scene

DOC = Path(__file__).resolve().parents[2] / "docs" / "robot-adapter.md"

SHELF_SCENE = """
version: 1
name: shelf
region: {center: [0.0, 1.0, 0.8], size: [2.4, 2.0, 1.6]}
robot:
  start: {position: [-0.5, 0.4, 1.2], yaw_deg: 137, pitch_deg: 20}
  camera: {fov_deg: 60, aspect: 1.33, near: 0.2, far: 2.5}
obstacles:
  - {name: floor, min: [-1.2, 0.0, 0.0], max: [1.2, 2.0, 0.02]}
  - {name: back, min: [-0.9, 1.8, 0.0], max: [0.9, 1.85, 1.6]}
  - {name: board0, min: [-0.9, 1.45, 0.38], max: [0.9, 1.8, 0.4]}
  - {name: board1, min: [-0.9, 1.45, 0.78], max: [0.9, 1.8, 0.8]}
  - {name: board2, min: [-0.9, 1.45, 1.18], max: [0.9, 1.8, 1.2]}
objects:
  - {id: mug, size: 0.1, position: [0.7, 1.6, 0.45]}
detector: {true_positive: 1.0, false_positive: 0.0, boxes: true, occlusion: true}
"""


def _block(marker: str, lang: str) -> str:
    m = re.search(rf"<!-- {marker} -->\n```{lang}\n(.*?)\n```", DOC.read_text(), re.DOTALL)
    assert m, f"docs/robot-adapter.md has no ```{lang} block after <!-- {marker} -->"
    return m.group(1) + "\n"


@pytest.fixture(scope="module")
def example():
    mod = types.ModuleType("slider_adapter")
    exec(compile(_block("robot-adapter-example", "python"), str(DOC), "exec"), mod.__dict__)  # noqa: S102
    return mod


@pytest.fixture(scope="module")
def config_yaml():
    return _block("robot-adapter-config", "yaml")


class SimulatedRig:
    """The rig driver's API, simulated: state is (rail m, pan rad, tilt rad); outputs are in mm in
    the optical frame. Moves outside the rail or the tilt limits are refused (False)."""

    def __init__(self, example, pan_deg: float = 137.0, tilt_deg: float = 20.0):
        scene = load_scene("shelf.yaml", SHELF_SCENE)
        self.world = SimWorld(scene, {o.id: np.asarray(o.position) for o in scene.objects}, res=0.05)
        self.sizes = {o.id: tuple(o.size) for o in scene.objects}
        self.ex = example
        self.rail, self.pan, self.tilt = 0.0, float(np.radians(pan_deg)), float(np.radians(tilt_deg))
        self.moves = 0
        self.stopped = False

    def _pose(self):
        position = self.ex.RAIL_START + self.rail * self.ex.RAIL_AXIS
        return position, quat_from_yaw_pitch(self.pan, self.tilt)

    def _to_optical_mm(self, world_points) -> np.ndarray:
        position, q = self._pose()
        opt = camera_to_optical(Pose(tuple(position), q))
        R = quat_to_matrix(opt.orientation)
        return (np.asarray(world_points, dtype=np.float64) - position) @ R * 1000.0

    # --- the driver API the adapter uses ---------------------------------------------------
    def rail_position(self) -> float:
        return self.rail

    def pan_tilt(self) -> tuple[float, float]:
        return self.pan, self.tilt

    def move(self, rail_m: float, pan: float, tilt: float) -> bool:
        if not (-1e-6 <= rail_m <= self.ex.RAIL_LENGTH + 1e-6) or not (-0.5 <= tilt <= 0.9):
            return False
        self.rail, self.pan, self.tilt = float(rail_m), float(pan), float(tilt)
        self.moves += 1
        return True

    def depth_points(self) -> np.ndarray:
        position, q = self._pose()
        return self._to_optical_mm(self.world.depth_cloud(position, q))

    def detect(self):
        position, q = self._pose()
        seen = self.world.visible(position, q)
        return [
            (oid, 0.95, self._to_optical_mm(self.world.positions[oid][None])[0], self.sizes[oid])
            for oid, ok in seen.items() if ok
        ]

    def stop(self) -> None:
        self.stopped = True


def _all_warnings(result) -> list[str]:
    return list(result.warnings) + [w for rec in result.history for w in rec.warnings]


def test_the_doc_config_is_the_adapter_rail(example, config_yaml):
    from genmos.config import load_agent_config

    cfg = load_agent_config(config_yaml)
    assert cfg.view_graph.reach_min == example.SliderPanTiltRobot.reach_min
    assert cfg.view_graph.reach_max == example.SliderPanTiltRobot.reach_max


def test_worked_example_finds_the_mug_without_a_warning(address, example, config_yaml):
    rig = SimulatedRig(example)
    robot = example.SliderPanTiltRobot(rig)
    assert not any(oid == "mug" for oid, *_ in rig.detect())  # not in view from the start
    with GenMOSClient(address, timeout=30.0) as client:
        result = SearchLoop(client, robot, "slider-1", config_yaml, max_steps=15).run()
    assert result.success and result.found == ("mug",) and result.reason == "all_found"
    assert rig.moves >= 1 and rig.stopped
    assert _all_warnings(result) == []


def _run_broken(address, robot, config_yaml, steps=2):
    with GenMOSClient(address, timeout=30.0) as client:
        return SearchLoop(client, robot, "slider-bad", config_yaml, max_steps=steps).run()


def test_forgetting_the_millimetres_warns(address, example, config_yaml):
    class NoMm(example.SliderPanTiltRobot):
        def region_cloud(self):
            world_tform_optical = camera_to_optical(self.camera_pose())
            from genmos.client.geometry import transform_points

            return transform_points(world_tform_optical, self.driver.depth_points()).astype(np.float32)

    result = _run_broken(address, NoMm(SimulatedRig(example)), config_yaml)
    w = [x for x in _all_warnings(result) if x.startswith("cloud_outside_region")]
    assert w and "millimetres" in w[0]


def test_sending_the_optical_pose_warns(address, example, config_yaml):
    class OpticalPose(example.SliderPanTiltRobot):
        def camera_pose(self):
            return camera_to_optical(super().camera_pose())

    result = _run_broken(address, OpticalPose(SimulatedRig(example)), config_yaml)
    assert any(x.startswith("camera_rolled") and "optical" in x for x in result.warnings)


def test_a_wxyz_quaternion_warns(address, example, config_yaml):
    class Wxyz(example.SliderPanTiltRobot):
        def camera_pose(self):
            p = super().camera_pose()
            return Pose(p.position, quat_xyzw_to_wxyz(p.orientation))

    # start looking at the mug, so its detection is checked against the wrong pose
    rig = SimulatedRig(example, pan_deg=70.0, tilt_deg=30.0)
    rig.rail = 1.0
    assert any(oid == "mug" for oid, *_ in rig.detect())
    result = _run_broken(address, Wxyz(rig), config_yaml, steps=1)
    codes = {x.split(":", 1)[0] for x in _all_warnings(result)}
    assert "camera_rolled" in codes and "detection_outside_frustum" in codes


def test_every_warning_code_is_documented_and_the_loop_knows_the_blocking_ones():
    from genmos.client.loop import BLOCKING_WARNINGS
    from genmos.planner.diagnostics import BLOCKING, CODES

    text = DOC.read_text()
    for code in CODES:
        assert f"| `{code}` |" in text, f"warning code {code} is not in the table of docs/robot-adapter.md"
    assert set(BLOCKING_WARNINGS) == set(BLOCKING)
