"""What the planner may count on seeing, checked against second computations in the test:

- cells a detection proved visible from a node (though the occupancy hides them) are seen again by
  the next look from that node: a miss there lowers them by beta, as the planning model assumes;
- the root never offers a Move to the view the camera is already at.
"""

from __future__ import annotations

import numpy as np
import pytest
from planner_helpers import make_agent, two_tables_config
from test_planner_tiny_pomdp import NEAR_NODE0, _plan, _Planning, _problem

from genmos.config import PlannerConfig
from genmos.octree.observation import Detection
from genmos.planner.pomdp import MosPolicyModel

S = 32


def _hidden_frustum_cell(agent, oid):
    """A frustum cell of the current pose that the occupancy hides, and a cell of the belief out of the frustum."""
    vis, occ = agent.cameras[oid].visible_keys(agent.region, agent.occupancy, agent.camera_pose7,
                                               occlusion=agent.occlusion[oid])
    assert occ.shape[0] > 0, "scene: some frustum cell must be hidden behind the tables or the board"
    frustum = np.zeros((S, S, S), dtype=bool)
    frustum[tuple(vis.T)] = frustum[tuple(occ.T)] = True
    outside = tuple(int(x) for x in np.argwhere(~frustum & (agent.beliefs[oid].prob_grid(0) > 0))[0])
    return tuple(int(x) for x in occ[len(occ) // 2]), outside


def test_cells_a_detection_proved_visible_are_seen_again_from_the_same_node():
    agent = make_agent(two_tables_config("uniform"))
    agent.set_planner(PlannerConfig(num_sims=16))
    agent.prepare_planning()  # the robot stands at graph node 0
    oid = agent.object_ids[0]
    hidden, outside = _hidden_frustum_cell(agent, oid)
    center = agent.region.grid_to_world(np.array([hidden]))[0]
    det = Detection(oid, box_center=tuple(center), box_size=(0.05, 0.05, 0.05))  # inside that cell only
    pose = agent.camera_pose7
    agent.update(pose, [det])
    b = agent.beliefs[oid]
    r_before = b.prob(np.array([hidden]))[0] / b.prob(np.array([outside]))[0]
    alpha, beta = agent.likelihoods[oid]
    assert r_before == pytest.approx(alpha, rel=1e-9)  # labeled although the occupancy hides it
    agent.update(pose, [])  # the same view, nothing detected
    r_after = b.prob(np.array([hidden]))[0] / b.prob(np.array([outside]))[0]
    assert r_after == pytest.approx(alpha * beta, rel=1e-9)  # seen: the miss counts


def test_the_root_offers_no_move_to_the_view_the_camera_is_at():
    p = _problem([NEAR_NODE0], [])
    policy = MosPolicyModel(p, "sequence")
    agent = _Planning(p, [NEAR_NODE0])
    assert "move-0" in {a.name for a in policy.get_all_actions(history=())}
    # target certainly seen only from node 0, where the camera already looks: the model would look
    # again (test_planner_tiny_pomdp); from the very same pose the robot must do something else
    action, values, _ = _plan(agent, num_sims=400, seed=3, exploration_const=20.0)
    assert action.name == "move-0"
    p.root_still = frozenset({0})
    names = {a.name for a in policy.get_all_actions(history=())}
    assert "move-0" not in names and "move-1" in names
    action, values, _ = _plan(agent, num_sims=400, seed=3, exploration_const=20.0)
    assert action.name != "move-0" and "move-0" not in values
    # deeper in the tree the model keeps its looks (its observations are independent draws)
    first = p.move_action(1)
    deeper = {a.name for a in policy.get_all_actions(history=((first, p.observation(0)),))}
    assert {"move-1", "move-0"} <= deeper


def test_the_agent_marks_exactly_the_looks_within_one_degree_of_its_own_view():
    agent = make_agent(two_tables_config("occupancy"))
    agent.set_planner(PlannerConfig(num_sims=32))
    planned = agent.plan()
    p = agent.problem
    here = agent.robot_view.matrix()
    want = set()
    for k, v in enumerate(p.views[agent.robot_node]):
        c = (np.trace(here.T @ v.matrix()) - 1.0) / 2.0
        if np.degrees(np.arccos(min(1.0, max(-1.0, c)))) < 1.0:
            want.add(k)
    assert p.root_still == frozenset(want)
    if hasattr(planned, "node_id") and planned.node_id == agent.robot_node:
        assert planned.action.look not in p.root_still
