"""Belief-based view-position graph (thesis GenMOS, "Belief-based Sampling for View Position Graph").

Candidates are drawn uniformly in the reachable box (``ViewGraphConfig``
reach_min/reach_max, world frame; default the region's cube) and kept when
free in the inflated occupancy octree (``OccupancyOctree.is_free``). Each is
scored by the belief mass of the unfound targets within reach (the
detector's far distance) at a coarse belief level (``score_level``, raised
until at most 4096 coarse cells). The best ``4 x num_nodes`` are refined by
what they could actually see: 512 belief samples per target, one ray per
(candidate, sample) within reach through the occupancy's ray-casting scene;
nodes are then picked greedily by the sample mass they see that no node
picked so far (nor the robot) sees, at least ``sep`` apart. When that gain
runs out, the rest are filled by coarse score (still ``sep`` apart). Node 0
is always the robot's own position. Nodes are then joined by a degree-bounded spanning tree
(Prim's algorithm that never grows a node past ``max_degree``) plus the
shortest edges that lift nodes to ``min_degree``; edges are abstract (the
robot's own navigation finds the path). Deterministic for a given rng state.

Also here: per-node visibility (:func:`node_visibility`), a bytearray over
flat ground cells within the camera's range, computed with the octree camera's
ray casting.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from genmos.config import ViewGraphConfig

_MAX_SCORE_CELLS = 4096  # coarse cells used to score (the level is raised until it fits)
_REFINE = 4  # candidates per node refined by ray casting to belief samples
_SAMPLES = 512  # belief samples per unfound target for the refinement


@dataclass
class ViewGraph:
    """Nodes (node 0 = the robot's position at sampling time) and undirected edges.

    ``positions_world`` (K, 3) m; ``positions_grid`` (K, 3) cells; ``edges`` (E, 2)
    int with i < j; ``notes``: degenerate cases met while sampling.
    """

    positions_world: np.ndarray
    positions_grid: np.ndarray
    edges: np.ndarray
    notes: list[str] = field(default_factory=list)

    @property
    def num_nodes(self) -> int:
        return int(self.positions_world.shape[0])

    def neighbors(self) -> list[list[int]]:
        out: list[list[int]] = [[] for _ in range(self.num_nodes)]
        for i, j in self.edges.tolist():
            out[i].append(j)
            out[j].append(i)
        return [sorted(n) for n in out]

    def degrees(self) -> np.ndarray:
        return np.bincount(self.edges.ravel(), minlength=self.num_nodes) if self.edges.size else np.zeros(
            self.num_nodes, dtype=np.int64
        )

    def is_connected(self) -> bool:
        nb = self.neighbors()
        seen = {0}
        stack = [0]
        while stack:
            for m in nb[stack.pop()]:
                if m not in seen:
                    seen.add(m)
                    stack.append(m)
        return len(seen) == self.num_nodes

    def nearest_node(self, position_world, tol_m: float) -> int | None:
        """Index of the node within ``tol_m`` of ``position_world`` (closest), else None."""
        d = np.linalg.norm(self.positions_world - np.asarray(position_world, dtype=float)[None], axis=1)
        i = int(np.argmin(d))
        return i if d[i] <= tol_m else None


def _fmt(v) -> str:
    return "(" + ", ".join(f"{float(x):.3g}" for x in np.asarray(v).reshape(-1)) + ")"


def _score_level(size: int, score_level: int) -> int:
    level = min(score_level, size.bit_length() - 1)
    while (size >> level) ** 3 > _MAX_SCORE_CELLS:
        level += 1
    return level


def mass_map(beliefs: Sequence, size: int, level: int) -> tuple[np.ndarray, np.ndarray]:
    """(centers (M,3) grid cells, mass (M,)) of the coarse cells with mass, summed over ``beliefs``."""
    s = size >> level
    total = np.zeros((s, s, s))
    for b in beliefs:
        total += b.prob_grid(level)
    idx = np.flatnonzero(total)
    keys = np.stack(np.unravel_index(idx, (s, s, s)), axis=1)
    return (keys + 0.5) * float(1 << level), total.ravel()[idx]


def covered_mass(graph: ViewGraph, beliefs: Sequence, size: int, reach_cells: float, score_level: int) -> float:
    """Fraction of the unfound targets' belief mass within ``reach_cells`` of some node (1.0 if no belief)."""
    if not beliefs:
        return 1.0
    centers, mass = mass_map(beliefs, size, _score_level(size, score_level))
    if mass.sum() <= 0:
        return 1.0
    d2 = ((centers[:, None, :] - graph.positions_grid[None, :, :]) ** 2).sum(axis=2)
    covered = (d2 <= reach_cells * reach_cells).any(axis=1)
    return float(mass[covered].sum() / mass.sum())


def visible_mass(beliefs: Sequence, visibility: Sequence) -> float:
    """Fraction of the unfound targets' belief mass in cells some node sees (``visibility``: bytearrays over
    flat ground cells, see :func:`node_visibility`); 1.0 without beliefs."""
    if not beliefs:
        return 1.0
    union = np.zeros(len(visibility[0]), dtype=bool)
    for v in visibility:
        union |= np.frombuffer(v, dtype=np.uint8).astype(bool)
    return float(sum(b.prob_grid(0).ravel()[union].sum() for b in beliefs) / len(beliefs))


def connect(positions: np.ndarray, min_degree: int, max_degree: int) -> tuple[np.ndarray, list[str]]:
    """Edges (E, 2) joining ``positions`` (K, 3): connected, degrees within [min_degree, max_degree].

    Degree-bounded Prim (always possible when max_degree >= 2), then the
    shortest remaining edges between nodes still below ``min_degree`` (capped
    at K - 1) and nodes below ``max_degree``. With max_degree 1 and K > 2 a
    connected graph is impossible: the result is a matching, noted.
    """
    K = positions.shape[0]
    notes: list[str] = []
    if K <= 1:
        return np.zeros((0, 2), dtype=np.int64), notes
    d = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=2)
    deg = np.zeros(K, dtype=np.int64)
    edges: set[tuple[int, int]] = set()
    in_tree = np.zeros(K, dtype=bool)
    in_tree[0] = True
    for _ in range(K - 1):
        ok_src = in_tree & (deg < max_degree)
        cand = d[np.ix_(ok_src, ~in_tree)]
        if cand.size == 0:
            notes.append(f"graph_degree: max_degree {max_degree} too small to connect {K} nodes")
            break
        src = np.flatnonzero(ok_src)
        dst = np.flatnonzero(~in_tree)
        a, b = np.unravel_index(int(np.argmin(cand)), cand.shape)
        i, j = int(src[a]), int(dst[b])
        edges.add((min(i, j), max(i, j)))
        deg[i] += 1
        deg[j] += 1
        in_tree[j] = True
    if not in_tree.all():  # max_degree == 1: pair up the rest
        rest = [int(i) for i in np.flatnonzero(deg < max_degree)]
        while len(rest) >= 2:
            i = rest.pop(0)
            j = min(rest, key=lambda m: d[i, m])
            rest.remove(j)
            edges.add((min(i, j), max(i, j)))
            deg[i] += 1
            deg[j] += 1
    want = min(min_degree, K - 1)
    order = np.argsort(d, axis=1, kind="stable")
    for i in range(K):
        for j in order[i]:
            j = int(j)
            if deg[i] >= want:
                break
            if j == i or (min(i, j), max(i, j)) in edges or deg[j] >= max_degree:
                continue
            edges.add((min(i, j), max(i, j)))
            deg[i] += 1
            deg[j] += 1
        if deg[i] < want:
            notes.append(f"graph_degree: node {i} has degree {deg[i]} < min_degree {min_degree} "
                         f"(max_degree {max_degree} binds)")
    return np.array(sorted(edges), dtype=np.int64).reshape(-1, 2), notes


def sample_view_graph(
    region,
    occupancy,
    beliefs: Sequence,
    robot_position_world,
    config: ViewGraphConfig,
    reach_m: float,
    rng: np.random.Generator,
    occlusion: bool = True,
    reachable=None,
) -> ViewGraph:
    """Sample a view graph (see the module doc); ``beliefs`` are the unfound targets' OctreeBeliefs.

    A reach box may be degenerate on any axis (``reach_min == reach_max``: a rail,
    a fixed height): candidates are then drawn on that line or plane.
    Degenerate cases are handled and listed in ``notes`` (``"<code>: <message>"``,
    codes of ``genmos.planner.diagnostics``): no free candidate (the graph is the
    robot's node alone, with how many candidates fell outside the region or in
    obstacles), fewer nodes than ``num_nodes``, the robot inside an inflated
    obstacle (its node is kept: it is where the robot is). ``reachable(points_world) -> bool (N,)``
    (optional) rejects candidates the robot's base cannot stand under (a mobile base).
    """
    S = region.octree_size
    robot = np.asarray(robot_position_world, dtype=float).reshape(1, 3)
    notes: list[str] = []
    if not bool(occupancy.is_free(robot)[0]):
        where = "outside the region" if not region.world_to_grid(robot)[1][0] else "inside an inflated obstacle"
        notes.append(f"robot_not_free: robot position {_fmt(robot[0])} is {where} "
                     "(the robot position is outside the region or inside an inflated obstacle)")
    n = config.num_candidates
    if config.reach_min is not None:
        lo, hi = np.asarray(config.reach_min, float), np.asarray(config.reach_max, float)
        cand_world = lo + rng.random((n, 3)) * (hi - lo)  # hi == lo on an axis: on the line / plane
        reach = f"the reach box {_fmt(lo)}-{_fmt(hi)}"
    else:
        cand_world = region.grid_coords_to_world(rng.random((n, 3)) * S)
        reach = "the region's octree cube (no view_graph.reach_min / reach_max)"
    in_region = region.world_to_grid(cand_world)[1]
    free = occupancy.is_free(cand_world)
    why = (f"of {n} candidates drawn in {reach}, {int((~in_region).sum())} lie outside the search region "
           f"(center {_fmt(region.center)}, size {_fmt(region.region_size)} m) and "
           f"{int((in_region & ~free).sum())} inside inflated obstacles (inflation {occupancy.inflation:g} m)")
    if reachable is not None and free.any():
        base_ok = np.asarray(reachable(cand_world), dtype=bool)
        why += f", {int((free & ~base_ok).sum())} where the mobile base cannot stand"
        free &= base_ok
    cand_world = cand_world[free]
    if cand_world.shape[0] == 0:
        fix = ("make the reach box overlap the region" if not in_region.any()
               else "lower search_region.inflation or check the cloud's units and frame")
        notes.append(f"no_view_positions: no free candidate view position: {why}; the graph is the robot's "
                     f"node alone and the search cannot move ({fix})")
        return ViewGraph(robot.copy(), region.world_to_grid_coords(robot), np.zeros((0, 2), np.int64), notes)
    cand_grid = region.world_to_grid_coords(cand_world)
    reach_cells = reach_m / region.res
    if beliefs:
        centers, mass = mass_map(beliefs, S, _score_level(S, config.score_level))
        d2 = ((cand_grid[:, None, :] - centers[None, :, :]) ** 2).sum(axis=2)
        score = (mass[None, :] * (d2 <= reach_cells * reach_cells)).sum(axis=1)
    else:
        score = np.zeros(cand_grid.shape[0])
    order = np.argsort(-score, kind="stable")
    sep2 = config.sep * config.sep
    robot_grid = region.world_to_grid_coords(robot)[0]
    chosen = _coverage_pick(
        occupancy, beliefs, robot_grid, cand_grid, order[: _REFINE * config.num_nodes], reach_cells,
        config.num_nodes, sep2 / region.res**2, rng, occlusion,
    )
    kept_arr = np.vstack([robot, cand_world[chosen]]) if chosen else robot.copy()
    kept_world = list(kept_arr)
    for c in order:  # fill up by reach score (exploration) when coverage gains ran out
        if len(kept_world) > config.num_nodes:
            break
        if c in chosen:
            continue
        p = cand_world[c]
        if ((kept_arr - p) ** 2).sum(axis=1).min() < sep2:
            continue
        kept_world.append(p)
        kept_arr = np.vstack([kept_arr, p[None]])
    positions_world = np.array(kept_world)
    if len(kept_world) - 1 < config.num_nodes:
        notes.append(f"view_graph_small: {len(kept_world) - 1} of the {config.num_nodes} view positions asked "
                     f"for: {why}, and the {cand_world.shape[0]} free ones allow no more nodes at least "
                     f"sep {config.sep:g} m apart")
    positions_grid = region.world_to_grid_coords(positions_world)
    edges, enotes = connect(positions_grid, config.min_degree, config.max_degree)
    return ViewGraph(positions_world, positions_grid, edges, notes + enotes)


def rays_visible(occupancy, origins_grid: np.ndarray, target_keys: np.ndarray) -> np.ndarray:
    """bool (R,): is the centre of cell ``target_keys[r]`` seen from grid point ``origins_grid[r]``.

    One ray per pair against the occupancy's ray-casting scene (occupied voxel
    faces); a ray blocked only by the target voxel itself counts as seen (as
    in ``FrustumCamera.visible_keys``).
    """
    R = target_keys.shape[0]
    built = occupancy.raycasting_scene() if R else None
    if built is None:
        return np.ones(R, dtype=bool)
    import open3d as o3d

    scene, owner = built
    S = occupancy.region.octree_size
    rays = np.empty((R, 6), dtype=np.float32)
    rays[:, :3] = origins_grid
    rays[:, 3:] = target_keys + 0.5 - origins_grid
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    blocked = hit["t_hit"].numpy() < 1.0 - 1e-4
    if blocked.any():
        prim = hit["primitive_ids"].numpy()[blocked].astype(np.int64)
        k = target_keys[blocked]
        blocked[blocked] = owner[prim] != (k[:, 0] * S + k[:, 1]) * S + k[:, 2]
    return ~blocked


def _coverage_pick(occupancy, beliefs, robot_grid, cand_grid, pool, reach_cells, num_nodes, sep2_cells, rng,
                   occlusion) -> list[int]:
    """Greedy max-coverage over belief samples: candidate indices (from ``pool``) that see the most
    not-yet-covered sample mass within reach, at least ``sep`` apart (and from the robot)."""
    if not beliefs or len(pool) == 0:
        return []
    keys = np.concatenate([b.sample(_SAMPLES, level=0, rng=rng) for b in beliefs])
    pts = np.vstack([robot_grid[None], cand_grid[pool]])  # row 0: the robot
    P, N = pts.shape[0], keys.shape[0]
    d2 = ((keys[None, :, :] + 0.5 - pts[:, None, :]) ** 2).sum(axis=2)
    within = d2 <= reach_cells * reach_cells
    pi, si = np.nonzero(within)
    seen = np.zeros((P, N), dtype=bool)
    if pi.size:
        ok = rays_visible(occupancy, pts[pi], keys[si]) if occlusion else np.ones(pi.size, dtype=bool)
        seen[pi[ok], si[ok]] = True
    covered = seen[0].copy()  # what the robot's own node sees
    chosen_rows: list[int] = []
    kept = [robot_grid]
    for _ in range(num_nodes):
        gain = (seen[1:] & ~covered).sum(axis=1).astype(float)
        for r in chosen_rows:
            gain[r - 1] = -1
        kp = np.array(kept)
        far_enough = ((pts[1:, None, :] - kp[None, :, :]) ** 2).sum(axis=2).min(axis=1) >= sep2_cells
        gain[~far_enough] = -1
        best = int(np.argmax(gain))
        if gain[best] <= 0:
            break
        chosen_rows.append(best + 1)
        covered |= seen[best + 1]
        kept.append(pts[best + 1])
    return [int(pool[r - 1]) for r in chosen_rows]


_S = float(np.sqrt(0.5))
# the 6 axis views of node visibility (camera looks along its +x), quaternions (x, y, z, w)
_LOOKS = Rotation.from_quat(
    [
        [0.0, 0.0, 0.0, 1.0],  # +x
        [0.0, 0.0, 1.0, 0.0],  # -x (yaw 180)
        [0.0, 0.0, _S, _S],  # +y (yaw 90)
        [0.0, 0.0, -_S, _S],  # -y (yaw -90)
        [0.0, -_S, 0.0, _S],  # +z (pitch up: rotate -90 about y)
        [0.0, _S, 0.0, _S],  # -z
    ]
)


def node_visibility(region, occupancy, position_world, far_m: float, occlusion: bool = True,
                    near_m: float = 0.0) -> bytearray:
    """Cells visible from ``position_world`` in some direction: bytearray over flat ground cells.

    A cell is marked when its centre is within the camera's range of the position
    (``near_m`` <= distance <= ``far_m``: no view direction sees anything else) and some
    look direction sees it unoccluded: the union of the visible keys (octree
    ``FrustumCamera.visible_keys``, 100 deg fov, near 0, far ``far_m``) of six cameras
    along the grid-aligned world axes rotated with the region, clipped to the range
    (the six frusta alone reach about 2x ``far_m`` in their corners).
    """
    from genmos.octree.camera import FrustumCamera

    S = region.octree_size
    cam = FrustumCamera(fov_deg=100.0, aspect=1.0, near=0.0, far=float(far_m))
    out = np.zeros(S * S * S, dtype=np.uint8)
    pos = np.asarray(position_world, dtype=float)
    origin = region.world_to_grid_coords(pos[None])[0]
    lo2, hi2 = (near_m / region.res) ** 2, (far_m / region.res) ** 2
    for q in (Rotation.from_quat(region.rotation) * _LOOKS).as_quat():
        pose = np.concatenate([pos, q])
        vis, _ = cam.visible_keys(region, occupancy, pose, occlusion=occlusion)
        if len(vis):
            vis = np.asarray(vis, dtype=np.int64)
            d2 = ((vis + 0.5 - origin) ** 2).sum(axis=1)
            vis = vis[(d2 >= lo2) & (d2 <= hi2)]
            out[(vis[:, 0] * S + vis[:, 1]) * S + vis[:, 2]] = 1
    return bytearray(out.tobytes())
