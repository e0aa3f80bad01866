"""Octree belief, occupancy octree and occlusion-aware camera model (numpy + open3d, no gRPC).

See docs/architecture.md ("genmos.octree") for the contract and the grid frame.
"""

from genmos.octree.belief import OctreeBelief
from genmos.octree.camera import FrustumCamera
from genmos.octree.observation import (
    Detection,
    VolumetricObservation,
    apply_observation,
    build_observations,
)
from genmos.octree.occupancy import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    OccupancyOctree,
    filter_cloud,
    load_point_cloud,
)
from genmos.octree.priors import (
    boxes_prior,
    groundtruth_prior,
    make_belief,
    occupancy_prior,
    uniform_prior,
)
from genmos.octree.region import SearchRegion

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "Detection",
    "FrustumCamera",
    "OccupancyOctree",
    "OctreeBelief",
    "SearchRegion",
    "VolumetricObservation",
    "apply_observation",
    "boxes_prior",
    "build_observations",
    "filter_cloud",
    "groundtruth_prior",
    "load_point_cloud",
    "make_belief",
    "occupancy_prior",
    "uniform_prior",
]
