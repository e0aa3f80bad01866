"""What one agent's Rerun recording holds, and the code that writes it (run on the writer thread).

Every row is on two timelines: ``step`` (the agent's planned actions so far:
0 is the region and the first observation, step k is the k-th PlanAction and
the ProcessObservation that reports it) and ``wall_time`` (when the server
handled the call). Entity paths (world frame, metres, z up):

======================================  =========================================================
``world/region``                        the search region box (static)
``world/cloud``                         received point cloud, subsampled to ``max_points``
``world/occupancy``                     occupied (surface) cells, one box per cell
``world/belief/<object>``               the belief's ``top_k`` cells: boxes coloured by probability,
                                        the probabilities themselves as the ``prob`` component
``belief/<object>/top_mass``            their summed probability (scalar)
``world/view_graph/nodes`` ``/edges``   the view-position graph, when it is (re)sampled
``world/camera``                        camera pose (Transform3D) + frustum (Pinhole, +x forward),
                                        one per step
``world/camera_path``                   the camera positions so far
``world/detections/<object>``           3D box detections of the step (cleared every step)
``world/plan/goal`` ``world/plan/find`` the planned move's goal, a planned Find's locations
``world/found/<object>``                where a target was confirmed found, at its step
``planner/num_sims`` ``max_depth``      the planner's stats per PlanAction (scalars);
``planner/planning_time_s``             ``planning_time_s`` is the planner's own time
``search/num_found``                    targets found so far (scalar)
``events``                              text log: label-only detections, Finds with their outcome
``truth/objects/<object>``              simulated searches: true target boxes (static)
``truth/obstacles``                     simulated searches: the scene's obstacle boxes (static)
======================================  =========================================================
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

_log = logging.getLogger("genmos.record")

# probability -> colour: a perceptually ordered ramp (dark blue -> teal -> yellow)
_RAMP = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=np.float64)


def prob_colors(probs: np.ndarray) -> np.ndarray:
    """(N, 4) uint8 RGBA for probabilities: colour and opacity grow with p / max(p)."""
    p = np.asarray(probs, dtype=np.float64)
    if p.size == 0:
        return np.zeros((0, 4), dtype=np.uint8)
    t = p / max(float(p.max()), 1e-300)
    x = np.linspace(0.0, 1.0, len(_RAMP))
    rgb = np.stack([np.interp(t, x, _RAMP[:, c]) for c in range(3)], axis=1)
    alpha = 10.0 + 245.0 * t  # the many near-zero cells stay faint
    return np.concatenate([rgb, alpha[:, None]], axis=1).astype(np.uint8)


def top_cells(values: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(keys (m, 3), probs (m,)) of the m = min(k, #nonzero) largest cells of a dense (S, S, S)
    belief, descending, ties by lower linear index (the order of ``OctreeBelief.top_k``)."""
    flat = values.ravel()
    total = float(flat.sum())
    nz = np.flatnonzero(flat)
    if k < nz.size:  # all above the k-th largest value, then the lowest-index cells equal to it
        v = flat[nz]
        kth = -np.partition(-v, k - 1)[k - 1] if k > 0 else np.inf
        above = nz[v > kth]
        nz = np.concatenate([above, nz[v == kth][: max(k - above.size, 0)]])
    lin = nz[np.lexsort((nz, -flat[nz]))]
    keys = np.stack(np.unravel_index(lin, values.shape), axis=1)
    return keys, flat[lin] / total


def default_blueprint(region):
    """The viewer layout of a search: a 3D view of ``world/`` and ``truth/`` looking at the region
    from a corner above, the planner and belief scalars, the event log; the ``step`` timeline,
    following the latest step (live) / showing the last one (a file)."""
    import rerun.blueprint as rrb

    half = 0.5 * np.minimum(region.region_size, region.octree_size * region.res)
    corner = region.center + region.R @ (half * np.array([-1.6, -1.3, 1.7]))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="search", origin="/", contents=["+ /world/**", "+ /truth/**"],
                              eye_controls=rrb.EyeControls3D(position=corner, look_target=region.center,
                                                             eye_up=[0.0, 0.0, 1.0])),
            rrb.Vertical(
                rrb.TimeSeriesView(name="planner", origin="/planner"),
                rrb.TimeSeriesView(name="belief mass in the logged cells", origin="/belief"),
                rrb.TimeSeriesView(name="targets found", origin="/search"),
                rrb.TextLogView(name="events", origin="/events"),
            ),
            column_shares=[3, 1],
        ),
        rrb.TimePanel(timeline="step", play_state="following"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


@dataclass
class CameraSpec:
    """Frustum drawn at ``world/camera``: horizontal FOV, width/height, range (m)."""

    fov_deg: float
    aspect: float
    far: float


@dataclass
class AgentLog:
    """One agent's recording. Created by the Recorder on the RPC thread; every ``write_*`` runs
    on the writer thread, in submission order, and calls ``gate()`` before it builds each
    archetype (the Recorder's gate holds the writer while a PlanAction plans). ``step`` and
    ``found`` are advanced by the Recorder's hooks (under the agent's lock)."""

    robot_id: str
    path: Path | None
    view_url: str | None
    top_k: int
    max_points: int
    step: int = 0
    found: set = field(default_factory=set)
    graph_key: object = None
    occupancy_version: int = -1
    rec: object = None
    _camera_path: list = field(default_factory=list)
    _region: object = None  # genmos.octree SearchRegion (immutable)
    gate: Callable[[], None] = lambda: None  # called before building each archetype: waits while a plan runs

    # --- stream --------------------------------------------------------------------
    def open(self, recording_id: str) -> None:
        import rerun as rr

        rec = rr.RecordingStream("genmos", recording_id=recording_id)
        sinks = []
        if self.path is not None:
            sinks.append(rr.FileSink(str(self.path)))
        if self.view_url is not None:
            sinks.append(rr.GrpcSink(self.view_url))
        rec.set_sinks(*sinks)
        rec.send_recording_name(f"GenMOS search: {self.robot_id}")
        self.rec = rec

    def close(self) -> None:
        """Flush and close the sinks. A viewer that cannot be reached (``view_url``) makes the
        flush fail after a few seconds; the file is still completed, and the failure logged."""
        if self.rec is None:
            return
        rec, self.rec = self.rec, None
        try:
            rec.flush(timeout_sec=2.0)  # disconnect() still writes out whatever is left
        except Exception as e:  # noqa: BLE001 - e.g. the gRPC sink never connected
            _log.warning("recording of %s: flush failed (%s); the file is still written", self.robot_id, e)
        finally:
            rec.disconnect()

    def _at(self, step: int, wall_s: float) -> None:
        self.rec.set_time("step", sequence=int(step))
        self.rec.set_time("wall_time", timestamp=float(wall_s))

    # --- writers (writer thread) -------------------------------------------------------
    def write_region(self, step, wall_s, region, camera, occupied, cloud) -> None:
        """``region`` and ``camera`` only for a new agent; ``occupied`` (S, S, S) bool when it changed."""
        import rerun as rr

        rec = self.rec
        if region is not None:  # the agent was just created
            half = 0.5 * np.minimum(region.region_size, region.octree_size * region.res)
            self.gate()
            rec.log("world/region", rr.Boxes3D(centers=[region.center], half_sizes=[half],
                                               quaternions=[rr.Quaternion(xyzw=region.rotation)],
                                               colors=[(200, 200, 200)], labels=["search region"],
                                               fill_mode="majorwireframe", radii=[0.005]), static=True)
            self._region = region
            rec.send_blueprint(default_blueprint(region))
            h = 100.0  # the frustum's image size is nominal; the FOV and range are the detector's
            w = h * camera.aspect
            focal = 0.5 * w / math.tan(math.radians(camera.fov_deg) / 2.0)
            self.gate()
            rec.log("world/camera", rr.Pinhole(focal_length=focal, width=w, height=h,
                                               camera_xyz=rr.ViewCoordinates.FLU, image_plane_distance=camera.far),
                    static=True)
        self._at(step, wall_s)
        if cloud is not None and len(cloud):
            stride = max(1, math.ceil(len(cloud) / self.max_points))
            pts = np.asarray(cloud[::stride], dtype=np.float32)
            self.gate()
            rec.log("world/cloud", rr.Points3D(pts, radii=[0.01], colors=[(150, 150, 160)]))
        if occupied is not None:
            self.gate()
            keys = np.argwhere(occupied)
            centers = self._region.grid_to_world(keys) if len(keys) else np.zeros((0, 3))
            h = 0.5 * self._region.res
            self.gate()
            rec.log("world/occupancy", rr.Boxes3D(centers=centers, half_sizes=[(h, h, h)],
                                                  quaternions=[rr.Quaternion(xyzw=self._region.rotation)],
                                                  colors=[(120, 120, 130, 60)], fill_mode="solid"))

    def write_observation(self, step, wall_s, pose7, detections, beliefs, newly_found, find) -> None:
        """``beliefs``: object id -> dense (S, S, S) values; ``newly_found``: id -> world location;
        ``find``: (declared ids, confirmed ids) when the step's action was a Find, else None."""
        import rerun as rr

        rec = self.rec
        self._at(step, wall_s)
        pose7 = np.asarray(pose7, dtype=np.float64)
        self.gate()
        rec.log("world/camera", rr.Transform3D(translation=pose7[:3], quaternion=rr.Quaternion(xyzw=pose7[3:])))
        self._camera_path.append(pose7[:3].copy())
        self.gate()
        rec.log("world/camera_path", rr.LineStrips3D([np.array(self._camera_path)], colors=[(255, 140, 0)]))
        self.gate()
        rec.log("world/detections", rr.Clear(recursive=True))
        for d in detections:
            if d.has_box:
                size = np.asarray(d.box_size, dtype=np.float64)
                quat = [0.0, 0.0, 0.0, 1.0] if d.box_quat is None else d.box_quat
                self.gate()
                rec.log(f"world/detections/{d.label}",
                        rr.Boxes3D(centers=[d.box_center], half_sizes=[0.5 * size], quaternions=[rr.Quaternion(xyzw=quat)],
                                   colors=[(255, 60, 60)], labels=[f"{d.label} {d.score:.2f}"]))
            else:
                self.gate()
                rec.log("events", rr.TextLog(f"step {step}: label-only detection of {d.label} (score {d.score:.2f})",
                                             level="INFO"))
        region = self._region
        for oid, values in beliefs.items():
            self.gate()
            keys, probs = top_cells(values, self.top_k)
            centers = region.grid_to_world(keys) if len(keys) else np.zeros((0, 3))
            h = 0.5 * region.res
            self.gate()
            rec.log(f"world/belief/{oid}",
                    rr.Boxes3D(centers=centers, half_sizes=[(h, h, h)], colors=prob_colors(probs), fill_mode="solid",
                               quaternions=[rr.Quaternion(xyzw=region.rotation)]),
                    rr.AnyValues(prob=probs))
            self.gate()
            rec.log(f"belief/{oid}/top_mass", rr.Scalars(float(probs.sum())))
        if find is not None:
            declared, confirmed = find
            wrong = [i for i in declared if i not in confirmed]
            text = f"step {step}: Find {list(declared)} -> confirmed {list(confirmed)}"
            self.gate()
            rec.log("events", rr.TextLog(text + (f", wrong {wrong}" if wrong else ""), level="WARN" if wrong else "INFO"))
        for oid, loc in newly_found.items():
            self.gate()
            rec.log(f"world/found/{oid}", rr.Points3D([loc], radii=[0.05], colors=[(40, 220, 40)],
                                                      labels=[f"{oid} found (step {step})"]))
        if newly_found:
            self.gate()
            rec.log("events", rr.TextLog(f"step {step}: found {sorted(newly_found)}", level="INFO"))
        self.gate()
        rec.log("search/num_found", rr.Scalars(float(len(self.found))))

    def write_plan(self, step, wall_s, kind, goal_pose7, find_locations, stats, rpc_s, graph) -> None:
        """``kind`` "move" (``goal_pose7``) or "find" (``find_locations`` id -> world point);
        ``graph``: (node positions (N, 3), edges (E, 2)) when it was (re)sampled, else None."""
        import rerun as rr

        rec = self.rec
        self._at(step, wall_s)
        if graph is not None:
            nodes, edges = graph
            self.gate()
            rec.log("world/view_graph/nodes", rr.Points3D(nodes, radii=[0.03], colors=[(80, 160, 255)],
                                                          labels=[str(i) for i in range(len(nodes))]))
            self.gate()
            rec.log("world/view_graph/edges", rr.LineStrips3D(nodes[edges] if len(edges) else np.zeros((0, 2, 3)),
                                                              colors=[(80, 160, 255, 120)], radii=[0.005]))
        if kind == "move":
            self.gate()
            rec.log("world/plan/find", rr.Clear(recursive=False))
            self.gate()
            rec.log("world/plan/goal", rr.Points3D([goal_pose7[:3]], radii=[0.04], colors=[(255, 200, 0)],
                                                   labels=[f"goal (step {step})"]))
        else:
            ids = list(find_locations)
            self.gate()
            rec.log("world/plan/goal", rr.Clear(recursive=False))
            self.gate()
            rec.log("world/plan/find", rr.Points3D([find_locations[i] for i in ids], radii=[0.05],
                                                   colors=[(255, 0, 200)], labels=[f"Find {i}" for i in ids]))
            self.gate()
            rec.log("events", rr.TextLog(f"step {step}: planned Find {ids}", level="INFO"))
        self.gate()
        rec.log("planner/num_sims", rr.Scalars(float(stats.get("num_sims", 0))))
        self.gate()
        rec.log("planner/max_depth", rr.Scalars(float(stats.get("max_depth", 0))))
        self.gate()
        rec.log("planner/planning_time_s", rr.Scalars(float(stats.get("planning_time_s", rpc_s))))

    def write_truth(self, objects: dict, obstacles) -> None:
        """``objects``: id -> (center (3,), size (3,)); ``obstacles``: (mins (M, 3), maxs (M, 3)) or None."""
        import rerun as rr

        rec = self.rec
        for oid, (center, size) in objects.items():
            self.gate()
            rec.log(f"truth/objects/{oid}", rr.Boxes3D(centers=[center], half_sizes=[0.5 * np.asarray(size)],
                                                       colors=[(0, 255, 255)], labels=[f"{oid} (truth)"]), static=True)
        if obstacles is not None and len(obstacles[0]):
            lo, hi = (np.asarray(a, dtype=np.float64) for a in obstacles)
            self.gate()
            rec.log("truth/obstacles", rr.Boxes3D(centers=0.5 * (lo + hi), half_sizes=0.5 * (hi - lo),
                                                  colors=[(160, 120, 80)]), static=True)
