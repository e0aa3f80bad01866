"""The demo picture: top and side views of a scene, the agent's beliefs, view graph and camera path.

Pure matplotlib (Agg). Inputs are plain arrays and the client's result types,
so the picture shows what the server reported (GetObjectBeliefs,
GetRobotBelief) next to the scene's ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from genmos.sim import geometry as geo
from genmos.sim.scene import Scene

COLORS = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"]


@dataclass
class Snapshot:
    """What the agent believed at one moment: per object (centers (N, 3), edge m, probs (N,)), and its view graph."""

    title: str
    beliefs: dict[str, tuple[np.ndarray, float, np.ndarray]] = field(default_factory=dict)
    graph_nodes: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    graph_edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=int))
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))  # camera poses up to now
    path: np.ndarray | None = None  # (K, 3) positions the camera drove through (None: straight between poses)


def snapshot_from_client(client, robot_id: str, title: str, trajectory: np.ndarray,
                         path: np.ndarray | None = None) -> Snapshot:
    """Query GetObjectBeliefs (every nonzero ground voxel per object) and GetRobotBelief into a Snapshot."""
    beliefs = {oid: (np.asarray(b.centers, dtype=np.float64), float(b.edge_m), np.asarray(b.probs, dtype=np.float64))
               for oid, b in client.get_object_beliefs(robot_id).items()}
    rb = client.get_robot_belief(robot_id)
    return Snapshot(title, beliefs, np.asarray(rb.graph_nodes), np.asarray(rb.graph_edges), np.asarray(trajectory),
                    None if path is None else np.asarray(path))


def _view_axes(view: str) -> tuple[int, int, str, str]:
    return (0, 1, "x (m)", "y (m)") if view == "top" else (0, 2, "x (m)", "z (m)")


def _draw_scene(ax, scene: Scene, view: str) -> None:
    import matplotlib.patches as mpatches

    a, b, _, _ = _view_axes(view)
    rmin, rmax = scene.region_min, scene.region_max
    region_area = (rmax[a] - rmin[a]) * (rmax[b] - rmin[b])
    if scene.environment_cloud is not None:
        pts = scene.environment_cloud
        inside = ((pts >= rmin - 0.3) & (pts <= rmax + 0.3)).all(axis=1)
        pts = pts[inside]
        ax.scatter(pts[:, a], pts[:, b], s=0.6, c="#9a9a9a", alpha=0.35, linewidths=0, zorder=1)
    # higher boxes drawn later (on top) in the top view; nearer (smaller y) later in the side view
    obs = list(scene.obstacles)
    obs.sort(key=(lambda o: o.max[2]) if view == "top" else (lambda o: -o.min[1]))
    for o in obs:
        w, h = o.max[a] - o.min[a], o.max[b] - o.min[b]
        if view == "top" and w * h >= 0.8 * region_area:
            continue  # the floor would hide everything
        shade = 0.55 + 0.35 * (1 - np.clip(o.max[2] / max(rmax[2], 1e-6), 0, 1)) if view == "top" else 0.62
        ax.add_patch(mpatches.Rectangle((o.min[a], o.min[b]), w, h, facecolor=str(shade), edgecolor="0.3",
                                        linewidth=0.6, alpha=0.9 if view == "top" else 0.45, zorder=2))
    ax.add_patch(mpatches.Rectangle((rmin[a], rmin[b]), rmax[a] - rmin[a], rmax[b] - rmin[b], fill=False,
                                    linestyle="--", edgecolor="0.3", linewidth=1.0, zorder=2))
    pad = 0.1
    ax.set_xlim(rmin[a] - pad, rmax[a] + pad)
    ax.set_ylim(rmin[b] - pad, rmax[b] + pad)
    ax.set_aspect("equal")


def _draw_beliefs(ax, snap: Snapshot, ids: list[str], view: str) -> None:
    """Beliefs summed along the hidden axis, as one image: each object's marginal m_k (relative to
    its maximum) weighs its color, opacity ~ max_k (m_k / max m_k)^0.7; identical beliefs mix colors."""
    from matplotlib.colors import to_rgb

    a, b, _, _ = _view_axes(view)
    items = [(k, snap.beliefs[oid]) for k, oid in enumerate(ids)
             if oid in snap.beliefs and len(snap.beliefs[oid][2]) and snap.beliefs[oid][1] > 0]
    if not items:
        return
    edge = min(e for _, (_, e, _) in items)
    lo = np.min([c.min(axis=0) - e / 2 for _, (c, e, _) in items], axis=0)
    hi = np.max([c.max(axis=0) + e / 2 for _, (c, e, _) in items], axis=0)
    shape = (int(np.ceil((hi[b] - lo[b]) / edge - 1e-6)), int(np.ceil((hi[a] - lo[a]) / edge - 1e-6)))
    color_sum = np.zeros(shape + (3,))
    weight_sum = np.zeros(shape)
    alpha = np.zeros(shape)
    for k, (centers, e, probs) in items:
        ia = np.clip(np.floor((centers[:, a] - lo[a]) / edge).astype(int), 0, shape[1] - 1)
        ib = np.clip(np.floor((centers[:, b] - lo[b]) / edge).astype(int), 0, shape[0] - 1)
        grid = np.zeros(shape)
        np.add.at(grid, (ib, ia), probs)
        if grid.max() <= 0:
            continue
        w = (grid / grid.max()) ** 0.7
        color_sum += w[..., None] * np.asarray(to_rgb(COLORS[k % len(COLORS)]))
        weight_sum += w
        alpha = np.maximum(alpha, w)
    rgba = np.zeros(shape + (4,))
    rgba[..., :3] = color_sum / np.maximum(weight_sum, 1e-12)[..., None]
    rgba[..., 3] = 0.85 * alpha
    ax.imshow(rgba, origin="lower", interpolation="nearest", zorder=3,
              extent=(lo[a], lo[a] + shape[1] * edge, lo[b], lo[b] + shape[0] * edge))


def _draw_graph(ax, snap: Snapshot, view: str) -> None:
    a, b, _, _ = _view_axes(view)
    nodes = snap.graph_nodes
    if len(nodes) == 0:
        return
    for i, j in snap.graph_edges:
        if 0 <= i < len(nodes) and 0 <= j < len(nodes):
            ax.plot([nodes[i, a], nodes[j, a]], [nodes[i, b], nodes[j, b]], color="#555555", lw=0.7,
                    alpha=0.6, zorder=4)
    ax.scatter(nodes[:, a], nodes[:, b], s=22, facecolors="white", edgecolors="#333333", linewidths=0.9,
               zorder=5, label="view graph")


def _draw_path(ax, traj: np.ndarray, view: str, arrow_len: float, path: np.ndarray | None = None) -> None:
    a, b, _, _ = _view_axes(view)
    if len(traj) == 0:
        return
    line = traj if path is None or len(path) == 0 else path
    ax.plot(line[:, a], line[:, b], color="black", lw=1.4, zorder=6, label="camera path")
    fwd = np.array([geo.quat_to_matrix(p[3:]) @ [1.0, 0, 0] for p in traj])
    ax.quiver(traj[:, a], traj[:, b], fwd[:, a] * arrow_len, fwd[:, b] * arrow_len, angles="xy",
              scale_units="xy", scale=1, color="#ff9f1c", width=0.004, headwidth=4, zorder=7)
    ax.scatter(traj[:1, a], traj[:1, b], marker="o", s=60, c="black", zorder=8, label="start")
    labels: dict[tuple, list[str]] = {}
    for i, p in enumerate(traj[1:], start=1):  # one label per distinct position: "2,5,9"
        labels.setdefault((round(p[a], 2), round(p[b], 2)), []).append(str(i))
    for (x, y), steps in labels.items():
        txt = ",".join(steps) if len(steps) <= 4 else ",".join(steps[:3]) + ",…"
        ax.annotate(txt, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7, zorder=9,
                    bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.6})


def _draw_targets(ax, scene: Scene, positions: dict, found_at: dict[str, int] | None, view: str) -> None:
    import matplotlib.patches as mpatches

    a, b, _, _ = _view_axes(view)
    for k, ob in enumerate(scene.objects):
        c = np.asarray(positions[ob.id])
        col = COLORS[k % len(COLORS)]
        ax.add_patch(mpatches.Rectangle((c[a] - ob.size[a] / 2, c[b] - ob.size[b] / 2), ob.size[a], ob.size[b],
                                        fill=False, edgecolor=col, linewidth=1.8, zorder=9))
        if found_at is None:
            txt = ob.id
        elif ob.id in found_at:
            ax.plot([c[a]], [c[b]], marker="*", markersize=18, color=col, markeredgecolor="black",
                    markeredgewidth=0.8, linestyle="none", zorder=10)
            txt = f"{ob.id}: found (step {found_at[ob.id]})"
        else:
            txt = f"{ob.id}: not found"
        ax.annotate(txt, (c[a], c[b]), textcoords="offset points", xytext=(8, -12), fontsize=8, color=col,
                    fontweight="bold", zorder=10,
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": col, "alpha": 0.85, "lw": 0.6})


def draw_demo(path: str | Path, scene: Scene, positions: dict, snapshots: list[Snapshot],
              found_at: dict[str, int], summary: str) -> Path:
    """Write a figure with one row per snapshot (top view, side view) to ``path``; return the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.lines as mlines
    import matplotlib.patches as mpatches
    import matplotlib.pyplot as plt

    ids = scene.object_ids
    rows = len(snapshots)
    size = np.asarray(scene.region_size)
    fig_w = 15.0
    fig, axes = plt.subplots(rows, 2, figsize=(fig_w, rows * 6.0 + 0.8), squeeze=False,
                             gridspec_kw={"width_ratios": [1.0, 1.0]})
    arrow = 0.07 * float(max(size))
    for r, snap in enumerate(snapshots):
        last = r == rows - 1
        for c, view in enumerate(("top", "side")):
            ax = axes[r, c]
            _draw_scene(ax, scene, view)
            _draw_beliefs(ax, snap, ids, view)
            _draw_graph(ax, snap, view)
            _draw_path(ax, snap.trajectory, view, arrow, snap.path)
            _draw_targets(ax, scene, positions, found_at if last else None, view)
            _, _, xl, yl = _view_axes(view)
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
            ax.set_title(f"{snap.title} - {'top view' if view == 'top' else 'side view (looking along +y)'}",
                         fontsize=11)
            ax.grid(alpha=0.25, zorder=0)
    handles = [mpatches.Patch(color=COLORS[k % len(COLORS)], alpha=0.7, label=f"belief of {oid} (summed over depth)")
               for k, oid in enumerate(ids)]
    handles += [
        mpatches.Patch(facecolor="0.6", edgecolor="0.35", label="obstacles"),
        mlines.Line2D([], [], color="black", lw=1.4, label="camera path"),
        mlines.Line2D([], [], color="#ff9f1c", marker=">", lw=0, label="camera heading"),
        mlines.Line2D([], [], marker="o", color="#333333", markerfacecolor="white", lw=0.7, label="view graph"),
        mpatches.Patch(facecolor="none", edgecolor="black", label="target (true box)"),
        mlines.Line2D([], [], marker="*", color="black", markerfacecolor="#ffd166", lw=0, markersize=12,
                      label="target found"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 8), fontsize=9, frameon=False)
    fig.suptitle(summary, fontsize=13)
    fig.tight_layout(rect=(0, 0.6 / (rows * 6.0 + 0.8), 1, 1 - 0.5 / (rows * 6.0 + 0.8)))
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
