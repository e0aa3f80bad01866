"""Prior initialization of octree beliefs (thesis GenMOS, "Initialize Octree Belief").

All priors restrict the belief to G* (``region.region_mask()``): ground
values outside G* are exactly 0. The thesis' sample-based Algorithm reaches
the same pyramid as writing every ground value of G* directly, which is what
these functions do (vectorized, no sampling error).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from genmos.config import BoxesPrior, GroundtruthPrior, OccupancyPrior, UniformPrior
from genmos.errors import InvalidInputError
from genmos.octree._checks import check_vec3
from genmos.octree.belief import OctreeBelief
from genmos.octree.occupancy import OccupancyOctree
from genmos.octree.region import SearchRegion


def uniform_prior(region: SearchRegion) -> OctreeBelief:
    """V(g) = 1 for g in G*, 0 elsewhere."""
    return OctreeBelief(region.octree_size, region.region_mask())


def occupancy_prior(
    region: SearchRegion, occupancy: OccupancyOctree, level: int = 2, weight: float = 100.0
) -> OctreeBelief:
    """Mass near surfaces: every level-``level`` node containing a solid cell gets value weight x (2^level)^3.

    Implemented on the ground level: cells of G* inside such a node get V(g) =
    ``weight``, the other cells of G* V(g) = 1 (a node fully in G* thus sums to
    weight x (2^level)^3, the thesis' 100 x (2^k)^3 at k = 2). "Solid" includes
    the fill below obstacles when the occupancy has ``fill_below``. With no
    occupied cell this is the uniform prior.
    """
    level = min(int(level), region.max_level)
    if not (np.isfinite(weight) and weight > 0):
        raise InvalidInputError(f"occupancy prior weight must be > 0, got {weight}")
    if occupancy.region.octree_size != region.octree_size:
        raise InvalidInputError("occupancy grid and region have different octree sizes")
    S = region.octree_size
    mask = region.region_mask()
    near = occupancy.occupied_grid(level)
    s, r = near.shape[0], 1 << level
    # every ground cell takes the flag of its level-`level` ancestor (one broadcast copy)
    near = np.broadcast_to(near[:, None, :, None, :, None], (s, r, s, r, s, r)).reshape(S, S, S)
    values = np.where(near, float(weight), 1.0)
    values *= mask
    return OctreeBelief._from_valid(values)


def boxes_prior(region: SearchRegion, boxes: Iterable) -> OctreeBelief:
    """Cells of G* whose center lies in a world axis-aligned box get that box's weight, others 1.

    ``boxes``: items with ``center``, ``size``, ``weight`` (e.g. genmos.config.PriorBox)
    or (center, size, weight) tuples. Where boxes overlap the largest weight wins.
    """
    S = region.octree_size
    mask = region.region_mask()
    values = mask.astype(np.float64)
    keys = np.argwhere(mask)
    centers = region.grid_to_world(keys)
    any_box = False
    for b in boxes:
        center, size, weight = (b.center, b.size, b.weight) if hasattr(b, "center") else b
        c = check_vec3(center, "prior box center")
        s = check_vec3(size, "prior box size", positive=True)
        if not (np.isfinite(weight) and weight > 0):
            raise InvalidInputError(f"prior box weight must be > 0, got {weight}")
        inside = (np.abs(centers - c) <= s / 2.0).all(axis=1)
        k = keys[inside]
        values[k[:, 0], k[:, 1], k[:, 2]] = np.maximum(
            values[k[:, 0], k[:, 1], k[:, 2]], float(weight)
        )
        any_box = True
    if not any_box:
        raise InvalidInputError("boxes prior needs at least one box")
    return OctreeBelief(S, values=values)


def groundtruth_prior(region: SearchRegion, position) -> OctreeBelief:
    """All mass on the one ground cell containing ``position`` (world m); benchmarks only.

    Raises InvalidInputError if the position is outside G*. Note that an
    update with factor 0 on that cell is then rejected (it would zero the belief).
    """
    p = check_vec3(position, "groundtruth position")
    keys, inside = region.world_to_grid(p[None])
    if not inside[0]:
        raise InvalidInputError(f"groundtruth position {p.tolist()} is outside the search region")
    S = region.octree_size
    values = np.zeros((S, S, S))
    values[tuple(keys[0])] = 1.0
    return OctreeBelief(S, values=values)


def make_belief(
    region: SearchRegion,
    prior=None,
    occupancy: OccupancyOctree | None = None,
    prior_from_occupancy: bool = True,
) -> OctreeBelief:
    """The initial belief of one object from its configured prior (a genmos.config prior model or None).

    None: the occupancy prior (level 2, weight 100) when ``prior_from_occupancy``
    and an occupancy with occupied cells is given, else uniform. An explicit
    ``OccupancyPrior`` without an occupancy grid raises InvalidInputError.
    """
    if prior is None:
        if prior_from_occupancy and occupancy is not None and occupancy.occupied.any():
            return occupancy_prior(region, occupancy)
        return uniform_prior(region)
    if isinstance(prior, UniformPrior):
        return uniform_prior(region)
    if isinstance(prior, OccupancyPrior):
        if occupancy is None:
            raise InvalidInputError(
                "occupancy prior needs an occupancy grid (send a point cloud first)"
            )
        return occupancy_prior(region, occupancy, level=prior.level, weight=prior.weight)
    if isinstance(prior, BoxesPrior):
        return boxes_prior(region, prior.boxes)
    if isinstance(prior, GroundtruthPrior):
        return groundtruth_prior(region, prior.position)
    raise InvalidInputError(f"unknown prior type {type(prior).__name__}")
