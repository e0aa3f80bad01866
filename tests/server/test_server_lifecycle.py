"""Full lifecycle over a real loopback server: create, region, planner, plan/observe rounds."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from server_scene import SMALL_YAML, START, scene_cloud, snapshot

from genmos.client.errors import FailedPreconditionError, InvalidArgumentError, NotFoundError
from genmos.client.types import Box3D, Detection, Find, MoveViewpoint, Pose

SERVER_BACKENDS = ("inline", "processes", "ray")  # conftest: every test runs on each backend


def _by_center(belief) -> dict:
    return {tuple(np.round(c, 3)): float(p) for c, p in zip(belief.centers, belief.probs)}


def test_lifecycle_states_and_rounds(client):
    assert client.create_agent("r1", SMALL_YAML) == ["cup", "book"]
    with pytest.raises(FailedPreconditionError):
        client.get_object_beliefs("r1")  # no region yet
    up = client.update_search_region("r1", scene_cloud(), START)
    assert (up.state, up.created, up.num_points) == ("ready", True, 6000)
    assert client.get_robot_belief("r1").state == "ready"
    assert client.update_search_region("r1", scene_cloud(1)).created is False
    assert client.create_planner("r1", num_sims=20) == "pouct"
    assert client.get_robot_belief("r1").state == "planner_set"
    client.process_observation("r1", START)
    kinds = set()
    for _ in range(4):
        action = client.plan_action("r1")
        kinds.add(type(action))
        rb = client.get_robot_belief("r1")
        assert rb.state == "action_in_flight" and rb.action_in_flight == action.action_id
        assert action.stats["num_sims"] == 20
        if isinstance(action, MoveViewpoint):
            q = np.array(action.goal.orientation)
            assert abs(np.linalg.norm(q) - 1) < 1e-6
            assert 0 <= action.node_id < len(rb.graph_nodes)
            pose = action.goal
        else:
            assert isinstance(action, Find) and action.object_ids
            assert set(action.locations) <= set(action.object_ids)
            pose = rb.camera_pose
        res = client.process_observation("r1", pose, action_id=action.action_id)
        assert res.found == () and not res.done
        assert client.get_robot_belief("r1").state == "planner_set"
    assert MoveViewpoint in kinds  # nothing detected yet: the agent moves to look
    # the robot pose follows the observations (its quaternion renormalised by the agent: equal to rounding)
    got = client.get_robot_belief("r1").camera_pose
    assert got.position == pose.position
    assert np.allclose(got.orientation, pose.orientation, rtol=0, atol=1e-12)
    client.delete_agent("r1")
    with pytest.raises(NotFoundError):
        client.get_robot_belief("r1")


def test_beliefs_change_where_the_camera_looked(client, ready_agent):
    before = client.get_object_beliefs(ready_agent)
    pose = Pose((-1.2, 0.0, 1.0))  # looks along +x over the middle of the region
    res = client.process_observation(ready_agent, pose, return_fov_voxels=True)
    assert res.num_visible > 20 and res.fov_voxels.shape == (res.num_visible, 3)
    assert res.fov_edge_m == pytest.approx(0.2)
    # the FOV lies in front of the camera (+x), inside its range
    rel = res.fov_voxels - np.array(pose.position)
    assert np.all(rel[:, 0] > 0) and np.all(rel[:, 0] <= 2.0 + 0.2)  # depth along the view axis
    after = client.get_object_beliefs(ready_agent)
    for oid in ("cup", "book"):
        b0, b1 = _by_center(before[oid]), _by_center(after[oid])
        fov = [tuple(np.round(c, 3)) for c in res.fov_voxels]
        seen = [k for k in fov if k in b0]
        assert seen, "the camera saw belief voxels"
        assert all(b1.get(k, 0.0) < b0[k] for k in seen), "nothing detected: seen voxels lose belief"
        fov_set = set(fov)
        unseen = [k for k in b0 if k not in fov_set]
        assert all(b1[k] >= b0[k] for k in unseen), "unseen voxels gain (normalization)"
        assert sum(b1.values()) == pytest.approx(1.0, abs=1e-4)
    # a detection box raises the cup's belief there and leaves the book's unchanged by it
    box_center = (0.0, 0.0, 0.7)
    det = Detection("cup", 0.9, Box3D(Pose(box_center), (0.4, 0.4, 0.4)))
    res2 = client.process_observation(ready_agent, pose, [det])
    assert res2.num_labeled["cup"] > 0 and res2.num_labeled["book"] == 0
    top = client.get_object_beliefs(ready_agent, ["cup"], top_k=1)["cup"]
    assert np.all(np.abs(top.centers[0] - np.array(box_center)) <= 0.2 + 1e-6)
    assert top.probs[0] > 5 * max(after["cup"].probs)


def test_queries_top_k_threshold_level(client, ready_agent):
    b = client.get_object_beliefs(ready_agent, top_k=5)
    assert set(b) == {"cup", "book"}
    for v in b.values():
        assert v.centers.shape == (5, 3) and v.probs.shape == (5,)
        assert np.all(np.diff(v.probs) <= 0) and v.edge_m == pytest.approx(0.2)
    full = client.get_object_beliefs(ready_agent, ["book"])["book"]
    thr = float(np.median(full.probs))
    above = client.get_object_beliefs(ready_agent, ["book"], threshold=thr)["book"]
    assert len(above.probs) == int(np.sum(full.probs >= thr)) and np.all(above.probs >= thr)
    coarse = client.get_object_beliefs(ready_agent, ["book"], level=2)["book"]
    assert coarse.edge_m == pytest.approx(0.8) and coarse.probs.sum() == pytest.approx(1.0, abs=1e-4)
    rb = client.get_robot_belief(ready_agent)
    assert rb.graph_nodes.shape[1] == 3 and len(rb.graph_nodes) >= 2
    assert rb.graph_edges.shape[1] == 2 and rb.graph_edges.max() < len(rb.graph_nodes)


def test_found_objects_and_done(client, ready_agent):
    res = client.process_observation(ready_agent, START, objects_found=["cup"])
    assert res.found == ("cup",) and not res.done
    assert client.get_object_beliefs(ready_agent, ["cup"], top_k=1)["cup"].found
    action = client.plan_action(ready_agent)
    res = client.process_observation(ready_agent, START, objects_found=["book"], action_id=action.action_id)
    assert res.done and set(res.found) == {"cup", "book"}
    assert client.get_robot_belief(ready_agent).state == "done"
    with pytest.raises(FailedPreconditionError, match="already found"):
        client.plan_action(ready_agent)


def test_aborted_action_closes_it(client, ready_agent):
    action = client.plan_action(ready_agent)
    client.process_observation(ready_agent, START, action_id=action.action_id, status="aborted")
    assert client.get_robot_belief(ready_agent).action_in_flight == ""
    assert client.plan_action(ready_agent).action_id != action.action_id


def _drive(client, robot_id, poses, detections, out, errors):
    try:
        client.create_agent(robot_id, SMALL_YAML)
        client.update_search_region(robot_id, scene_cloud(), START)
        client.create_planner(robot_id, num_sims=10)
        client.process_observation(robot_id, START)
        for pose in poses:
            action = client.plan_action(robot_id)
            client.process_observation(robot_id, pose, detections, action_id=action.action_id)
            client.get_object_beliefs(robot_id, top_k=50)
        out[robot_id] = snapshot(client, robot_id)[0]
    except Exception as e:  # noqa: BLE001 - reported by the test
        errors.append(e)


def test_two_robots_concurrently_independent(client):
    poses_a = [Pose((-1.2, 0.0, 1.0)), Pose((-1.2, 0.8, 1.0))]
    poses_b = [Pose((0.0, -1.2, 1.0), (0, 0, 0.7071068, 0.7071068)), Pose((1.2, -1.2, 1.0), (0, 0, 1, 0))]
    det_a = [Detection("cup", 0.9, Box3D(Pose((0.0, 0.0, 0.7)), (0.4, 0.4, 0.4)))]
    ref, errors = {}, []
    _drive(client, "a", poses_a, det_a, ref, errors)  # each alone first
    _drive(client, "b", poses_b, [], ref, errors)
    client.delete_agent("a")
    client.delete_agent("b")
    out = {}
    threads = [
        threading.Thread(target=_drive, args=(client, "a", poses_a, det_a, out, errors)),
        threading.Thread(target=_drive, args=(client, "b", poses_b, [], out, errors)),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors, errors
    assert set(out) == {"a", "b"}
    for rid in ("a", "b"):  # each robot's beliefs are bitwise those it had alone
        for oid in ("cup", "book"):
            assert np.array_equal(out[rid][oid][0], ref[rid][oid][0])
            assert np.array_equal(out[rid][oid][1], ref[rid][oid][1])
    assert not np.array_equal(out["a"]["cup"][1][:50], out["b"]["cup"][1][:50])


def test_plan_abandoned_by_its_client_is_not_left_in_flight(client, ready_agent):
    from genmos.client.errors import DeadlineExceededError, RetryableError

    client.create_planner(ready_agent, planning_time=2.0, num_sims=0)
    with pytest.raises(DeadlineExceededError) as exc:
        client.plan_action(ready_agent, timeout=0.3)
    assert isinstance(exc.value, RetryableError)
    client.create_planner(ready_agent, num_sims=10)  # waits for the cancelled plan; nothing in flight
    assert client.get_robot_belief(ready_agent).action_in_flight == ""
    assert client.plan_action(ready_agent).action_id


def test_region_center_override(client):
    from server_scene import scene_cloud as cloud_of

    client.create_agent("moved", SMALL_YAML)
    shift = np.array([5.0, 5.0, 0.0], dtype=np.float32)
    up = client.update_search_region("moved", cloud_of() + shift, Pose((3.8, 3.8, 1.0)), region_center=(5, 5, 0.8))
    assert up.created
    nodes = client.get_robot_belief("moved").graph_nodes
    assert np.all(np.abs(nodes - np.array([5, 5, 0.8])) <= np.array([1.6, 1.6, 0.8]) + 1e-4)
    centers = client.get_object_beliefs("moved", top_k=20)["cup"].centers
    assert np.all(np.abs(centers - np.array([5, 5, 0.8])) <= np.array([1.6, 1.6, 0.8]))
    with pytest.raises(InvalidArgumentError, match="first"):
        client.update_search_region("moved", cloud_of(), region_center=(0, 0, 0))


def test_concurrent_writers_and_readers_on_one_agent(client, ready_agent):
    poses = [Pose((-1.2, y, 1.0)) for y in (-1.0, -0.5, 0.0, 0.5, 1.0)]
    errors = []

    def write():
        try:
            for p in poses:
                client.process_observation(ready_agent, p)
        except Exception as e:  # noqa: BLE001
            errors.append(e)

    def read():
        try:
            for _ in range(10):
                b = client.get_object_beliefs(ready_agent)
                for v in b.values():  # never a half-written belief
                    assert abs(float(v.probs.sum()) - 1.0) < 1e-3
        except Exception as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=f) for f in (write, write, read, read)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors, errors
    # Belief updates commute: the result equals the same ten observations applied in turn.
    client.create_agent("seq", SMALL_YAML)
    client.update_search_region("seq", scene_cloud(), START)
    client.create_planner("seq")
    client.process_observation("seq", START)
    for p in poses + poses:
        client.process_observation("seq", p)
    concurrent, sequential = client.get_object_beliefs(ready_agent), client.get_object_beliefs("seq")
    for oid, b in sequential.items():
        got = _by_center(concurrent[oid])
        want = _by_center(b)
        assert got.keys() == want.keys()
        assert np.allclose([got[k] for k in want], list(want.values()), rtol=1e-9, atol=1e-15)
