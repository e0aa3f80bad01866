"""The simulated world and robot: a :class:`genmos.client.robot.Robot` over a scene.

Ground truth (what the camera sees, which targets are visible) comes from the
scene geometry through :mod:`genmos.sim.geometry` only: exact ray-box tests for
obstacles and targets, a voxel ray march for the environment cloud. Nothing
here uses ``genmos.octree`` or the server; the agent learns about the world
only through the gRPC messages the search loop sends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from genmos.client.types import Box3D, Detection, Find, MoveViewpoint, Observation, Pose
from genmos.sim import geometry as geo
from genmos.sim.motion import MotionPlanner, planner_for
from genmos.sim.scene import Scene

# 3 x 3 x 3 sample points over 80% of a target's box, in units of its half extents
_SAMPLE_GRID = 0.8 * np.stack(np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0],
                                          indexing="ij"), axis=-1).reshape(-1, 3)


class SimWorld:
    """A scene with the true object positions of one trial, and the ray tests on it.

    ``positions``: object id -> (3,) true center. ``res`` is the sampling step of the
    region cloud (about ``res / 2`` on every face) and the voxel size of the environment cloud.
    """

    def __init__(self, scene: Scene, positions: dict[str, np.ndarray], res: float = 0.1):
        self.scene = scene
        self.res = float(res)
        self.object_ids = scene.object_ids
        self.positions = {k: np.asarray(v, dtype=np.float64) for k, v in positions.items()}
        missing = set(self.object_ids) - set(self.positions)
        if missing:
            raise ValueError(f"no true position for objects {sorted(missing)}")
        sizes = np.array([o.size for o in scene.objects], dtype=np.float64)
        centers = np.array([self.positions[i] for i in self.object_ids])
        self.object_min = centers - sizes / 2
        self.object_max = centers + sizes / 2
        self._centers = centers
        self._half = sizes / 2
        self.obstacle_min, self.obstacle_max = scene.obstacle_arrays()
        self.env_points: np.ndarray | None = None
        self.env_grid: geo.VoxelGrid | None = None
        if scene.environment_cloud is not None:
            pts = scene.environment_cloud.astype(np.float64)
            # a map is recorded without the targets: drop cloud points inside them
            pts = pts[~geo.points_in_boxes(pts, self.object_min, self.object_max)]
            if len(pts):
                self.env_points = pts
                self.env_grid = geo.VoxelGrid(pts, self.res)
        self._motion: MotionPlanner | None = None
        # a Find is correct only where the declared location lies in the target's box grown by this
        self.find_tolerance = float(self.res if scene.find_tolerance is None else scene.find_tolerance)

    @property
    def motion(self) -> MotionPlanner:
        """The scene's motion planner (built on first use and shared by the process's trials of the scene)."""
        if self._motion is None:
            self._motion = planner_for(self.scene)
        return self._motion

    def location_matches(self, object_id: str, location) -> bool:
        """True when ``location`` (world (3,)) lies inside ``object_id``'s true box grown by ``find_tolerance``."""
        if location is None:
            return False
        k = self.object_ids.index(object_id)
        p = np.asarray(location, dtype=np.float64)
        t = self.find_tolerance
        return bool(np.all(p >= self.object_min[k] - t - 1e-9) and np.all(p <= self.object_max[k] + t + 1e-9))

    # ------------------------------------------------------------------ visibility
    def visible(self, position, quat, occlusion: bool | None = None) -> dict[str, bool]:
        """Per target: True when any of its 27 sample points (a 3 x 3 x 3 grid over 80% of its box:
        center, face centers, edge midpoints, corners) is inside the frustum and, with ``occlusion``,
        the ray from the camera to that point meets no obstacle box, other target box or occupied
        environment voxel first. A partly visible target counts as visible (a detector sees it)."""
        occlusion = self.scene.detector.occlusion if occlusion is None else occlusion
        cam = self.scene.camera
        k = len(self.object_ids)
        pts = (self._centers[:, None, :] + self._half[:, None, :] * _SAMPLE_GRID[None]).reshape(-1, 3)
        owner = np.repeat(np.arange(k), len(_SAMPLE_GRID))
        ok = geo.in_frustum(pts, position, quat, cam.fov_deg, cam.aspect, cam.near, cam.far)
        if occlusion and ok.any():
            p = np.asarray(position, dtype=np.float64)
            idx = np.flatnonzero(ok)
            dirs = pts[idx] - p  # t = 1 at the sample point
            origins = np.repeat(p[None], len(idx), 0)
            blocked = np.zeros(len(idx), dtype=bool)
            if len(self.obstacle_min):
                t_obs = geo.ray_box_entry(origins, dirs, self.obstacle_min, self.obstacle_max)
                blocked |= (t_obs < 1.0 - 1e-9).any(axis=1)
            t_obj = geo.ray_box_entry(origins, dirs, self.object_min, self.object_max)
            t_obj[np.arange(len(idx)), owner[idx]] = np.inf  # its own box does not hide it
            blocked |= (t_obj < 1.0 - 1e-9).any(axis=1)
            if self.env_grid is not None:
                length = np.linalg.norm(dirs, axis=1)
                t_env = self.env_grid.march(origins, dirs / length[:, None], length,
                                            ignore_min=self.object_min, ignore_max=self.object_max)
                blocked |= np.isfinite(t_env)
            ok[idx] = ~blocked
        seen = np.zeros(k, dtype=bool)
        np.logical_or.at(seen, owner, ok)
        return dict(zip(self.object_ids, map(bool, seen)))

    # ------------------------------------------------------------------ depth camera
    def depth_cloud(self, position, quat, width: int = 48, height: int = 48) -> np.ndarray:
        """(N, 3) float32 world points where the camera's pixel rays first hit a surface (obstacle box,
        target box or environment voxel) at depth in [near, far]."""
        cam = self.scene.camera
        p = np.asarray(position, dtype=np.float64)
        dirs = geo.frustum_rays(quat, cam.fov_deg, cam.aspect, width, height)  # unit depth
        origins = np.repeat(p[None], len(dirs), 0)
        bmin = np.concatenate([self.obstacle_min, self.object_min])
        bmax = np.concatenate([self.obstacle_max, self.object_max])
        t, _ = geo.first_box_hit(origins, dirs, bmin, bmax)
        if self.env_grid is not None:
            length = np.linalg.norm(dirs, axis=1)
            t_env = self.env_grid.march(origins, dirs / length[:, None], cam.far * length) / length
            t = np.minimum(t, t_env)
        keep = (t >= cam.near) & (t <= cam.far)
        return (p + t[keep, None] * dirs[keep]).astype(np.float32)

    def region_cloud(self, step: float | None = None) -> np.ndarray:
        """(N, 3) float32 points of every scene surface inside the search region: obstacle faces on a
        grid of about ``step`` (default res / 2; minus points buried inside other obstacles) and the
        environment cloud (without the targets)."""
        return self.box_cloud(self.scene.region_min, self.scene.region_max, step)

    def box_cloud(self, box_min, box_max, step: float | None = None) -> np.ndarray:
        """:meth:`region_cloud` restricted to the box ``box_min``..``box_max`` (world m) and the
        search region (a local region of hierarchical search)."""
        rmin = np.maximum(self.scene.region_min, np.asarray(box_min, float)) - 1e-6
        rmax = np.minimum(self.scene.region_max, np.asarray(box_max, float)) + 1e-6
        step = self.res / 2 if step is None else float(step)
        parts = []
        if len(self.obstacle_min):
            lo = np.maximum(self.obstacle_min, rmin)
            hi = np.minimum(self.obstacle_max, rmax)
            ok = (hi > lo).all(axis=1)
            pts = geo.box_surface_points(lo[ok], hi[ok], step)
            # faces clipped by the region boundary are not surfaces: keep original faces only
            on_face = geo.points_in_boxes(pts, self.obstacle_min, self.obstacle_max) & ~geo.points_in_boxes(
                pts, self.obstacle_min, self.obstacle_max, strict=True)
            parts.append(pts[on_face])
        if self.env_points is not None:
            parts.append(self.env_points)
        if not parts:
            return np.zeros((0, 3), dtype=np.float32)
        pts = np.concatenate(parts)
        inside = ((pts >= rmin) & (pts <= rmax)).all(axis=1)
        return pts[inside].astype(np.float32)


@dataclass
class StepRecord:
    """One executed action, for logs and pictures."""

    kind: str  # "move" | "find"
    pose: Pose
    detected: tuple[str, ...] = ()
    found: tuple[str, ...] = ()
    clipped: bool = False
    failed: bool = False  # a move whose goal is unreachable (the robot stayed)
    path: np.ndarray | None = None  # (K, 3) waypoints the camera drove through


class SimRobot:
    """A simulated camera robot over a :class:`SimWorld`; implements the ``Robot`` protocol.

    - ``move_to`` clips the goal position to the scene's reach box, plans a collision-free path to it
      (:class:`genmos.sim.motion.MotionPlanner`: the scene's own free space, ``robot.clearance``,
      a free-flying camera or a mobile base) and takes ``path length / linear + rotation angle /
      angular`` simulated seconds (``motion_time_s``; ``path_length_m`` adds the path's length).
      A clipped move still succeeds (True; the loop reports the pose actually reached) and is
      counted in ``clipped_moves``. An unreachable goal (inside an obstacle grown by the
      clearance, or no path) is a failed move: the robot stays, ``move_to`` returns False and
      ``failed_moves`` counts it.
    - ``observe`` reports each target that is visible (see :meth:`SimWorld.visible`) with
      probability ``true_positive``; each target not seen gets a false positive with probability
      ``false_positive`` somewhere in the frustum. With ``boxes`` a detection carries a box of the
      target's size whose center has Gaussian noise of ``box_noise`` m per axis; otherwise label-only.
      With ``depth_cloud`` each observation carries the depth camera's points.
    - ``region_cloud`` samples the scene's faces every ``region_step`` m (a coarser cloud for the
      global level of hierarchical search); ``local_cloud(center, size)`` gives a box of it at the
      world's full sampling (the cloud a stay asks for).
    - ``signal_find`` confirms a declared id only when that target is visible from the current pose
      (the detector's test, without its randomness) and the declared location lies inside its true
      box grown by ``world.find_tolerance``; every other declared id is a false find
      (``false_finds``; ``false_find_reasons`` counts "not_visible" / "wrong_location").
    """

    def __init__(self, world: SimWorld, rng: np.random.Generator, box_noise: float = 0.01,
                 depth_cloud: bool = False, region_step: float | None = None):
        self.world = world
        self.scene = world.scene
        self.rng = rng
        self.box_noise = float(box_noise)
        self.send_depth_cloud = depth_cloud
        self.region_step = region_step  # sampling of region_cloud (None: the world's res / 2)
        self.position = np.asarray(self.scene.start_position, dtype=np.float64)
        self.orientation = geo.quat_from_yaw_pitch(np.radians(self.scene.start_yaw_deg),
                                                   np.radians(self.scene.start_pitch_deg))
        self.motion_time_s = 0.0
        self.path_length_m = 0.0
        self.found: list[str] = []
        self.false_finds = 0
        self.trajectory: list[np.ndarray] = [self.camera_pose().as_array()]
        self.driven: list[np.ndarray] = [self.position.copy()]  # every waypoint of every path driven
        self.records: list[StepRecord] = []
        self.stopped = False
        self.clipped_moves = 0
        self.failed_moves = 0
        self.false_find_reasons = {"not_visible": 0, "wrong_location": 0}

    # ------------------------------------------------------------------ Robot protocol
    def camera_pose(self) -> Pose:
        return Pose(tuple(float(x) for x in self.position), tuple(float(x) for x in self.orientation))

    def region_cloud(self) -> np.ndarray:
        return self.world.region_cloud(self.region_step)

    def local_cloud(self, center, size) -> np.ndarray:
        """The cloud of a local region (hierarchical search's stay) at the world's full sampling."""
        c, h = np.asarray(center, float), np.asarray(size, float) / 2
        return self.world.box_cloud(c - h, c + h)

    def observe(self) -> Observation:
        d = self.scene.detector
        vis = self.world.visible(self.position, self.orientation)
        dets: list[Detection] = []
        for k, oid in enumerate(self.world.object_ids):
            if vis[oid]:
                if self.rng.random() < d.true_positive:
                    center = self.world.positions[oid] + self.rng.normal(0.0, self.box_noise, 3)
                    dets.append(self._detection(oid, center, k))
            elif d.false_positive > 0 and self.rng.random() < d.false_positive:
                dets.append(self._detection(oid, self._random_point_in_view(), k))
        cloud = self.world.depth_cloud(self.position, self.orientation) if self.send_depth_cloud else None
        if self.records:
            self.records[-1].detected = tuple(x.label for x in dets)
        return Observation(detections=tuple(dets), cloud=cloud)

    def move_to(self, action: MoveViewpoint) -> bool:
        goal = np.asarray(action.goal.position, dtype=np.float64)
        clipped_goal = np.clip(goal, self.scene.reach_min, self.scene.reach_max)
        clipped = bool(np.any(np.abs(clipped_goal - goal) > 1e-6))
        quat = np.asarray(action.goal.orientation, dtype=np.float64)
        quat = quat / np.linalg.norm(quat)
        path = self.world.motion.plan(self.position, clipped_goal)
        if path is None:
            self.failed_moves += 1
            self.records.append(StepRecord("move", self.camera_pose(), clipped=clipped, failed=True))
            return False
        angle = geo.rotation_angle(self.orientation, quat)
        self.motion_time_s += path.length_m / self.scene.linear_speed + angle / self.scene.angular_speed
        self.path_length_m += path.length_m
        self.position = clipped_goal
        self.orientation = tuple(float(x) for x in quat)
        self.trajectory.append(self.camera_pose().as_array())
        self.driven.extend(path.points[1:])
        self.records.append(StepRecord("move", self.camera_pose(), clipped=clipped, path=path.points))
        self.clipped_moves += int(clipped)
        return True

    def signal_find(self, action: Find) -> list[str]:
        vis = self.world.visible(self.position, self.orientation)
        confirmed = []
        for i in action.object_ids:
            if not vis.get(i, False):
                self.false_find_reasons["not_visible"] += 1
            elif not self.world.location_matches(i, action.locations.get(i)):
                self.false_find_reasons["wrong_location"] += 1
            else:
                confirmed.append(i)
        self.false_finds += len(action.object_ids) - len(confirmed)
        for i in confirmed:
            if i not in self.found:
                self.found.append(i)
        self.records.append(StepRecord("find", self.camera_pose(), found=tuple(confirmed)))
        return confirmed

    def stop(self) -> None:
        self.stopped = True

    # ------------------------------------------------------------------ helpers
    def _detection(self, oid: str, center: np.ndarray, k: int) -> Detection:
        if not self.scene.detector.boxes:
            return Detection(label=oid, score=1.0)
        size = tuple(float(s) for s in self.scene.objects[k].size)
        return Detection(label=oid, score=1.0, box=Box3D(Pose(tuple(float(x) for x in center)), size))

    def _random_point_in_view(self) -> np.ndarray:
        cam = self.scene.camera
        th = np.tan(np.radians(cam.fov_deg) / 2)
        depth = self.rng.uniform(cam.near, cam.far)
        local = np.array([depth, self.rng.uniform(-th, th) * depth, self.rng.uniform(-th, th) / cam.aspect * depth])
        return self.position + geo.quat_to_matrix(self.orientation) @ local
