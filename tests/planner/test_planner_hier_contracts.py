"""Contracts of the hierarchical planner's parts that its scenario tests leave open: the 2D
belief's box helpers and the ground-truth prior, the global POMDP's models and the Greedy
planner's unreachable-best branch, the agent's report surface (``object_beliefs``,
``robot_state``, ``mark_unreachable``, stats, messages). Each against a hand-computed value or a
brute-force loop in the test."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hier_scene import START, hier_config, hier_data, wall_cloud

from genmos.config import AgentConfig, MotionConfig, PlannerConfig, RewardConfig
from genmos.errors import InvalidInputError, UnknownObjectError
from genmos.octree.observation import Detection
from genmos.planner.agent import PlannedFind, PlannedMove
from genmos.planner.global2d import Belief2D, GlobalLevel
from genmos.planner.global_pomdp import (
    GFIND,
    STAY,
    GAction,
    GBelief,
    GlobalGreedy,
    GlobalPOUCT,
    GlobalProblem,
    GObservationModel,
    GReward,
    GState,
    GTransition,
)
from genmos.planner.hierarchical import HierarchicalAgent, PlannedStay

STATS_KEYS = {"num_sims", "planning_time_s", "max_depth", "stopped_early"}


def _column_center(level, i, j, z):
    """World center of column (i, j) at height z, by hand: the grid is axis-aligned, S cells of res
    centred on the region's center."""
    S, res, c = level.region.octree_size, level.res, level.region.center
    return np.array([c[0] + (i + 0.5 - S / 2) * res, c[1] + (j + 0.5 - S / 2) * res, z])


# --- the 2D belief's box helpers ----------------------------------------------------------------------
def test_scale_box_and_mass_in_equal_loops_over_the_columns():
    rng = np.random.default_rng(0)
    level = GlobalLevel(hier_config(), wall_cloud())
    S = level.region.octree_size
    b = level.beliefs["a"]
    b.p = Belief2D(rng.random((S, S)), level.column_mask).p
    before = b.p.copy()
    lo = np.argwhere(level.column_mask).min(axis=0) + [1, 3]  # a box inside the search space's columns
    hi = lo + [4, 6]
    ref = sum(before[i, j] for i in range(lo[0], hi[0]) for j in range(lo[1], hi[1]))
    assert ref > 0 and (before[lo[0]:hi[0], lo[1]:hi[1]] > 0).all()
    assert np.isclose(level.mass_in("a", lo, hi), ref, rtol=1e-12)
    b.scale_box(lo, hi, 0.25)
    want = before.copy()
    for i, j in itertools.product(range(S), range(S)):
        if lo[0] <= i < hi[0] and lo[1] <= j < hi[1]:
            want[i, j] *= 0.25
    assert np.allclose(b.p, want / want.sum(), rtol=1e-12)
    assert np.isclose(b.p.sum(), 1.0)


def test_footprint_slices_cover_the_columns_the_square_overlaps():
    """lo / hi: the columns whose cells overlap the open square of ``side`` around the point, clipped to
    the grid; a square edge on a column boundary does not take the next column."""
    level = GlobalLevel(hier_config(), wall_cloud())
    S, res = level.region.octree_size, level.res
    origin = level.region.center[:2] - S / 2 * res

    def ref(point, side):
        g = (point[:2] - origin) / res
        half = side / 2 / res
        out = []
        for d in range(2):
            cols = [i for i in range(S) if i < g[d] + half - 1e-6 and i + 1 > g[d] - half + 1e-6]
            out.append((cols[0], cols[-1] + 1) if cols else (0, 0))
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    cases = [
        (_column_center(level, 5, 4, 0.5), 3 * res),  # edges exactly on column boundaries
        (_column_center(level, 5, 4, 0.5) + [0.5 * res, 0.5 * res, 0], 2 * res),  # center on a corner
        (_column_center(level, 5, 4, 0.5) + [0.1 * res, -0.2 * res, 0], 1.3 * res),
        (_column_center(level, S - 1, S - 1, 0.5), 5 * res),  # clipped at the upper edges
        (_column_center(level, 0, 1, 0.5), 5 * res),  # clipped at the lower edges
    ]
    for point, side in cases:
        lo, hi = level.footprint_slices(point, side)
        rlo, rhi = ref(point, side)
        assert lo.tolist() == rlo.tolist() and hi.tolist() == rhi.tolist(), (point, side)


def test_a_groundtruth_prior_puts_the_2d_mass_on_its_column():
    data = hier_data()
    pos = {"a": [1.05, 0.5, 0.3], "b": [-2.9, -1.45, 1.1]}
    data["objects"] = [{"id": k, "size": 0.1, "prior": {"type": "groundtruth", "position": v}} for k, v in pos.items()]
    level = GlobalLevel(AgentConfig.model_validate(data), wall_cloud())
    S, res = level.region.octree_size, level.res
    origin = level.region.center[:2] - S / 2 * res
    for oid, xyz in pos.items():
        i, j = np.floor((np.array(xyz[:2]) - origin) / res).astype(int)
        want = np.zeros((S, S))
        want[i, j] = 1.0
        assert np.array_equal(level.beliefs[oid].p, want)


# --- the global POMDP's models -------------------------------------------------------------------------
def _problem(num_objects=1, unreachable=frozenset(), cells=((1, 1), (1, 6)), edges=((0, 1),), dist=None,
             p_stay=0.9):
    cells = np.asarray(cells)
    if dist is None:
        dist = np.sqrt(((cells[:, None] - cells[None]) ** 2).sum(-1)) * 0.3
    return GlobalProblem(8, cells, np.asarray(edges), dist, 3, p_stay, RewardConfig(), MotionConfig(), 5.0,
                         num_objects, set(unreachable))


def test_with_every_target_found_the_models_stop():
    """All found: no transition, reward 0, no detection, whatever the action."""
    p = _problem(num_objects=2)
    s = GState(0, 0b11, (9, 14))
    for a in (STAY, GFIND, GAction("move", 1)):
        assert GTransition(p).sample(s, a) is s
        assert GReward(p).sample(s, a, s) == 0.0
        assert GObservationModel(p).sample(s, a).detected == 0
    one = GState(0, 0b01, (9, 14))  # not all found: a stay has its cost
    r = RewardConfig()
    assert GReward(p).sample(one, STAY, one) == pytest.approx(-(r.step_cost + r.cost_per_s * 5.0))


def test_a_stay_detects_only_targets_in_the_places_region():
    p = _problem(num_objects=2, p_stay=1.0)
    # place 0 at (1, 1), side 3: columns i, j in 0..2; flat column = i * 8 + j
    inside, outside = 1 * 8 + 2, 5 * 8 + 5
    obs = GObservationModel(p)
    assert {obs.sample(GState(0, 0, (outside, outside)), STAY).detected for _ in range(20)} == {0}
    assert {obs.sample(GState(0, 0, (outside, inside)), STAY).detected for _ in range(20)} == {0b10}
    assert {obs.sample(GState(0, 0b10, (inside, inside)), STAY).detected for _ in range(20)} == {0b01}
    assert obs.sample(GState(0, 0, (inside, inside)), GAction("move", 1)).detected == 0


def test_gbelief_draws_found_targets_at_column_0_and_the_others_from_their_belief():
    q = np.zeros((4, 4))
    q[1, 2], q[3, 0] = 3.0, 1.0  # unnormalised: GBelief normalises
    b = GBelief([None, q], node=2, found=0b01, rng=np.random.default_rng(0), batch=50)
    states = [b.random() for _ in range(400)]  # several refills of the batch
    assert all(s.node == 2 and s.found == 0b01 and s.objs[0] == 0 for s in states)
    cols = np.array([s.objs[1] for s in states])
    assert set(cols.tolist()) == {1 * 4 + 2, 3 * 4 + 0}
    assert abs(np.mean(cols == 6) - 0.75) < 0.08  # binomial(400, 0.75): sd 0.022
    assert all(isinstance(x, int) for s in states[:5] for x in s.objs)


def test_planners_report_the_3d_planners_stats_keys_before_and_after_planning():
    h = hier_config().hierarchical
    p = _problem()
    probs = [np.full((8, 8), 1.0 / 64)]
    for cls in (GlobalGreedy, GlobalPOUCT):
        pl = cls(h, 0.95, np.random.default_rng(0))
        assert set(pl.last_stats) == STATS_KEYS
        pl.plan(p, probs, node=0, found=0, detected=0)
        assert set(pl.last_stats) == STATS_KEYS


def test_greedy_with_the_best_place_cut_off_moves_to_the_best_reachable_neighbour():
    """Place 2 holds the most belief but its only way in, place 1, is unreachable: the move goes to the
    neighbour with the most belief among the usable ones; with no usable neighbour, a stay."""
    cells = ((1, 1), (1, 4), (6, 6), (4, 1))
    h = hier_config().hierarchical
    q = np.zeros((8, 8))
    q[6, 6], q[4, 1], q[1, 5] = 0.6, 0.3, 0.1  # place 2's region, place 3's, place 1's
    p = _problem(cells=cells, edges=((0, 1), (0, 3), (1, 2)), unreachable={1})
    act = GlobalGreedy(h, 0.95, np.random.default_rng(0)).plan(p, [q], node=0, found=0, detected=0)
    assert act.kind == "move" and act.node == 3
    alone = _problem(cells=cells, edges=((0, 1), (1, 2)), unreachable={1})
    assert GlobalGreedy(h, 0.95, np.random.default_rng(0)).plan(alone, [q], node=0, found=0, detected=0) is STAY


# --- the agent's report surface --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def agent():
    ag = HierarchicalAgent(hier_config(), wall_cloud(), START)
    rng = np.random.default_rng(4)
    mask = ag.level.column_mask
    ag.beliefs["a"].p = Belief2D(rng.random(mask.shape), mask).p
    ag.beliefs["a"].p[3, 4] = ag.beliefs["a"].p[3, 5]  # a tie
    ag.beliefs["a"].p /= ag.beliefs["a"].p.sum()
    return ag


def test_object_beliefs_top_k_threshold_and_level_against_a_dense_ranking(agent):
    p = agent.beliefs["a"].p
    S = p.shape[0]
    z = float(agent.region.center[2])
    # top_k: the k largest, ties in flat order
    order = sorted(range(S * S), key=lambda f: (-p.ravel()[f], f))
    for k in (0, 1, 7):
        got = agent.object_beliefs(["a"], top_k=k)["a"]
        want = [f for f in order[:k] if p.ravel()[f] > 0]
        assert np.array_equal(got.probs, p.ravel()[want])
        ref = np.array([_column_center(agent.level, f // S, f % S, z) for f in want]).reshape(-1, 3)
        assert np.allclose(got.centers_world, ref) and got.edge_m == pytest.approx(agent.level.res)
    thr = float(np.quantile(p[p > 0], 0.9))
    got = agent.object_beliefs(["a"], threshold=thr)["a"]
    want = [f for f in range(S * S) if p.ravel()[f] >= thr and p.ravel()[f] > 0]
    assert np.array_equal(got.probs, p.ravel()[want])
    # level 1: 2 x 2 blocks of columns, centred on the block
    got = agent.object_beliefs(["a"], level=1)["a"]
    blocks = {(i, j): p[2 * i:2 * i + 2, 2 * j:2 * j + 2].sum() for i in range(S // 2) for j in range(S // 2)}
    nz = [(ij, v) for ij, v in sorted(blocks.items()) if v > 0]
    assert np.allclose(got.probs, [v for _, v in nz])
    ref = np.array([_column_center(agent.level, 2 * i + 0.5, 2 * j + 0.5, z) for (i, j), _ in nz])
    assert np.allclose(got.centers_world, ref) and got.edge_m == pytest.approx(2 * agent.level.res)
    assert set(agent.object_beliefs()) == {"a", "b"}
    empty = agent.object_beliefs(["a"], top_k=0)["a"]
    assert empty.centers_world.shape == (0, 3) and empty.probs.shape == (0,)


def test_object_beliefs_top_k_breaks_ties_in_flat_order():
    ag = HierarchicalAgent(hier_config(), wall_cloud(), START)
    mask = ag.level.column_mask
    vals = np.random.default_rng(1).integers(1, 4, size=mask.shape).astype(float)  # three values: many ties
    ag.beliefs["a"].p = Belief2D(vals, mask).p
    p = ag.beliefs["a"].p.ravel()
    order = sorted(np.flatnonzero(p), key=lambda f: (-p[f], f))
    S = mask.shape[0]
    for k in (5, 40, 200):
        got = ag.object_beliefs(["a"], top_k=k)["a"]
        ref = np.array([_column_center(ag.level, f // S, f % S, float(ag.region.center[2])) for f in order[:k]])
        assert np.allclose(got.centers_world, ref), k


@pytest.mark.parametrize("kwargs, error, words", [
    ({"object_ids": ["zzz"]}, UnknownObjectError, ["'zzz'", "'a'"]),
    ({"top_k": -1}, InvalidInputError, ["top_k", "-1"]),
    ({"top_k": 1.5}, InvalidInputError, ["top_k", "1.5"]),
    ({"threshold": 1.5}, InvalidInputError, ["threshold", "1.5"]),
    ({"threshold": float("nan")}, InvalidInputError, ["threshold", "nan"]),
    ({"level": -1}, InvalidInputError, ["level", "-1"]),
    ({"level": 99}, InvalidInputError, ["level", "99"]),
])
def test_object_beliefs_refuses_bad_arguments_naming_them(agent, kwargs, error, words):
    before = {oid: b.p.copy() for oid, b in agent.beliefs.items()}
    with pytest.raises(error) as e:
        agent.object_beliefs(**kwargs)
    assert all(w in str(e.value) for w in words), str(e.value)
    assert all(np.array_equal(before[o], agent.beliefs[o].p) for o in before)


def test_robot_state_reports_the_pose_found_and_the_places_at_camera_height(agent):
    st = agent.robot_state()
    g = agent.topo
    assert np.allclose(st.camera_pose7, START) and st.found == []
    ref = np.array([_column_center(agent.level, i, j, 0.9) for i, j in g.cells])
    assert np.allclose(st.graph_nodes_world, ref)
    assert np.array_equal(st.graph_edges, g.edges)
    st.graph_nodes_world[:] = 0.0  # a copy: the agent's graph is unchanged
    st.camera_pose7[:] = 0.0
    assert np.allclose(agent.robot_state().graph_nodes_world, ref)
    assert np.allclose(agent.robot_state().camera_pose7, START)


def _agent(planner="greedy", **h):
    ag = HierarchicalAgent(hier_config(planner=planner, **h), wall_cloud(), START)
    ag.set_planner(PlannerConfig(num_sims=40))
    return ag


def test_mark_unreachable_takes_other_global_places_only():
    ag = _agent()
    n = ag.topo.num_nodes
    assert n >= 3
    move = lambda k: PlannedMove(k, START, 1.0, {}, GAction("move", k))
    assert ag.robot_node == 0
    assert not ag.mark_unreachable(move(0))  # the robot's own place
    assert not ag.mark_unreachable(move(n)) and not ag.mark_unreachable(move(-1))
    assert not ag.mark_unreachable(PlannedMove(1, START, 1.0, {}, None))  # not a global move
    assert not ag.mark_unreachable(PlannedFind(["a"], {}, {}, GFIND))
    assert ag.unreachable_nodes == []
    assert ag.mark_unreachable(move(2)) and ag.unreachable_nodes == [2]
    ag._node = 1  # the robot at place 1 (as after a move there): place 0 is another place
    assert ag.mark_unreachable(move(0)) and ag.unreachable_nodes == [0, 2]


def test_stats_say_the_phase_and_a_detection_find_ran_no_simulation():
    ag = _agent()
    first = ag.plan()
    assert isinstance(first, (PlannedMove, PlannedStay))
    assert first.stats["phase"] == "global" and STATS_KEYS <= set(first.stats)
    ag = _agent()
    target = np.array([-1.2, -0.5, 0.5])
    ag.update(START, [Detection("a", 1.0, target, np.array([0, 0, 0, 1.0]), np.array([0.1, 0.1, 0.1]))])
    find = ag.plan()
    assert isinstance(find, PlannedFind)
    assert find.stats == {"num_sims": 0, "planning_time_s": 0.0, "max_depth": 0, "stopped_early": False,
                          "phase": "global"}


def test_after_one_target_is_found_a_detection_of_the_other_is_declared():
    ag = _agent()
    target_a, target_b = np.array([-1.2, -0.5, 0.5]), np.array([-1.2, -0.3, 0.6])
    q = np.array([0, 0, 0, 1.0])
    box = np.array([0.1, 0.1, 0.1])
    ag.update(START, [Detection("a", 1.0, target_a, q, box)])
    planned = ag.plan()
    assert planned.object_ids == ["a"]
    ag.update(START, [], objects_found=["a"], action=planned)
    assert ag.found == ["a"]
    ag.update(START, [Detection("b", 1.0, target_b, q, box)])
    planned = ag.plan()
    assert isinstance(planned, PlannedFind) and planned.object_ids == ["b"]
    assert np.allclose(planned.locations_world["b"], target_b)


def test_update_refuses_an_action_that_is_not_planned_naming_its_type():
    ag = _agent()
    with pytest.raises(InvalidInputError, match="action must be a planned action, got str"):
        ag.update(START, [], action="move")


def test_the_local_agent_keeps_the_reach_box_within_its_footprint_and_spreads_a_massless_target_uniformly():
    """A stay builds the local agent: its reach box is the configured one cut to the local square's
    footprint (x, y; z kept), a target with no 2D mass in the square gets a uniform local prior, and
    the update's summary reports 0 labeled cells for a target the local agent does not search."""
    data = hier_data(planner="greedy")
    data["view_graph"] = {"reach_min": [-2.9, -1.4, 0.4], "reach_max": [-0.2, 1.4, 1.1]}
    data["objects"][1]["prior"] = {"type": "groundtruth", "position": [2.5, 1.2, 0.3]}  # far from START
    data["objects"].append({"id": "c", "size": 0.1, "prior": {"type": "groundtruth", "position": [-1.8, -0.4, 0.3]}})
    data["detectors"]["c"] = {"far": 1.6, "true_positive": 0.9}  # c's column at the robot's place: a stay there
    ag = HierarchicalAgent(AgentConfig.model_validate(data), wall_cloud(), START)
    ag.set_planner(PlannerConfig(num_sims=40))
    target = np.array([-1.2, -0.5, 0.5])
    ag.update(START, [Detection("a", 1.0, target, np.array([0, 0, 0, 1.0]), np.array([0.1, 0.1, 0.1]))])
    find = ag.plan()
    ag.update(START, [], objects_found=["a"], action=find)
    stay = None
    for _ in range(10):
        planned = ag.plan()
        if isinstance(planned, PlannedStay):
            stay = planned
            break
        ag.update(planned.camera_pose7, [], action=planned)
    assert stay is not None
    ag.update_region(wall_cloud())
    loc = ag.local
    assert ag.phase == "local" and loc.object_ids == ["b", "c"]
    lo, hi = stay.center_world - stay.size_m / 2, stay.center_world + stay.size_m / 2
    vg = loc.config.view_graph
    want_lo = [max(-2.9, lo[0]), max(-1.4, lo[1]), 0.4]
    want_hi = [max(min(-0.2, hi[0]), want_lo[0]), max(min(1.4, hi[1]), want_lo[1]), 1.1]
    assert np.allclose(vg.reach_min, want_lo) and np.allclose(vg.reach_max, want_hi)
    assert ag.level.mass_in("b", *ag.level.footprint_slices(stay.center_world, stay.size_m[0])) == 0.0
    mask = loc.region.region_mask()
    p = loc.beliefs["b"].prob_grid(0)
    assert np.allclose(p[mask], 1.0 / mask.sum()) and not p[~mask].any()
    summary = ag.update(ag.camera_pose7, [])
    assert summary.num_labeled == {"a": 0, "b": 0, "c": 0}


def test_a_label_only_detection_is_declared_at_its_most_probable_labeled_coarse_voxel():
    """No box: the Find's location is the center of a labeled coarse voxel (the label-only detection
    labels every visible voxel of the coarse frustum) whose column is the most probable of them."""
    ag = _agent()
    ag.update(START, [Detection("a")])
    planned = ag.plan()
    assert isinstance(planned, PlannedFind) and planned.object_ids == ["a"]
    vis, _ = ag.cameras["a"].visible_keys(ag.region, ag.level.occupancy, START)
    centers = ag.region.grid_to_world(vis)
    p = ag.beliefs["a"].p
    col_p = p[vis[:, 0], vis[:, 1]]
    loc = planned.locations_world["a"]
    k = int(np.argmin(np.linalg.norm(centers - loc, axis=1)))
    assert np.allclose(centers[k], loc)  # a labeled voxel's center
    assert col_p[k] == col_p.max()
