"""The run report figure: track positioning and error graph (after the reference paper's).

Top panel: the true track cones, the mapped cones, the planned path and the driven trajectory
coloured by speed (with a colour bar), optionally the estimated trajectory, in the map frame
(x east, y north, metres, equal aspect). Bottom panel: localisation error and cross-track error
(m) against distance driven (m).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - after selecting the headless backend
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from fsactors.messages import ConeColor  # noqa: E402

CONE_COLORS = {ConeColor.BLUE: "#1f4fff", ConeColor.YELLOW: "#f2c200",
               ConeColor.ORANGE: "#ff7f0e", ConeColor.LARGE_ORANGE: "#d94e00",
               ConeColor.UNKNOWN: "#888888"}


def _xy(a: np.ndarray | None, name: str) -> np.ndarray:
    arr = np.zeros((0, 2)) if a is None else np.asarray(a, float)
    if arr.size == 0:
        return np.zeros((0, 2))
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must be (N, 2), got shape {arr.shape}")
    return arr


def _series(a: np.ndarray, n: int, name: str) -> np.ndarray:
    arr = np.asarray(a, float).reshape(-1)
    if len(arr) != n:
        raise ValueError(f"{name} has {len(arr)} samples, expected {n} (one per trajectory point)")
    return arr


def _cones(ax: plt.Axes, xy: np.ndarray, color: np.ndarray, hollow: bool = False,
           **kw: object) -> None:
    color = np.asarray(color).reshape(-1)
    if len(color) != len(xy):
        raise ValueError(f"{len(xy)} cones but {len(color)} colours")
    for c, hexcol in CONE_COLORS.items():
        sel = color == int(c)
        if sel.any():
            paint = {"facecolors": "none", "edgecolors": hexcol} if hollow else {"c": hexcol}
            ax.scatter(xy[sel, 0], xy[sel, 1], **paint, **kw)


def plot_report(out_png: str | Path, track_cones_xy: np.ndarray, track_cones_color: np.ndarray,
                cone_map_xy: np.ndarray | None, cone_map_color: np.ndarray | None,
                path_xy: np.ndarray | None, trajectory_xy: np.ndarray, speeds: np.ndarray,
                est_xy: np.ndarray | None, distance_m: np.ndarray, loc_err_m: np.ndarray,
                cross_track_m: np.ndarray, title: str = "",
                hit_xy: np.ndarray | None = None) -> Path:
    """Write the two-panel report figure to ``out_png`` and return its path.

    Arrays: cones (N,2) with ConeColor (N,); trajectory and estimate (T,2) m in the map frame;
    ``speeds`` m/s, ``distance_m``, ``loc_err_m`` and ``cross_track_m`` (T,) per trajectory
    point (cross-track: from the track's centre line); ``hit_xy`` (K,2) the cones hit, marked.
    Non-finite samples are left out of the lines. Raises ValueError on mismatched shapes.
    """
    track = _xy(track_cones_xy, "track_cones_xy")
    mapped = _xy(cone_map_xy, "cone_map_xy")
    path = _xy(path_xy, "path_xy")
    traj = _xy(trajectory_xy, "trajectory_xy")
    if len(traj) < 2:
        raise ValueError("trajectory_xy needs at least 2 points")
    n = len(traj)
    v = _series(speeds, n, "speeds")
    dist = _series(distance_m, n, "distance_m")
    loc = _series(loc_err_m, n, "loc_err_m")
    xte = _series(cross_track_m, n, "cross_track_m")
    est = _xy(est_xy, "est_xy") if est_xy is not None else None
    if est is not None and len(est) != n:
        raise ValueError(f"est_xy has {len(est)} points, expected {n}")

    fig, (ax, ax_err) = plt.subplots(2, 1, figsize=(10, 11), height_ratios=(3, 1.3))
    try:
        _cones(ax, track, track_cones_color, s=22, marker="^", alpha=0.35, zorder=2)
        if len(mapped):
            _cones(ax, mapped, np.zeros(0) if cone_map_color is None else cone_map_color,
                   hollow=True, s=40, marker="o", linewidths=1.2, zorder=3)
        if len(path):
            ax.plot(path[:, 0], path[:, 1], "--", color="#2ca02c", lw=1.2, zorder=4)
        ok = np.isfinite(traj).all(axis=1) & np.isfinite(v)
        seg = np.stack([traj[:-1], traj[1:]], axis=1)[ok[:-1] & ok[1:]]
        vv = v[:-1][ok[:-1] & ok[1:]]
        vmax = max(float(np.nanmax(v)) if ok.any() else 1.0, 1e-3)
        lc = LineCollection(seg, cmap="viridis", norm=plt.Normalize(0.0, vmax), lw=2.5, zorder=5)
        lc.set_array(vv)
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, label="speed [m/s]", shrink=0.8)
        if est is not None:
            ax.plot(est[:, 0], est[:, 1], color="#d62728", lw=0.9, alpha=0.8, zorder=6)
        hits = _xy(hit_xy, "hit_xy")
        if len(hits):
            ax.plot(hits[:, 0], hits[:, 1], "x", color="#d62728", ms=11, mew=2.5, zorder=7)
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
        ax.set_xlabel("x east [m]")
        ax.set_ylabel("y north [m]")
        ax.set_title(title or "Track positioning")
        ax.grid(alpha=0.3)
        handles = [Line2D([], [], marker="^", ls="", color="#777", alpha=0.5, label="track cones"),
                   Line2D([], [], marker="o", ls="", mfc="none", color="#777", label="mapped cones"),
                   Line2D([], [], ls="--", color="#2ca02c", label="planned path"),
                   Line2D([], [], color=plt.get_cmap("viridis")(0.7), lw=2.5, label="driven (true)")]
        if est is not None:
            handles.append(Line2D([], [], color="#d62728", label="estimated"))
        if len(hits):
            handles.append(Line2D([], [], marker="x", ls="", color="#d62728", mew=2.5,
                                  label="cone hit"))
        ax.legend(handles=handles, loc="best", fontsize=9)

        ax_err.plot(dist, loc, color="#d62728", label="localisation error")
        ax_err.plot(dist, xte, color="#1f77b4", label="cross-track error")
        ax_err.axhline(0.0, color="k", lw=0.5)
        ax_err.set_xlabel("distance driven [m]")
        ax_err.set_ylabel("error [m]")
        ax_err.grid(alpha=0.3)
        ax_err.legend(loc="upper right", fontsize=9)
        fig.tight_layout()
        out = Path(out_png)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=110)
    finally:
        plt.close(fig)
    return out
