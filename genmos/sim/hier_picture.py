"""Top-view picture of a hierarchical search: the scene, the 2D belief (as the server reports it in
GetObjectBeliefs), the global topological graph (GetRobotBelief), the local regions visited (the
Stay actions the client received), the path driven and the true targets. Matplotlib (Agg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from genmos.sim.picture import COLORS, _draw_scene
from genmos.sim.scene import Scene


def draw_hierarchical(path: str | Path, scene: Scene, positions: dict, beliefs: dict, graph_nodes: np.ndarray,
                      graph_edges: np.ndarray, local_regions: list, driven: np.ndarray, found: list,
                      title: str = "") -> Path:
    """Write the PNG to ``path``. ``beliefs``: {id: (centers (N, 3), edge m, probs (N,))} (2D cells);
    ``local_regions``: [(center (3,), size (3,))]; ``driven``: (K, 3) positions of the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.patches as mpatches
    import matplotlib.pyplot as plt

    w, h = scene.region_size[0], scene.region_size[1]
    fig, ax = plt.subplots(figsize=(min(16, 2 + w * 0.6), min(12, 1.5 + h * 0.6)), dpi=110)
    cells, weights, edge = [], [], 0.3
    for centers, e, probs in beliefs.values():
        edge = float(e)
        cells.append(np.floor(np.asarray(centers, dtype=float).reshape(-1, 3)[:, :2] / edge).astype(int))
        weights.append(np.asarray(probs, dtype=float))
    if cells and sum(len(c) for c in cells):
        ij = np.concatenate(cells)
        lo = ij.min(axis=0)
        grid = np.zeros(tuple(ij.max(axis=0) - lo + 1))
        np.add.at(grid, tuple((ij - lo).T), np.concatenate(weights))
        ax.imshow(grid.T, origin="lower", cmap="Oranges", interpolation="nearest", zorder=0,
                  extent=(lo[0] * edge, (lo[0] + grid.shape[0]) * edge, lo[1] * edge, (lo[1] + grid.shape[1]) * edge))
    _draw_scene(ax, scene, "top")
    for c, s in local_regions:
        ax.add_patch(mpatches.Rectangle((c[0] - s[0] / 2, c[1] - s[1] / 2), s[0], s[1], fill=False,
                                        ec="#2ca02c", lw=1.5, ls="--", zorder=5))
    g = np.asarray(graph_nodes).reshape(-1, 3)
    for a, b in np.asarray(graph_edges, dtype=int).reshape(-1, 2):
        ax.plot([g[a, 0], g[b, 0]], [g[a, 1], g[b, 1]], color="#1f77b4", lw=0.8, alpha=0.7, zorder=6)
    if len(g):
        ax.scatter(g[:, 0], g[:, 1], s=28, c="#1f77b4", zorder=7, label="global places")
    d = np.asarray(driven).reshape(-1, 3)
    if len(d):
        ax.plot(d[:, 0], d[:, 1], color="#444444", lw=0.8, zorder=8, label="path driven")
        ax.scatter(d[:1, 0], d[:1, 1], marker="^", s=60, c="k", zorder=9, label="start")
    for k, (oid, p) in enumerate(positions.items()):
        ax.scatter([p[0]], [p[1]], marker="*", s=160, c=COLORS[k % len(COLORS)], edgecolors="k", zorder=10,
                   label=f"{oid} ({'found' if oid in found else 'not found'})")
    ax.add_patch(mpatches.Rectangle((0, 0), 0, 0, fill=False, ec="#2ca02c", ls="--", label="local regions"))
    ax.set_xlim(scene.region_min[0] - 0.2, scene.region_max[0] + 0.2)
    ax.set_ylim(scene.region_min[1] - 0.2, scene.region_max[1] + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{scene.name}: 2D belief (orange), global graph, local regions")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
