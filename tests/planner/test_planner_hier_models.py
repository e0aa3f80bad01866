"""The hierarchical planner's global model and agent against hand-computed values: a Move's reward,
a place's local region (the side x side square centred on it), Greedy's stay within 10% of the
best place, POUCT's exact simulation count and its report before planning, the place graph's path
lengths against a reference Dijkstra and its edges against the documented rule, the agent's
cameras from the detector config, an update that sees nothing, top_k beyond the nonzero columns,
a ProcessObservation's camera warnings, and local search continuing after a plain local update."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hier_scene import START, floor_dijkstra, hier_config, hier_data, wall_cloud
from scipy.spatial.transform import Rotation
from test_planner_hier_contracts import _agent
from test_planner_topo_contracts import _edges_ref

from genmos.config import AgentConfig, MotionConfig, RewardConfig
from genmos.octree.camera import FrustumCamera
from genmos.planner import diagnostics as D
from genmos.planner.global_pomdp import (
    GAction,
    GlobalGreedy,
    GlobalPOUCT,
    GlobalProblem,
    GReward,
    GState,
)
from genmos.planner.hierarchical import HierarchicalAgent, PlannedStay
from genmos.planner.topo_graph import _pairwise_paths, sample_topo_graph


def _problem(cells, edges, side=5, S=12):
    cells = np.asarray(cells)
    dist = np.sqrt(((cells[:, None] - cells[None]) ** 2).sum(-1)) * 0.3
    return GlobalProblem(S, cells, np.asarray(edges), dist, side, 0.9, RewardConfig(), MotionConfig(), 5.0, 1)


def test_a_move_costs_its_step_and_its_driving_time():
    p = _problem([(2, 2), (2, 8)], [(0, 1)])
    r, m = RewardConfig(), MotionConfig()
    s = GState(0, 0, (5,))
    want = -(r.step_cost + r.cost_per_s * (6 * 0.3) / m.linear_speed)
    assert GReward(p).sample(s, GAction("move", 1), GState(1, 0, (5,))) == pytest.approx(want)


@pytest.mark.parametrize("side", [3, 4, 5])
def test_a_places_region_is_the_square_of_side_cells_around_it(side):
    S = 12
    p = _problem([(5, 6), (0, 1)], [(0, 1)], side=side, S=S)
    for n, (i, j) in enumerate([(5, 6), (0, 1)]):
        lo_i, lo_j = i - side // 2, j - side // 2
        want = np.zeros((S, S), dtype=np.uint8)
        for a, b in itertools.product(range(S), range(S)):
            want[a, b] = lo_i <= a < lo_i + side and lo_j <= b < lo_j + side
        assert bytes(p.region[n]) == want.tobytes(), (side, n)


def test_greedy_stays_when_its_place_holds_90_percent_of_the_best():
    h = hier_config().hierarchical
    p = _problem([(2, 2), (2, 8)], [(0, 1)])
    for here, there, want in [(0.46, 0.5, "stay"), (0.44, 0.5, "move")]:
        q = np.zeros((12, 12))
        q[2, 2], q[2, 8] = here, there
        act = GlobalGreedy(h, 0.95, np.random.default_rng(0)).plan(p, [q], node=0, found=0, detected=0)
        assert act.kind == want and (want == "stay" or act.node == 1)


def test_global_pouct_runs_exactly_num_sims_and_reports_nothing_before():
    h = hier_config(num_sims=100).hierarchical
    pl = GlobalPOUCT(h, 0.95, np.random.default_rng(0))
    assert pl.last_stats == {"num_sims": 0, "planning_time_s": 0.0, "max_depth": 0, "stopped_early": False}
    p = _problem([(2, 2), (2, 8)], [(0, 1)])
    pl.plan(p, [np.full((12, 12), 1 / 144)], node=0, found=0, detected=0)
    assert pl.last_stats["num_sims"] == 100 and pl.last_stats["stopped_early"] is False


@pytest.mark.parametrize("M", [2, 3, 5])
def test_place_path_lengths_equal_a_reference_dijkstra(M):
    rng = np.random.default_rng(M)
    free = rng.random((10, 10)) > 0.2
    cells = np.argwhere(free)[rng.choice(int(free.sum()), size=M, replace=False)]
    d = _pairwise_paths(free, cells, 0.3)
    for a in range(M):
        ref = floor_dijkstra(free, tuple(cells[a]), 0.3)
        assert d[a, a] == 0.0
        for b in range(M):
            if a != b:
                assert d[a, b] == pytest.approx(ref[tuple(cells[b])]) if np.isfinite(ref[tuple(cells[b])]) \
                    else d[a, b] == np.inf


def test_the_sampled_graphs_edges_follow_the_rule_on_its_path_lengths():
    free = np.ones((16, 16), dtype=bool)
    free[8, 2:14] = False
    probs = [np.random.default_rng(0).random((16, 16))]
    g = sample_topo_graph(free, probs, np.array([1, 1]), 0.3, 9, 0.9, 2, 3, 3, np.random.default_rng(1))
    assert g.num_nodes >= 5
    assert {tuple(e) for e in g.edges.tolist()} == _edges_ref(g.dist, 2, 3)


def test_the_agents_cameras_are_the_detectors():
    data = hier_data()
    data["detectors"]["a"] = {"far": 1.6, "near": 0.35, "fov_deg": 70.0, "aspect": 1.25, "true_positive": 0.9}
    ag = HierarchicalAgent(AgentConfig.model_validate(data), wall_cloud(), START)
    assert ag.cameras["a"] == FrustumCamera(fov_deg=70.0, aspect=1.25, near=0.35, far=1.6)


def test_an_update_that_sees_nothing_reports_no_voxels():
    ag = _agent()
    away = [-4.0, -0.5, 0.9, *Rotation.from_euler("z", 180, degrees=True).as_quat()]  # outside, facing away
    s = ag.update(away, [])
    assert s.num_visible == 0 and s.visible_world.shape == (0, 3) and s.num_labeled == {"a": 0, "b": 0}


def test_top_k_beyond_the_nonzero_columns_returns_only_those():
    ag = _agent()
    p = ag.beliefs["a"].p
    got = ag.object_beliefs(["a"], top_k=p.size)["a"]
    assert len(got.probs) == int((p > 0).sum()) and (got.probs > 0).all()


def test_observation_warnings_check_the_camera_pose():
    ag = _agent()
    rolled = [*START[:3], *Rotation.from_euler("ZYX", [0.0, 0.0, 90.0], degrees=True).as_quat()]
    codes = [D.code_of(w) for w in D.observation_warnings(ag, rolled, [], ["a", "b"])]
    assert codes == ["camera_rolled"]
    assert D.observation_warnings(ag, START, [], ["a", "b"]) == []


def test_local_search_goes_on_after_a_local_update_and_reports_the_local_view():
    ag = _agent()
    for _ in range(10):
        planned = ag.plan()
        if isinstance(planned, PlannedStay):
            break
        ag.update(planned.camera_pose7, [], action=planned)
    assert isinstance(planned, PlannedStay)
    ag.update_region(wall_cloud())
    loc = ag.local
    s = ag.update(ag.camera_pose7, [], action=planned)
    vis, _ = loc.cameras["a"].visible_keys(loc.region, loc.occupancy, ag.camera_pose7)
    assert s.num_visible == len(vis)  # the local agent's view (its resolution), not the coarse grid's
    nxt = ag.plan()
    assert ag.phase == "local" and nxt.stats["phase"] == "local"
    assert not isinstance(nxt, PlannedStay)

