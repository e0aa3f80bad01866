"""TF chain composition, the optical -> camera conversion and Detection3DArray -> world detections."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from genmos_clients.movo.detections import best_hypothesis, to_world
from genmos_clients.movo.tf import TFBuffer, TransformError, matrix_to_pose, transform_points
from movo_fake import SimMovo, tf_msg
from scipy.spatial.transform import Rotation

from genmos.client.geometry import optical_to_camera, quat_to_matrix


def random_tf(rng) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    m[:3, 3] = rng.uniform(-2, 2, 3)
    return m


def test_lookup_composes_chains_through_the_common_ancestor():
    rng = np.random.default_rng(0)
    #   map -> odom -> base -> torso -> head -> cam ;  base -> laser ; map -> other
    edges = [("map", "odom"), ("odom", "base"), ("base", "torso"), ("torso", "head"), ("head", "cam"),
             ("base", "laser"), ("map", "other")]
    mats = {c: random_tf(rng) for _, c in edges}
    tf = TFBuffer()
    tf.ingest({"transforms": [tf_msg(p, c, mats[c], {"secs": 0, "nsecs": 0}) for p, c in edges[:4]]})
    tf.ingest({"transforms": [tf_msg("/" + p, c, mats[c], {"secs": 0, "nsecs": 0}) for p, c in edges[4:]]})
    map_cam = mats["odom"] @ mats["base"] @ mats["torso"] @ mats["head"] @ mats["cam"]
    np.testing.assert_allclose(tf.lookup("map", "cam"), map_cam, atol=1e-9)
    np.testing.assert_allclose(tf.lookup("/map", "/cam"), map_cam, atol=1e-9)  # tf1-style names
    laser_cam = np.linalg.inv(mats["laser"]) @ mats["torso"] @ mats["head"] @ mats["cam"]
    np.testing.assert_allclose(tf.lookup("laser", "cam"), laser_cam, atol=1e-9)
    other_base = np.linalg.inv(mats["other"]) @ mats["odom"] @ mats["base"]
    np.testing.assert_allclose(tf.lookup("other", "base"), other_base, atol=1e-9)
    np.testing.assert_allclose(tf.lookup("cam", "cam"), np.eye(4))
    # a newer transform replaces the edge
    mats["head"] = random_tf(rng)
    tf.ingest({"transforms": [tf_msg("torso", "head", mats["head"], {"secs": 1, "nsecs": 0})]})
    np.testing.assert_allclose(tf.lookup("map", "cam"),
                               mats["odom"] @ mats["base"] @ mats["torso"] @ mats["head"] @ mats["cam"], atol=1e-9)
    pts = rng.uniform(-1, 1, (5, 3))
    np.testing.assert_allclose(transform_points(map_cam, pts), (map_cam[:3, :3] @ pts.T).T + map_cam[:3, 3])


def test_unconnected_frames_raise_with_the_roots_named():
    tf = TFBuffer()
    tf.ingest({"transforms": [tf_msg("map", "odom", np.eye(4), {"secs": 0, "nsecs": 0})]})
    with pytest.raises(TransformError, match="'ghost' reaches root 'ghost'.*known frames: map, odom"):
        tf.lookup("map", "ghost")
    assert tf.can_transform("odom", "map") and not tf.can_transform("map", "ghost")


def test_a_malformed_tf_message_is_skipped_with_a_warning(caplog):
    tf = TFBuffer()
    bad = tf_msg("map", "odom", np.eye(4), {"secs": 0, "nsecs": 0})
    bad["transform"]["rotation"] = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 2.0}
    with caplog.at_level(logging.WARNING, logger="genmos_clients.movo"):
        tf.ingest({"transforms": [bad]})
    assert "skipping a TFMessage (odom)" in caplog.text and "norm" in caplog.text
    assert not tf.can_transform("map", "odom") and tf.updates == 0


def test_the_kinect_optical_frame_becomes_an_x_forward_camera():
    sim = SimMovo()
    sim.base, sim.torso, sim.pan, sim.tilt = [0.5, -0.2, 0.7], 0.2, 0.4, -0.3
    tf = TFBuffer()
    tf.ingest(sim.static_tf())
    tf.ingest(sim.dynamic_tf())
    m = tf.lookup("map", "kinect2_rgb_optical_frame")
    np.testing.assert_allclose(m, sim.link("kinect2_rgb_optical_frame"), atol=1e-9)
    cam = optical_to_camera(matrix_to_pose(m))
    r = quat_to_matrix(cam.orientation)
    np.testing.assert_allclose(r[:, 0], m[:3, 2], atol=1e-9)   # camera x = optical z (forward)
    np.testing.assert_allclose(r[:, 1], -m[:3, 0], atol=1e-9)  # camera y = -optical x (left)
    np.testing.assert_allclose(r[:, 2], -m[:3, 1], atol=1e-9)  # camera z = -optical y (up)
    assert abs(r[2, 1]) < 1e-4  # MOVO's head has no roll: the camera's left axis stays level


def _tf_with_camera():
    sim = SimMovo()
    tf = TFBuffer()
    tf.ingest(sim.static_tf())
    tf.ingest(sim.dynamic_tf())
    return sim, tf


def test_detections_move_to_the_world_frame_with_their_labels():
    sim, tf = _tf_with_camera()
    sim.target = np.array([1.5, -0.3, 0.9])  # in front of the start camera
    msg = sim.detections()
    assert len(msg["detections"]) == 1
    (det,) = to_world(msg, tf, "map", {"7": "cat"})
    assert det.label == "cat" and det.score == pytest.approx(0.9)
    np.testing.assert_allclose(det.box.center.position, sim.target, atol=1e-9)
    assert det.box.size == (0.15, 0.15, 0.15)
    (unmapped,) = to_world(msg, tf, "map", {})
    assert unmapped.label == "7"
    assert to_world(msg, tf, "map", {"7": "cat"}, min_score=0.95) == ()


def test_a_detection_in_an_unknown_frame_is_dropped_with_a_warning(caplog):
    sim, tf = _tf_with_camera()
    sim.target = np.array([1.5, -0.3, 0.9])
    msg = sim.detections(ghost=True)
    assert len(msg["detections"]) == 2
    with caplog.at_level(logging.WARNING, logger="genmos_clients.movo"):
        dets = to_world(msg, tf, "map", {"7": "cat"})
    assert len(dets) == 1 and dets[0].label == "cat"
    assert "dropping detection 'cat' in frame 'ghost_camera_optical_frame': no transform to 'map'" in caplog.text


def test_hypothesis_layouts_noetic_and_later():
    noetic = {"results": [{"id": 3, "score": 0.4}, {"id": 7, "score": 0.8}]}
    later = {"results": [{"hypothesis": {"class_id": "cat", "score": 0.7}, "pose": {}}]}
    assert best_hypothesis(noetic) == ("7", 0.8)
    assert best_hypothesis(later) == ("cat", 0.7)
    assert best_hypothesis({"results": []}) is None
