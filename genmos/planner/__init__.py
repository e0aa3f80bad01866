"""3D-MOS search agent and planners on pomdp-py (no gRPC): see docs/architecture.md."""

from genmos.planner.agent import (
    BeliefVoxels,
    ObservationSummary,
    PlannedFind,
    PlannedMove,
    RobotState,
    SearchAgent,
)
from genmos.planner.planners import PLANNERS, make_planner

__all__ = [
    "PLANNERS",
    "BeliefVoxels",
    "ObservationSummary",
    "PlannedFind",
    "PlannedMove",
    "RobotState",
    "SearchAgent",
    "make_planner",
]
