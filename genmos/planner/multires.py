"""MR-POUCT: POUCT over abstract 3D-MOS problems at several octree resolutions (thesis, 3D-MOS
chapter, "Using Octree Belief for Multi-Resolution Planning", Algorithm MR-POUCT).

Abstract 3D-MOS at level l: the robot state and the action space are the ground
problem's (graph Moves are already the thesis' MoveOp options, each with its
look), an object state is a level-l octree node. The abstract observation and
Find transition of object i in node g^l weigh the ground models by the octree
belief, Pr(s_i | g^l, h_t) (thesis eqs. for T-hat and O-hat); like the thesis'
Monte-Carlo approximation (the majority of k weighted ground samples decides),
g^l counts as in view when the belief-weighted fraction of its ground cells
that the view sees (frustum and visibility) is at least one half: the k -> inf
limit of that majority vote. A detection then happens with the detector's
probability, exactly as at the ground level. Where g^l holds no belief mass
its ground cells weigh equally.

``MRPOUCTPlanner`` builds one problem per level of ``PlannerConfig.mr_levels``
(level 0 is the ground problem itself), runs a POUCT search on each (the
budget split evenly, each with its own early stop) and returns the root action
of highest value over all of them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from genmos.planner.planners import POUCTPlanner
from genmos.planner.pomdp import SearchProblem, View, frustum_mask


class AbstractSearchProblem(SearchProblem):
    """The ground ``SearchProblem`` seen at octree ``level``: object cells are flat level-``level``
    node indices; ``in_view`` is the majority rule of the module doc (cached per view)."""

    def __init__(self, ground: SearchProblem, level: int, beliefs: Sequence):
        if not 1 <= level <= ground.bits:
            raise ValueError(f"abstract level must be in 1..{ground.bits}, got {level}")
        # share the ground problem's robot side: graph, views, actions, costs
        self.__dict__.update({k: v for k, v in ground.__dict__.items() if not k.startswith("_node_")})
        self.ground = ground
        self.level = level
        self.size = ground.size >> level
        self.bits = ground.bits - level
        self.mask = self.size - 1
        self._scale = float(1 << level)
        self._beliefs = list(beliefs)
        self._tables: dict = {}
        self._inside: dict = {}
        self._obj_weights: dict = {}
        self._ground_keys: dict = {}
        self._views = {}

    def cell_center(self, cell: int) -> tuple[float, float, float]:
        b, m, s = self.bits, self.mask, self._scale
        return (((cell >> (2 * b)) + 0.5) * s, (((cell >> b) & m) + 0.5) * s, ((cell & m) + 0.5) * s)

    def _visible_ground(self, node: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ground flat cells visible from ``node``, their offsets from it (V, 3), their level node)."""
        c = self._ground_keys.get(node)
        if c is None:
            G = self.ground.size
            flat = np.flatnonzero(np.frombuffer(self.visibility[node], dtype=np.uint8))
            keys = np.stack(np.unravel_index(flat, (G, G, G)), axis=1)
            rel = keys + 0.5 - np.asarray(self.node_pos[node])
            ck = keys >> self.level
            coarse = (ck[:, 0] << (2 * self.bits)) | (ck[:, 1] << self.bits) | ck[:, 2]
            c = self._ground_keys[node] = (flat, rel, coarse)
        return c

    def _weights(self, obj: int) -> tuple[np.ndarray, np.ndarray]:
        """(flat ground probabilities, their sums per level node) of object ``obj`` (cached)."""
        w = self._obj_weights.get(obj)
        if w is None:
            g = self._beliefs[obj].prob_grid(0)
            f = 1 << self.level
            den = g.reshape(self.size, f, self.size, f, self.size, f).sum(axis=(1, 3, 5)).ravel()
            w = self._obj_weights[obj] = (g.ravel(), den)
        return w

    def in_view_table(self, node: int, view: View, obj: int) -> bytearray:
        """bytearray over level nodes: 1 where the view from ``node`` sees at least half of the node's
        belief-weighted ground cells of object ``obj`` (computed once per view)."""
        key = (node, id(view), obj)
        hit = self._tables.get(key)
        if hit is not None and hit[0] is view:
            return hit[1]
        n_coarse = self.size**3
        flat, rel, coarse = self._visible_ground(node)
        cam = self.cameras[obj]
        ikey = (node, id(view), id(cam))
        ins = self._inside.get(ikey)
        if ins is None or ins[0] is not view:
            inside = frustum_mask(rel, view, cam) if flat.size else np.zeros(0, dtype=bool)
            uni = np.bincount(coarse, weights=inside.astype(float), minlength=n_coarse) / float(1 << (3 * self.level))
            ins = self._inside[ikey] = (view, inside, uni)
        _, inside, uni = ins
        g, den = self._weights(obj)
        num = np.bincount(coarse[inside], weights=g[flat[inside]], minlength=n_coarse)
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(den > 0, num / np.where(den > 0, den, 1.0), uni)
        table = bytearray((frac >= 0.5).astype(np.uint8).tobytes())
        self._tables[key] = (view, table)
        return table

    def in_view(self, node: int, view: View, obj: int, cell: int) -> bool:
        hit = self._tables.get((node, id(view), obj))
        if hit is None or hit[0] is not view:
            return bool(self.in_view_table(node, view, obj)[cell])
        return bool(hit[1][cell])


class MRPOUCTPlanner(POUCTPlanner):
    """MR-POUCT (module doc): one POUCT per level of ``config.mr_levels`` (levels above the octree's
    top are dropped), the root action of highest value wins."""

    name = "mr-pouct"

    def _problems(self, agent) -> list[tuple[SearchProblem, list]]:
        ground = agent.problem
        beliefs = agent.planning_beliefs()
        out = []
        for level in self.config.mr_levels:
            if level == 0:
                out.append((ground, beliefs))
            elif level <= ground.bits:
                out.append((AbstractSearchProblem(ground, level, beliefs), beliefs))
        return out or [(ground, beliefs)]
