"""Warnings about likely robot-adapter mistakes (frames, units, reach), from the agent's data.

Each warning is one string ``"<code>: <message>"``: ``code`` is a stable
identifier (:data:`CODES`, documented in docs/robot-adapter.md), the message
says what was seen and the likely cause. The server returns them on the wire;
nothing here changes an agent. numpy only (no grpc, no protobuf).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from genmos.octree._checks import quat_to_matrix
from genmos.octree.camera import FrustumCamera
from genmos.octree.region import SearchRegion

CODES = {
    "cloud_outside_region": "most points of a cloud lie outside the search region (units? frame?)",
    "camera_rolled": "the camera pose is rolled about its view axis (its +z does not point up)",
    "camera_sees_no_region": "the camera's frustum contains none of the search region",
    "camera_faces_away": "the cloud's points near the camera lie behind it",
    "detection_outside_frustum": "a box detection lies outside the frustum of the reported camera pose",
    "view_graph_small": "the view graph has fewer nodes than num_nodes asks for",
    "no_view_positions": "no candidate view position is usable: the search cannot move",
    "robot_not_free": "the camera position is outside the region or inside an inflated obstacle",
    "graph_degree": "the view graph's degree bounds could not be met",
    "nodes_unreachable": "nodes are marked unreachable after aborted moves",
    "all_nodes_unreachable": "every view graph node but the robot's is unreachable: the search cannot move",
}
# warnings that say the search cannot progress (SearchLoop stops when they repeat)
BLOCKING = frozenset({"no_view_positions", "all_nodes_unreachable"})

_FRAME_HINT = (
    "the usual cause is a frame mistake: a camera pose in the optical convention (z forward; "
    "convert with genmos.client.geometry.optical_to_camera), a (w, x, y, z) quaternion (GenMOS "
    "takes (x, y, z, w): quat_wxyz_to_xyzw), or a box in the camera frame instead of the world frame"
)
_ROLL_DEG = 60.0  # |roll| above this is warned about
_MIN_NEAR_POINTS = 200  # points near the camera needed before "faces away" is judged
_FACING_FRACTION = 0.05


def warning(code: str, message: str) -> str:
    """``"<code>: <message>"``; ``code`` must be one of :data:`CODES`."""
    if code not in CODES:
        raise ValueError(f"unknown warning code {code!r}")
    return f"{code}: {message}"


def code_of(w: str) -> str:
    """The code of a warning string (the text before the first colon)."""
    return w.split(":", 1)[0]


def _fmt(v) -> str:
    return "(" + ", ".join(f"{float(x):.3g}" for x in np.asarray(v).reshape(-1)) + ")"


def points_inside(region: SearchRegion, cloud: np.ndarray) -> int:
    """Number of the (N, 3) world points that fall in the search space G*."""
    return int(region.world_to_grid(cloud)[1].sum())


def cloud_warnings(region: SearchRegion, cloud: np.ndarray, num_inside: int) -> list[str]:
    """``cloud_outside_region`` when fewer than half of ``cloud``'s points are inside G*, with the
    cloud's extent and a unit hint: millimetres / centimetres when scaling by 1/1000 or 1/100 would
    put most points inside (and still span a tenth of the region), or millimetres when the cloud
    spans over 100x the region's largest side."""
    n = int(cloud.shape[0])
    if n == 0 or num_inside >= 0.5 * n:
        return []
    lo, hi = cloud.min(axis=0), cloud.max(axis=0)
    hint = ""
    extent = float((hi - lo).max())
    for scale, unit in ((1e-2, "centimetres"), (1e-3, "millimetres")):  # least shrinking first
        if extent * scale < 0.1 * float(region.region_size.min()):
            continue  # scaled, the cloud would shrink to a dot: not a unit mistake
        k = points_inside(region, cloud.astype(np.float64) * scale)
        if k >= 0.5 * n and k > 2 * num_inside:
            hint = (f" Scaled by {scale:g}, {100.0 * k / n:.0f}% would be inside: the cloud is probably in "
                    f"{unit}; send metres.")
            break
    ratio = extent / float(region.region_size.max())
    if not hint and ratio >= 100:
        hint = (f" It spans {extent:.4g} units, {ratio:.0f}x the region's largest side: millimetres? (GenMOS "
                "takes metres: divide by 1000 before transforming to the world frame.)")
    if not hint:
        hint = (" Units? (GenMOS takes metres.) Frame? (points must be in the world frame, z up: apply "
                "world_tform_camera to a camera-frame cloud.) Or the region's center/size miss the scene"
                " (expected only if the cloud is a map larger than the region).")
    return [warning(
        "cloud_outside_region",
        f"only {num_inside} of {n} points ({100.0 * num_inside / n:.1f}%) lie inside the search region "
        f"(center {_fmt(region.center)}, size {_fmt(region.region_size)} m); the cloud spans "
        f"{_fmt(lo)} to {_fmt(hi)}.{hint}",
    )]


def roll_deg(pose7) -> float | None:
    """Roll of a camera pose about its +x view axis, degrees in (-180, 180] (the X angle of the
    intrinsic Z-Y-X decomposition, right-handed about +x); 0 = its +z points as far up as possible.
    None when the camera looks (nearly) straight up or down."""
    R = quat_to_matrix(np.asarray(pose7, dtype=np.float64)[3:])
    f, left, up = R[:, 0], R[:, 1], R[:, 2]
    if abs(f[2]) > 0.95:
        return None
    return float(np.degrees(np.arctan2(left[2], up[2])))


def camera_warnings(region: SearchRegion, camera: FrustumCamera, pose7, what: str = "camera_pose") -> list[str]:
    """``camera_rolled`` (|roll| > 60 deg) and ``camera_sees_no_region`` (the frustum, no
    occlusion, holds no cell of G*) for the camera pose ``pose7``."""
    out = []
    p = np.asarray(pose7, dtype=np.float64)
    roll = roll_deg(p)
    if roll is not None and abs(roll) > _ROLL_DEG:
        side = "points down" if abs(roll) > 135 else "points sideways"
        out.append(warning(
            "camera_rolled",
            f"{what} is rolled {roll:.0f} deg about its view axis (its +z axis {side}); GenMOS cameras look "
            "along +x with +z up (roll 0). An optical-frame pose (z forward, y down) reads as roll 90 deg, a "
            f"level (w, x, y, z) quaternion as roll 180 deg: {_FRAME_HINT}.",
        ))
    if camera.frustum_keys(region, p).shape[0] == 0:
        f = quat_to_matrix(p[3:])[:, 0]
        out.append(warning(
            "camera_sees_no_region",
            f"{what} at {_fmt(p[:3])} looking along {_fmt(f)} sees none of the search region (center "
            f"{_fmt(region.center)}, size {_fmt(region.region_size)} m, camera {camera.near:g}-{camera.far:g} m,"
            f" fov {camera.fov_deg:g} deg horizontal); observations there carry no information. Unless the "
            f"camera really looks away, {_FRAME_HINT}.",
        ))
    return out


def facing_warnings(camera: FrustumCamera, pose7, cloud: np.ndarray, what: str = "camera_pose") -> list[str]:
    """``camera_faces_away``: of the cloud's points within ``camera.far`` of the camera (at least
    200 of them), fewer than 5% lie in front of it (a depth camera's own cloud lies in front)."""
    p = np.asarray(pose7, dtype=np.float64)
    d = cloud.astype(np.float64) - p[:3]
    near = (d * d).sum(axis=1) <= camera.far * camera.far
    m = int(near.sum())
    if m < _MIN_NEAR_POINTS:
        return []
    f = quat_to_matrix(p[3:])[:, 0]
    ahead = int(((d[near] @ f) > 0).sum())
    if ahead >= _FACING_FRACTION * m:
        return []
    return [warning(
        "camera_faces_away",
        f"of the {m} cloud points within {camera.far:g} m of {what}, only {ahead} lie in front of the camera "
        f"(its +x axis {_fmt(f)}): the camera looks away from what it sees. {_FRAME_HINT}.",
    )]


def detection_warnings(region: SearchRegion, cameras: dict, pose7, detections: Sequence) -> list[str]:
    """``detection_outside_frustum`` for each box detection (of an object in ``cameras``: id ->
    FrustumCamera) that overlaps no frustum cell of the camera at ``pose7``: such a detection is
    dropped by the update. Says where the box is relative to the frustum."""
    from genmos.octree.observation import box_overlap

    out = []
    p = np.asarray(pose7, dtype=np.float64)
    R = quat_to_matrix(p[3:])
    keys_of: dict = {}
    for d in detections:
        cam = cameras.get(d.label)
        if cam is None or not d.has_box:
            continue
        if cam not in keys_of:
            keys_of[cam] = cam.frustum_keys(region, p)
        if box_overlap(region, keys_of[cam], d).any():
            continue
        c = np.asarray(d.box_center, dtype=np.float64)
        Rb = np.eye(3) if d.box_quat is None else quat_to_matrix(d.box_quat)
        corners = c + (np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
                       * np.asarray(d.box_size, dtype=np.float64) / 2) @ Rb.T
        in_region = bool(region.world_to_grid(c[None])[1][0])
        if in_region and cam.in_frustum_camera((corners - p[:3]) @ R).any():
            out.append(warning(
                "detection_outside_frustum",
                f"the box detection of {d.label!r} at {_fmt(c)} only grazes the frustum's edge (no frustum cell "
                "centre lies in the box), so it was dropped; a partly visible object at the image border does "
                "this. If it happens often, check that fov_deg (horizontal), aspect, near and far match the "
                "real camera.",
            ))
            continue
        q = (c - p[:3]) @ R  # camera coordinates: x forward, y left, z up
        dist = float(np.linalg.norm(q))
        off = float(np.degrees(np.arccos(np.clip(q[0] / dist, -1, 1)))) if dist > 1e-9 else 0.0
        half_h = float(np.degrees(np.arctan(cam.tan_h)))
        half_v = float(np.degrees(np.arctan(cam.tan_v)))
        if dist <= 1e-9:
            where = "at the camera position"
        elif q[0] <= 0:
            where = f"behind the camera ({off:.0f} deg off its view axis)"
        elif q[0] > cam.far:
            where = f"{q[0] - cam.far:.2f} m beyond the far plane ({cam.far:g} m)"
        elif q[0] < cam.near:
            where = f"{cam.near - q[0]:.2f} m short of the near plane ({cam.near:g} m)"
        elif not in_region:
            where = "in front of the camera but outside the search region"
        else:
            yaw = float(np.degrees(np.arctan2(q[1], q[0])))
            pitch = float(np.degrees(np.arctan2(q[2], q[0])))
            where = (f"{yaw:.0f} deg left / {pitch:.0f} deg up of the view axis (the frustum's half-angles "
                     f"are {half_h:.0f} deg horizontal, {half_v:.0f} deg vertical)")
        out.append(warning(
            "detection_outside_frustum",
            f"the box detection of {d.label!r} at {_fmt(c)} ({dist:.2f} m away) is {where} of the camera pose "
            f"reported with it, so it was dropped; {_FRAME_HINT}.",
        ))
    return out


def graph_warnings(graph, unreachable: Sequence[int], robot_node: int) -> list[str]:
    """The view graph's notes (already ``code: message``) and the unreachable-node state.

    ``unreachable``: the nodes marked after aborted moves.
    """
    out = list(graph.notes)
    marked = sorted(n for n in unreachable if n != robot_node)
    if marked:
        others = graph.num_nodes - 1
        where = ", ".join(f"{n} at {_fmt(graph.positions_world[n])}" for n in marked[:5])
        if len(marked) >= others:
            out.append(warning(
                "all_nodes_unreachable",
                f"every view graph node but the robot's ({others}) is marked unreachable after aborted moves "
                f"(nodes {where}); the planner can only look again from here until the graph is resampled or "
                "the occupancy there changes. Check the reach box (view_graph.reach_min / reach_max) against "
                "where the robot can really go.",
            ))
        else:
            out.append(warning(
                "nodes_unreachable",
                f"{len(marked)} node(s) marked unreachable after an aborted move and avoided until the graph is "
                f"resampled or the occupancy there changes: {where}.",
            ))
    return out


# --- per request, from a SearchAgent (duck-typed: region, cameras, graph, ...) ------------------
def widest_camera(agent) -> FrustumCamera:
    """The agent's camera reaching farthest (the one the pose checks use)."""
    return max(agent.cameras.values(), key=lambda c: (c.far, c.fov_deg))


def region_update_warnings(agent, cloud: np.ndarray, num_inside: int, pose7=None) -> list[str]:
    """Warnings for an UpdateSearchRegion: the cloud's units/frame, and the camera pose if given."""
    out = cloud_warnings(agent.region, cloud, num_inside)
    if pose7 is not None:
        cam = widest_camera(agent)
        out += camera_warnings(agent.region, cam, pose7)
        out += facing_warnings(cam, pose7, cloud)
    return out


def observation_warnings(agent, pose7, detections: Sequence, unfound: Sequence[str]) -> list[str]:
    """Warnings for a ProcessObservation: the camera pose, and box detections (of ``unfound``
    objects) outside the frustum."""
    out = camera_warnings(agent.region, widest_camera(agent), pose7)
    cams = {oid: agent.cameras[oid] for oid in unfound}
    return out + detection_warnings(agent.region, cams, pose7, detections)


def plan_warnings(agent) -> list[str]:
    """Warnings for a PlanAction (after planning): :func:`graph_warnings` of the agent's graph."""
    return graph_warnings(agent.graph, agent.unreachable_nodes, agent.robot_node)
