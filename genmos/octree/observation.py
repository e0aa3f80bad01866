"""From detections to per-object volumetric observations, and the belief update.

Thesis (GenMOS, "Detections to volumetric observation"): for each object,
visible frustum voxels that overlap a detected 3D box of that object get the
object's label; a label-only detection labels every visible voxel of the
frustum; every other visible voxel is FREE for that object; occluded voxels
carry no information. The update is the 3D-MOS octree belief update

    V(g) <- V(g) * alpha   for labeled voxels   (Pr(label i | object in g, visible))
    V(g) <- V(g) * beta    for free visible voxels (Pr(free | object in g, visible))

with every other voxel unchanged (its likelihood is the same for all g).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from genmos.errors import InvalidInputError, UnknownObjectError
from genmos.octree._checks import check_vec3, quat_to_matrix
from genmos.octree.belief import OctreeBelief
from genmos.octree.camera import FrustumCamera
from genmos.octree.occupancy import OccupancyOctree
from genmos.octree.region import SearchRegion


@dataclass(frozen=True)
class Detection:
    """One detection, world frame. No ``box_center`` = label-only (image-level) detection.

    ``box_center`` (3,) m, ``box_size`` (3,) edge lengths m (required with a
    center), ``box_quat`` (x, y, z, w) box orientation (None = axis-aligned in
    the world). ``score`` in [0, 1] is carried along, not used by the update.
    """

    label: str
    score: float = 1.0
    box_center: tuple | np.ndarray | None = None
    box_quat: tuple | np.ndarray | None = None
    box_size: tuple | np.ndarray | None = None

    @property
    def has_box(self) -> bool:
        return self.box_center is not None

    def validate(self) -> None:
        """Raise InvalidInputError / InvalidPoseError if the detection is malformed."""
        if not isinstance(self.label, str) or not self.label:
            raise InvalidInputError(
                f"detection label must be a non-empty string, got {self.label!r}"
            )
        if not (np.isfinite(self.score) and 0.0 <= self.score <= 1.0):
            raise InvalidInputError(f"detection score must be in [0, 1], got {self.score}")
        if self.box_center is None:
            if self.box_size is not None or self.box_quat is not None:
                raise InvalidInputError(
                    f"detection of {self.label!r} has a box size/orientation but no center"
                )
            return
        check_vec3(self.box_center, f"box center of {self.label!r}")
        if self.box_size is None:
            raise InvalidInputError(f"detection box of {self.label!r} needs a box_size")
        check_vec3(self.box_size, f"box size of {self.label!r}", positive=True)
        if self.box_quat is not None:
            quat_to_matrix(self.box_quat, f"box orientation of {self.label!r}")


@dataclass
class VolumetricObservation:
    """Per-object observation: the visible voxels ``keys`` (V, 3) int64 and which of them carry the label.

    ``labeled[i]`` True = voxel i labeled with the object, False = FREE for it.
    ``occluded`` (U, 3): frustum voxels hidden by occupied voxels (no information).
    """

    keys: np.ndarray
    labeled: np.ndarray
    occluded: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))

    @property
    def num_visible(self) -> int:
        return int(self.keys.shape[0])

    @property
    def num_labeled(self) -> int:
        return int(self.labeled.sum())


def box_overlap(region: SearchRegion, keys: np.ndarray, det: Detection) -> np.ndarray:
    """bool (N,): does the ground voxel at each key overlap the detection's (possibly rotated) box.

    Exact separating-axis test (the 3 grid axes, the 3 box axes and their 9
    cross products); voxels that merely touch the box (zero-volume contact) do not overlap.
    """
    if keys.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    Rb = np.eye(3) if det.box_quat is None else quat_to_matrix(det.box_quat)
    A = region.R.T @ Rb  # box axes in the grid frame (columns)
    half = np.asarray(det.box_size, dtype=np.float64) / 2.0 / region.res  # cells
    c = region.world_to_grid_coords(np.asarray(det.box_center, dtype=np.float64)[None])[0]
    d = keys + 0.5 - c  # voxel center minus box center, grid frame
    h = 0.5 - 1e-9  # voxel half edge, cells; shrunk so that touching faces do not overlap
    axes = [np.eye(3)[e] for e in range(3)] + [A[:, i] for i in range(3)]
    for e in range(3):
        for i in range(3):
            ax = np.cross(np.eye(3)[e], A[:, i])
            n = np.linalg.norm(ax)
            if n > 1e-9:  # parallel edges give no new axis
                axes.append(ax / n)
    L = np.array(axes).T  # (3, M) unit axes
    r_box = np.abs(A.T @ L).T @ half  # (M,) box radius along each axis
    r_vox = h * np.abs(L).sum(axis=0)  # (M,) voxel radius
    return (np.abs(d @ L) < r_box + r_vox).all(axis=1)


def build_observations(
    region: SearchRegion,
    occupancy: OccupancyOctree | None,
    cameras: Mapping[str, FrustumCamera],
    pose7,
    detections: Iterable[Detection],
    occlusion: bool = True,
) -> dict[str, VolumetricObservation]:
    """One VolumetricObservation per object id in ``cameras`` (the object's detector camera).

    Visibility is computed once per distinct camera. A label-only detection labels
    every visible voxel; a box detection labels the visible voxels its box overlaps
    and also the frustum voxels it overlaps that the occupancy calls occluded (the
    detection itself shows they were seen). Raises UnknownObjectError
    (label not in ``cameras``), InvalidInputError / InvalidPoseError before any work.
    """
    dets = list(detections)
    for d in dets:
        if not isinstance(d, Detection):
            raise InvalidInputError(f"detections must be Detection objects, got {type(d).__name__}")
        d.validate()
        if d.label not in cameras:
            raise UnknownObjectError(
                f"detection label {d.label!r} is not a searched object {sorted(cameras)}"
            )
    region.pose_world_to_grid(pose7)  # validates the pose
    seen: dict[FrustumCamera, tuple[np.ndarray, np.ndarray]] = {}
    out = {}
    for obj_id, cam in cameras.items():
        if cam not in seen:
            seen[cam] = cam.visible_keys(region, occupancy, pose7, occlusion=occlusion)
        vis, occ = seen[cam]
        labeled = np.zeros(vis.shape[0], dtype=bool)
        mine = [d for d in dets if d.label == obj_id]
        if any(not d.has_box for d in mine):
            labeled[:] = True
        else:
            # A box detection proves a line of sight to the box: the frustum voxels it overlaps are
            # labeled even where the occupancy model calls them occluded (partly hidden objects).
            seen_occ = np.zeros(occ.shape[0], dtype=bool)
            for d in mine:
                labeled |= box_overlap(region, vis, d)
                seen_occ |= box_overlap(region, occ, d)
            if seen_occ.any():
                vis = np.concatenate([vis, occ[seen_occ]])
                labeled = np.concatenate([labeled, np.ones(int(seen_occ.sum()), dtype=bool)])
                occ = occ[~seen_occ]
        out[obj_id] = VolumetricObservation(keys=vis, labeled=labeled, occluded=occ)
    return out


def apply_observation(
    belief: OctreeBelief, obs: VolumetricObservation, alpha: float, beta: float
) -> None:
    """Belief update V(g) *= alpha (labeled) or beta (free visible); other voxels unchanged.

    Raises InvalidInputError for non-finite or negative alpha/beta, or if the
    update would zero the belief (then it is left unchanged).
    """
    for name, v in (("alpha", alpha), ("beta", beta)):
        if not (np.isfinite(v) and v >= 0):
            raise InvalidInputError(f"{name} must be a finite number >= 0, got {v}")
    if obs.keys.shape[0] != obs.labeled.shape[0]:
        raise InvalidInputError("observation keys and labeled flags differ in length")
    if obs.keys.shape[0] == 0:
        return
    belief.update(obs.keys, np.where(obs.labeled, float(alpha), float(beta)))
