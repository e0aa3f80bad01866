"""The ``Robot`` protocol: what the generic search loop needs from a robot.

The simulator (``genmos.sim``) and every robot client (``clients/*``)
implement it; :class:`genmos.client.loop.SearchLoop` drives it. All poses
are world-frame; the camera looks along its +x axis with z up
(:mod:`genmos.client.geometry` converts from optical frames and other
quaternion orders). docs/robot-adapter.md is the how-to: types, frames,
units, the server's warnings and a worked example.

Optional, outside the protocol: a robot may also define
``camera_images(self) -> dict[str, numpy.ndarray]`` (image name -> HxWx3
uint8 RGB, or HxW float32 depth in metres) for the loop to record; the loop
calls it through ``getattr`` and a robot without it is fine.

Optional too: ``local_cloud(self, center, size) -> numpy.ndarray`` ((N, 3) float32 world points
of the box ``center`` +- ``size`` / 2, world m), for hierarchical search's stay; without it the
loop crops ``region_cloud()`` to that box.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from genmos.client.types import Find, MoveViewpoint, Observation, Pose


@runtime_checkable
class Robot(Protocol):
    def camera_pose(self) -> Pose:
        """Current camera pose in the world frame."""
        ...

    def region_cloud(self) -> np.ndarray:
        """(N, 3) float32 world-frame point cloud of the local search region."""
        ...

    def observe(self) -> Observation:
        """Detections (and optionally a local cloud) at the current camera pose."""
        ...

    def move_to(self, action: MoveViewpoint) -> bool:
        """Drive the camera to ``action.goal``; False if the robot could not get there."""
        ...

    def signal_find(self, action: Find) -> list[str]:
        """Signal a Find (e.g. open/close the gripper); return the declared ids confirmed found."""
        ...

    def stop(self) -> None:
        """Stop all motion (called when the loop ends or fails)."""
        ...
