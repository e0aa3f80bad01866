"""Hierarchical search, core level (no gRPC): the 2D belief against a dense brute-force 3D update,
the footprint sums, SampleTopoGraph's guarantees, the global POMDP planners on hand-solved
cases, the hierarchical agent's phases and its local prior."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hier_scene import START, floor_dijkstra, hier_config, wall_cloud

from genmos.config import PlannerConfig, load_agent_config
from genmos.errors import (
    InvalidConfigError,
    InvalidInputError,
    InvalidPoseError,
    PlannerNotSetError,
    UnknownObjectError,
)
from genmos.octree.observation import Detection, VolumetricObservation
from genmos.planner.agent import PlannedFind, PlannedMove
from genmos.planner.global2d import Belief2D, GlobalLevel
from genmos.planner.global_pomdp import GFIND, STAY, GlobalGreedy, GlobalPOUCT, GlobalProblem
from genmos.planner.hierarchical import HierarchicalAgent, PlannedStay
from genmos.planner.topo_graph import footprint_mass, reachable_from, sample_topo_graph


# --- the 2D belief -----------------------------------------------------------------------------
def _brute_force_2d(p2, mask3, keys, factors):
    """Dense 3D: the column's mass spread uniformly over its G* voxels, each observed voxel multiplied
    by its factor (a repeated key once per occurrence), normalised, summed over height."""
    S = mask3.shape[0]
    b3 = np.zeros(mask3.shape)
    for i, j in itertools.product(range(S), range(S)):
        n = mask3[i, j].sum()
        for k in range(mask3.shape[2]):
            if mask3[i, j, k]:
                b3[i, j, k] = p2[i, j] / n
    for (i, j, k), f in zip(keys.tolist(), factors.tolist()):
        b3[i, j, k] *= f
    out = b3.sum(axis=2)
    return out / out.sum()


def test_belief2d_update_equals_a_dense_brute_force_3d_update():
    rng = np.random.default_rng(3)
    S, H = 6, 4
    mask3 = np.zeros((S, S, H), dtype=bool)
    mask3[1:5, 0:6, 0:3] = True  # columns of 3 voxels, some columns outside G*
    mask3[2, 2, 3] = True  # one column of 4
    col_mask = mask3.any(axis=2)
    p2 = rng.random((S, S))
    b = Belief2D(p2, col_mask)
    inside = np.argwhere(mask3)
    keys = inside[rng.choice(len(inside), size=25)]  # with repeats
    labeled = rng.random(25) < 0.3
    b.observe(VolumetricObservation(keys, labeled), alpha=50.0, beta=0.1, column_cells=mask3.sum(axis=2))
    ref = _brute_force_2d(np.where(col_mask, p2, 0) / np.where(col_mask, p2, 0).sum(), mask3, keys,
                          np.where(labeled, 50.0, 0.1))
    assert np.allclose(b.p, ref, rtol=1e-12, atol=1e-15)
    assert b.p[~col_mask].sum() == 0.0


def test_belief2d_refuses_an_update_that_zeroes_it_and_stays_unchanged():
    mask = np.ones((2, 2), dtype=bool)
    b = Belief2D(np.array([[1.0, 0.0], [0.0, 0.0]]), mask)
    before = b.p.copy()
    obs = VolumetricObservation(np.array([[0, 0, 0]]), np.array([False]))
    with pytest.raises(InvalidInputError):
        b.observe(obs, alpha=1.0, beta=0.0, column_cells=np.ones((2, 2), dtype=int))
    assert np.array_equal(b.p, before)


def test_belief2d_levels_sum_blocks():
    rng = np.random.default_rng(0)
    b = Belief2D(rng.random((8, 8)), np.ones((8, 8), bool))
    v1 = b.values(1)
    assert v1.shape == (4, 4)
    assert np.isclose(v1[1, 2], b.p[2:4, 4:6].sum())
    assert np.isclose(b.values(3)[0, 0], 1.0)


def test_footprint_mass_matches_loops():
    rng = np.random.default_rng(1)
    p = rng.random((9, 9))
    for side in (1, 2, 3, 4):
        got = footprint_mass(p, side)
        for i, j in itertools.product(range(9), range(9)):
            lo_i, lo_j = i - side // 2, j - side // 2
            ref = sum(p[a, c] for a in range(max(0, lo_i), min(9, lo_i + side))
                      for c in range(max(0, lo_j), min(9, lo_j + side)))
            assert np.isclose(got[i, j], ref)


# --- the floor and SampleTopoGraph ------------------------------------------------------------------
def test_floor_paths_match_a_reference_dijkstra():
    rng = np.random.default_rng(5)
    free = rng.random((12, 12)) > 0.25
    free[0, 0] = True
    reach, d = reachable_from(free, np.array([0, 0]), 0.3)
    ref = floor_dijkstra(free, (0, 0), 0.3)
    assert np.allclose(np.where(np.isfinite(ref), ref, -1), np.where(np.isfinite(d), d, -1))
    assert np.array_equal(reach, np.isfinite(ref))


def test_free_floor_blocks_the_base_band_grown_by_the_radius():
    level = GlobalLevel(hier_config(base_radius=0.3), wall_cloud())
    free = level.free_floor()
    ij, _ = level.column_of(np.array([[0.0, 1.0, 0.5], [0.0, 0.0, 0.5], [-1.5, 0.0, 0.5], [0.2, 1.0, 0.5], [0.5, 1.0, 0.5]]))
    assert not free[tuple(ij[0])]  # the wall
    assert free[tuple(ij[1])]  # the doorway
    assert free[tuple(ij[2])]  # open floor (floor points below floor_z + 0.05 do not block)
    assert not free[tuple(ij[3])]  # next to the wall: its center (x 0.15) within the base radius
    assert free[tuple(ij[4])]  # its center at x 0.45: farther than the radius


def test_sample_topo_graph_guarantees():
    level = GlobalLevel(hier_config(), wall_cloud())
    free = level.free_floor()
    probs = [b.p for b in level.beliefs.values()]
    robot = level.column_of(START[None, :3])[0][0]
    g = sample_topo_graph(free, probs, robot, 0.3, num_places=6, place_sep=0.9, min_degree=2, max_degree=4,
                          side_cells=5, rng=np.random.default_rng(0))
    assert 2 <= g.num_nodes <= 6
    assert np.array_equal(g.cells[0], robot)
    reach, _ = reachable_from(free, robot, 0.3)
    assert all(reach[i, j] for i, j in g.cells)
    d = np.sqrt(((g.cells[:, None] - g.cells[None]) ** 2).sum(-1)) * 0.3
    assert (d[~np.eye(g.num_nodes, dtype=bool)] >= 0.9 - 1e-9).all()
    # connected over the edges, and path lengths at least the straight-line distance
    seen, todo = {0}, [0]
    while todo:
        n = todo.pop()
        for m in g.neighbors(n):
            if m not in seen:
                seen.add(m)
                todo.append(m)
    assert seen == set(range(g.num_nodes))
    assert (g.dist + 1e-9 >= d).all()
    # places both sides of the wall: paths through the doorway are longer than straight lines
    sides = np.sign(level.column_centers_world(g.cells, 0.9)[:, 0])
    if (sides < 0).any() and (sides > 0).any():
        a, b = np.flatnonzero(sides < 0)[0], np.flatnonzero(sides > 0)[0]
        assert g.dist[a, b] >= d[a, b]


# --- the global POMDP -------------------------------------------------------------------------------
def _tiny_problem(num_objects=1):
    from genmos.config import MotionConfig, RewardConfig

    cells = np.array([[1, 1], [1, 6]])
    dist = np.array([[0.0, 1.5], [1.5, 0.0]])
    return GlobalProblem(8, cells, np.array([[0, 1]]), dist, 3, 0.9, RewardConfig(), MotionConfig(), 5.0,
                         num_objects)


def _certain(S, i, j):
    p = np.zeros((S, S))
    p[i, j] = 1.0
    return p


@pytest.mark.parametrize("planner", [GlobalPOUCT, GlobalGreedy])
def test_global_planners_go_to_the_target_stay_then_find(planner):
    cfg = hier_config(num_sims=400).hierarchical
    pl = planner(cfg, 0.95, np.random.default_rng(0))
    prob = _tiny_problem()
    probs = [_certain(8, 1, 6)]  # inside place 1's local region only
    a = pl.plan(prob, probs, node=0, found=0, detected=0)
    assert a.kind == "move" and a.node == 1
    assert pl.plan(prob, probs, node=1, found=0, detected=0) is STAY
    assert pl.plan(prob, probs, node=1, found=0, detected=1) is GFIND


def test_global_model_find_is_legal_only_after_a_detection():
    prob = _tiny_problem()
    assert GFIND not in prob.legal(0, detected=0, found=0)
    assert GFIND in prob.legal(0, detected=1, found=0)
    assert GFIND not in prob.legal(0, detected=1, found=1)


# --- the agent --------------------------------------------------------------------------------------
def test_config_validation_of_hierarchical_keys():
    base = {"objects": [{"id": "a"}], "search": "hierarchical",
            "search_region": {"region_size": [20.0, 15.0, 2.0], "octree_size": 32, "res": 0.1}}
    assert load_agent_config(base).is_hierarchical
    flat = {**base, "search": "flat"}
    with pytest.raises(InvalidConfigError, match="octree cube"):
        load_agent_config(flat)
    assert load_agent_config({**base, "search": "auto"}).is_hierarchical
    for bad, key in [({"min_degree": 6, "max_degree": 3}, "min_degree"),
                     ({"local_size": 5.0}, "local_size"),
                     ({"global_res": 0.1}, "global_res"),
                     ({"num_places": 1}, "num_places"),
                     ({"planner": "random"}, "planner"),
                     ({"num_sims": "3"}, "num_sims"),
                     ({"bogus": 1}, "bogus")]:
        with pytest.raises(InvalidConfigError, match=key):
            load_agent_config({**base, "hierarchical": bad})
    with pytest.raises(InvalidConfigError, match="region_size z"):
        load_agent_config({**base, "search_region": {"region_size": [20.0, 15.0, 4.0], "octree_size": 32, "res": 0.1}})


def test_agent_phases_stay_builds_one_local_agent_with_the_2d_prior():
    agent = HierarchicalAgent(hier_config(), wall_cloud(), START)
    with pytest.raises(PlannerNotSetError):
        agent.plan()
    agent.set_planner(PlannerConfig(num_sims=40))
    assert agent.phase == "global"
    stays = 0
    for _ in range(20):
        planned = agent.plan()
        if isinstance(planned, PlannedStay):
            stays += 1
            assert agent.phase == "awaiting_region"
            assert np.allclose(planned.size_m[:2], agent.local_side)
            two_d = {oid: agent.beliefs[oid].p.copy() for oid in agent.object_ids}
            agent.update_region(wall_cloud())
            assert agent.phase == "local" and agent.local is not None
            # the local prior keeps each column's 2D mass: local mass of a column = its 2D share
            loc = agent.local
            keys = np.argwhere(loc.region.region_mask())
            cols, ok = agent.level.column_of(loc.region.grid_to_world(keys))
            for oid in loc.object_ids:
                p3 = loc.beliefs[oid].prob_grid(0)[keys[:, 0], keys[:, 1], keys[:, 2]]
                S2 = agent.region.octree_size
                flat = cols[ok, 0] * S2 + cols[ok, 1]
                got = np.bincount(flat, weights=p3[ok], minlength=S2 * S2)
                want = np.zeros(S2 * S2)
                uniq = np.unique(flat)
                want[uniq] = two_d[oid].ravel()[uniq]
                assert np.allclose(got, want / want.sum(), atol=1e-12)
            agent.update(agent.camera_pose7, [], action=planned)
        elif isinstance(planned, PlannedMove):
            agent.update(planned.camera_pose7, [], action=planned)
        else:
            agent.update(agent.camera_pose7, [], objects_found=planned.object_ids, action=planned)
        if stays >= 1 and agent.phase == "global":
            break
    assert stays >= 1
    assert len(agent.local_regions) >= 1


def test_an_occupancy_prior_starts_the_2d_belief_uniform_and_the_local_prior_on_surfaces():
    cfg = hier_config()
    data = cfg.model_dump()
    data["objects"] = [{**o, "prior": {"type": "occupancy"}} for o in data["objects"]]
    from genmos.config import AgentConfig

    agent = HierarchicalAgent(AgentConfig.model_validate(data), wall_cloud(), START)
    for b in agent.beliefs.values():  # the wall's columns (x = 0) gain nothing from the wall's height
        assert np.allclose(b.p[b.mask], 1.0 / b.mask.sum()) and not b.p[~b.mask].any()
    agent.set_planner(PlannerConfig(num_sims=40))
    agent._pending = (np.array([-0.3, -0.9, 0.55]), np.array([1.6, 1.6, 1.2]))  # a box across the wall
    agent._build_local()
    loc = agent.local
    keys = np.argwhere(loc.region.region_mask())
    p3 = loc.beliefs["a"].prob_grid(0)[keys[:, 0], keys[:, 1], keys[:, 2]]
    z = loc.region.grid_to_world(keys)[:, 2]
    near_floor = z < 0.1
    # within the columns, the mass sits near the surfaces (the floor): more per cell than in mid-air
    assert p3[near_floor].mean() > 5 * p3[(z > 0.4) & (z < 0.8) & (np.abs(loc.region.grid_to_world(keys)[:, 0]) > 0.3)].mean()


def test_agent_update_rejects_bad_input_unchanged():
    agent = HierarchicalAgent(hier_config(), wall_cloud(), START)
    agent.set_planner(PlannerConfig(num_sims=40))
    before = {oid: b.p.copy() for oid, b in agent.beliefs.items()}
    with pytest.raises(UnknownObjectError):
        agent.update(START, [Detection("zzz")])
    with pytest.raises(UnknownObjectError):
        agent.update(START, [], objects_found=["zzz"])
    with pytest.raises(InvalidPoseError):
        agent.update([0, 0, 0, 0, 0, 0, 0], [])
    with pytest.raises(InvalidInputError):
        agent.update(START, ["not a detection"])
    assert all(np.array_equal(before[o], agent.beliefs[o].p) for o in before)
    assert agent.found == []


def test_a_detection_lowers_nothing_and_raises_the_column_then_global_find():
    agent = HierarchicalAgent(hier_config(), wall_cloud(), START)
    agent.set_planner(PlannerConfig(num_sims=40))
    target = np.array([-1.2, -0.5, 0.5])
    det = Detection("a", 1.0, target, np.array([0, 0, 0, 1.0]), np.array([0.1, 0.1, 0.1]))
    agent.update(START, [det])
    col = agent.level.column_of(target[None])[0][0]
    assert agent.beliefs["a"].p[tuple(col)] == agent.beliefs["a"].p.max()
    planned = agent.plan()
    assert isinstance(planned, PlannedFind) and planned.object_ids == ["a"]
    assert np.allclose(planned.locations_world["a"], target)
    agent.update(START, [], objects_found=["a"], action=planned)
    assert agent.found == ["a"] and not agent.done
