"""Small scenes and a simulated search loop for the planner tests (octree camera as the detector)."""

from __future__ import annotations

import numpy as np

from genmos.bench.planner import TWO_TABLES_BOXES, box_cloud, two_tables_config, two_tables_start
from genmos.config import load_agent_config
from genmos.octree.observation import Detection
from genmos.planner.agent import PlannedFind, SearchAgent

__all__ = ["TWO_TABLES_BOXES", "box_cloud", "make_agent", "run_search", "true_detections", "two_tables_config", "two_tables_start"]


def make_agent(cfg: dict, boxes=TWO_TABLES_BOXES, pose=None) -> SearchAgent:
    return SearchAgent(load_agent_config(cfg), box_cloud(boxes), two_tables_start() if pose is None else pose)


def _visible(agent: SearchAgent, oid: str, position, pose7) -> bool:
    keys, inside = agent.region.world_to_grid(np.asarray(position, float)[None])
    if not inside[0]:
        return False
    vis, _ = agent.cameras[oid].visible_keys(agent.region, agent.occupancy, pose7, occlusion=agent.occlusion[oid])
    return bool((vis == keys[0]).all(axis=1).any())


def true_detections(agent: SearchAgent, truth: dict, pose7, size: float = 0.1) -> list[Detection]:
    """Boxes of the unfound targets whose cell the octree camera sees from ``pose7`` (perfect detector)."""
    return [
        Detection(oid, box_center=tuple(p), box_size=(size, size, size))
        for oid, p in truth.items()
        if oid not in agent.found and _visible(agent, oid, p, pose7)
    ]


def run_search(agent: SearchAgent, truth: dict, max_steps: int = 30) -> tuple[list[str], list]:
    """Plan/execute/observe until every target is found or ``max_steps``; returns (found, actions)."""
    pose = agent.camera_pose7
    agent.update(pose, true_detections(agent, truth, pose))
    actions = []
    for _ in range(max_steps):
        if agent.done:
            break
        a = agent.plan()
        actions.append(a)
        confirmed = []
        if isinstance(a, PlannedFind):
            confirmed = [o for o in a.object_ids if o in truth and _visible(agent, o, truth[o], pose)]
        else:
            pose = a.camera_pose7
        agent.update(pose, true_detections(agent, truth, pose), objects_found=confirmed, action=a)
    return agent.found, actions
