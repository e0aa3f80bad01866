"""The large scenes of hierarchical search (scenes/large/): they load, say what makes them hard,
exceed one octree at 0.1 m, and give a hierarchical agent config; the simulator's coarse region
cloud and local clouds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from genmos.config import load_agent_config
from genmos.sim.agent_config import agent_config_dict
from genmos.sim.robot import SimRobot, SimWorld
from genmos.sim.scene import SceneError, load_scene, place_objects

LARGE = Path(__file__).resolve().parents[2] / "scenes" / "large"


@pytest.mark.parametrize("name, min_size", [("multi-room", (12.0, 10.0)), ("open-hall", (20.0, 15.0))])
def test_large_scene_loads_and_needs_hierarchical_search(name, min_size):
    s = load_scene(LARGE / f"{name}.yaml")
    assert "Hard because" in s.comment
    assert s.region_size[0] >= min_size[0] and s.region_size[1] >= min_size[1]
    assert s.base.type == "mobile" and s.detector.true_positive == 0.9 and s.detector.occlusion
    for trial in range(4):
        pos = place_objects(s, 0, trial)
        assert set(pos) == set(s.object_ids)
    with pytest.raises(SceneError, match="octree_size"):
        agent_config_dict(s, None)  # flat at 0.1 m: more than 128 cells per side
    cfg = load_agent_config(agent_config_dict(s, None, octree_size=32, hierarchical={}))
    assert cfg.is_hierarchical and cfg.local_size() == pytest.approx(3.2)
    assert cfg.hierarchical.base_radius == pytest.approx(s.base.radius + s.clearance)


def test_multi_room_targets_are_in_different_rooms():
    s = load_scene(LARGE / "multi-room.yaml")
    for trial in range(4):
        pos = place_objects(s, 0, trial)
        rooms = {tuple(np.sign(p[:2]).astype(int)) for p in pos.values()}
        assert len(rooms) == 2, (trial, pos)


def test_coarse_region_cloud_and_local_cloud():
    s = load_scene(LARGE / "multi-room.yaml")
    world = SimWorld(s, place_objects(s, 0), res=0.1)
    fine = SimRobot(world, np.random.default_rng(0)).region_cloud()
    robot = SimRobot(world, np.random.default_rng(0), region_step=0.3)
    coarse = robot.region_cloud()
    assert 0 < len(coarse) < len(fine) / 4
    c, size = np.array([3.0, 2.5, 0.95]), np.array([3.2, 3.2, 2.0])
    local = robot.local_cloud(c, size)
    assert len(local) and np.all(np.abs(local - c) <= size / 2 + 1e-5)
    inside = fine[np.all(np.abs(fine - c) <= size / 2, axis=1)]
    assert len(local) >= 0.9 * len(inside)  # the box at the full sampling
