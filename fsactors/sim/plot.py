"""Plot a simulated run: cones, gates, stop zone, the planned path and the driven trajectory
coloured by speed (map frame, metres). Uses matplotlib's Agg backend (no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from fsactors.messages import ConeColor  # noqa: E402
from fsactors.sim.tracks import Track  # noqa: E402

CONE_STYLE = {
    ConeColor.BLUE: ("#1f4fd1", 12),
    ConeColor.YELLOW: ("#e8c400", 12),
    ConeColor.ORANGE: ("#ff8c00", 12),
    ConeColor.LARGE_ORANGE: ("#ff5a00", 30),
    ConeColor.UNKNOWN: ("#888888", 12),
}


def plot_run(
    track: Track,
    path_xy: np.ndarray | None,
    trajectory_xy: np.ndarray | None,
    speeds: np.ndarray | None,
    out_png: str | Path,
    title: str | None = None,
) -> Path:
    """Write a PNG of the run and return its path. ``path_xy`` (N,2) is the planned path,
    ``trajectory_xy`` (M,2) the driven base_link positions and ``speeds`` (M,) m/s their speeds
    (colour scale); any of the three may be None."""
    out = Path(out_png)
    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    try:
        if track.stop_zone is not None:
            ax.fill(track.stop_zone[:, 0], track.stop_zone[:, 1], color="#c8f0c8", zorder=0,
                    label="stop zone")
        ax.plot(track.centerline[:, 0], track.centerline[:, 1], ":", color="#aaaaaa", lw=0.8,
                label="centre line")
        for color, (rgb, size) in CONE_STYLE.items():
            pts = track.cones_of(color)
            if len(pts):
                ax.scatter(pts[:, 0], pts[:, 1], s=size, c=rgb, edgecolors="k", linewidths=0.3,
                           zorder=3)
        for i, (p1, p2) in enumerate(track.gates):
            ax.plot([p1[0], p2[0]], [p1[1], p2[1]], "-", color="#d00000", lw=2, zorder=2,
                    label="gates" if i == 0 else None)
        sx, sy, syaw = track.start_pose
        ax.arrow(sx, sy, 2 * np.cos(syaw), 2 * np.sin(syaw), width=0.25, color="k", zorder=4)
        if path_xy is not None and len(path_xy):
            p = np.asarray(path_xy, float)
            ax.plot(p[:, 0], p[:, 1], "-", color="#7a2ba0", lw=1, label="path")
        if trajectory_xy is not None and len(trajectory_xy) > 1:
            t = np.asarray(trajectory_xy, float)
            segs = np.stack([t[:-1], t[1:]], axis=1)
            v = np.zeros(len(t) - 1) if speeds is None else np.asarray(speeds, float)[: len(t) - 1]
            lc = LineCollection(segs, cmap="viridis", linewidths=2, zorder=5)
            lc.set_array(v)
            ax.add_collection(lc)
            fig.colorbar(lc, ax=ax, shrink=0.7, label="speed (m/s)")
        ax.set_aspect("equal")
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.set_title(title or f"{track.name} ({track.kind})")
        ax.legend(loc="upper right", fontsize=7)
        ax.grid(alpha=0.3)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out
