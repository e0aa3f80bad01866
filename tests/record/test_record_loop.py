"""The SearchLoop records a robot's own camera images; label-only detections become events;
a rejected request records nothing; a reused robot id gets a new recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from genmos.client.errors import InvalidArgumentError
from genmos.client.loop import SearchLoop
from genmos.client.types import Detection, Observation
from genmos.record.read import read_rows
from genmos.record.recorder import Recorder
from genmos.record.sim import recording_connect
from genmos.sim.agent_config import agent_config_yaml
from genmos.sim.robot import SimRobot, SimWorld
from genmos.sim.scene import load_scene, place_objects

REPO = Path(__file__).resolve().parents[2]


class CameraSimRobot(SimRobot):
    """The simulated robot with label-only detections (no boxes) and camera images: an RGB image
    whose value is the number of images taken so far, and a depth image of the camera's height."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.images_taken = 0

    def observe(self) -> Observation:
        obs = super().observe()
        return Observation(detections=tuple(Detection(d.label, d.score) for d in obs.detections), cloud=obs.cloud)

    def camera_images(self) -> dict[str, np.ndarray]:
        k = self.images_taken
        self.images_taken += 1
        return {"rgb": np.full((12, 16, 3), k, dtype=np.uint8),
                "depth": np.full((12, 16), float(self.position[2]), dtype=np.float32)}


def test_loop_records_camera_images_and_label_only_detections(tmp_path):
    scene = load_scene(REPO / "scenes" / "small-room.yaml")
    positions = place_objects(scene, 0, 0)
    robot = CameraSimRobot(SimWorld(scene, positions), np.random.default_rng([0, 1]))
    config = agent_config_yaml(scene, positions, prior="occupancy", planner={"type": "pouct", "num_sims": 40}, seed=0)
    images = tmp_path / "camera.rrd"
    with recording_connect(tmp_path / "server") as (client, _address, server):
        result = SearchLoop(client, robot, "cam-1", config, planner={"num_sims": 40}, max_steps=4,
                            record=str(images)).run()
        server.recorder.flush()
        (server_file,) = server.recorder.paths
    rows = read_rows(images)
    rgb, depth = rows["robot/camera/rgb"], rows["robot/camera/depth"]
    # one image per observation: the first (step 0) and one per executed step
    assert [r["step"] for r in rgb] == list(range(result.steps + 1)) == [r["step"] for r in depth]
    assert [r["Image:buffer"][0][0] for r in rgb] == list(range(result.steps + 1))
    assert all(len(r["Image:buffer"][0]) == 12 * 16 * 3 for r in rgb)
    assert all(len(r["DepthImage:buffer"][0]) == 12 * 16 * 4 for r in depth)  # float32 metres
    # the server's recording turns the label-only detections into events, not boxes
    srows = read_rows(server_file)
    assert not any(e.startswith("world/detections/") for e in srows)
    texts = [t for r in srows.get("events", []) for t in r["TextLog:text"]]
    detected = {d for rec in robot.records for d in rec.detected}
    assert detected, "the robot saw something in 4 steps"
    assert any("label-only detection of" in t for t in texts)


def test_rejected_requests_record_nothing_and_a_reused_id_gets_a_new_file(tmp_path):
    from genmos.client.types import Pose

    scene = load_scene(REPO / "scenes" / "small-room.yaml")
    positions = place_objects(scene, 0, 0)
    config = agent_config_yaml(scene, positions, prior="uniform", planner={"type": "greedy"}, seed=1)
    world = SimWorld(scene, positions)
    start = Pose(tuple(scene.start_position))
    with recording_connect(tmp_path) as (client, _address, server):
        for _ in range(2):
            client.create_agent("again", config)
            client.update_search_region("again", world.region_cloud(), start)
            with pytest.raises(InvalidArgumentError):
                client.process_observation("again", start, [Detection("no-such-object")])
            client.process_observation("again", start)
            client.delete_agent("again")
        server.recorder.flush()
        paths = list(server.recorder.paths)
    assert [p.name for p in paths] == ["again.rrd", "again-2.rrd"]
    for p in paths:
        rows = read_rows(p)
        poses = [r for r in rows["world/camera"] if r.get("Transform3D:translation")]
        assert len(poses) == 1 and poses[0]["step"] == 0  # the rejected observation left no trace
        assert len(rows["world/belief/cup"]) == 1


def test_recorder_needs_a_destination():
    with pytest.raises(ValueError, match="directory, a view_url or both"):
        Recorder(None, None)
