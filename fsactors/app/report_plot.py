"""The run report figure: the track with the driven line, and the run against distance.

Left: the true track cones, the mapped cones, the planned path and the driven trajectory
coloured by speed (with a colour bar), the estimated trajectory as a thin dotted line over it
(the speed colours stay readable on either side), the cones hit and the lap ends, in the map
frame (x east, y north, m, equal aspect). Right, against distance driven (m): speed (m/s) and
steering (deg) with the lap ends marked, the laps' speed overlaid against the distance into
each lap, and the localisation and cross-track errors (m). Every axis is labelled
``quantity [unit]``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - after selecting the headless backend
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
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


LAP_COLORS = plt.get_cmap("tab10")


def _lap_bounds(bounds) -> list[tuple[float, float, str]]:
    out = []
    for b in bounds or ():
        if len(b) != 3 or not b[0] <= b[1]:
            raise ValueError(f"lap bounds are (start_m, end_m, label) with start <= end, got {b!r}")
        out.append((float(b[0]), float(b[1]), str(b[2])))
    return out


def report_figure(track_cones_xy: np.ndarray, track_cones_color: np.ndarray,
                  cone_map_xy: np.ndarray | None, cone_map_color: np.ndarray | None,
                  path_xy: np.ndarray | None, trajectory_xy: np.ndarray, speeds: np.ndarray,
                  est_xy: np.ndarray | None, distance_m: np.ndarray, loc_err_m: np.ndarray,
                  cross_track_m: np.ndarray, title: str = "",
                  hit_xy: np.ndarray | None = None, steering_rad: np.ndarray | None = None,
                  laps: list[tuple[float, float, str]] | None = None) -> Figure:
    """The report figure (the caller closes it; :func:`plot_report` saves it).

    Arrays: cones (N,2) with ConeColor (N,); trajectory and estimate (T,2) m in the map frame;
    ``speeds`` m/s, ``distance_m``, ``loc_err_m``, ``cross_track_m`` and ``steering_rad``
    (rad, + left) (T,) per trajectory point (cross-track: from the track's centre line);
    ``hit_xy`` (K,2) the cones hit, marked; ``laps``: ``(start_m, end_m, label)`` per lap in
    distance driven. Non-finite samples are left out of the lines. Raises ValueError on
    mismatched shapes.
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
    steer = _series(steering_rad, n, "steering_rad") if steering_rad is not None else None
    est = _xy(est_xy, "est_xy") if est_xy is not None else None
    if est is not None and len(est) != n:
        raise ValueError(f"est_xy has {len(est)} points, expected {n}")
    hits = _xy(hit_xy, "hit_xy")
    lap_bounds = _lap_bounds(laps)

    fig = plt.figure(figsize=(17, 10))
    grid = fig.add_gridspec(4, 2, width_ratios=(1.25, 1.0), hspace=0.5, wspace=0.15, left=0.05,
                            right=0.98, top=0.95, bottom=0.06)
    ax = fig.add_subplot(grid[:, 0])
    ax_v = fig.add_subplot(grid[0, 1])
    ax_s = fig.add_subplot(grid[1, 1], sharex=ax_v)
    ax_lap = fig.add_subplot(grid[2, 1])
    ax_err = fig.add_subplot(grid[3, 1], sharex=ax_v)
    try:
        _map_panel(fig, ax, track, track_cones_color, mapped, cone_map_color, path, traj, v, est,
                   hits, dist, lap_bounds, title)
        ax_v.plot(dist, v, color="#333333", lw=1.2)
        ax_v.set_ylabel("speed [m/s]")
        if steer is not None:
            ax_s.plot(dist, np.degrees(steer), color="#9467bd", lw=1.2)
        ax_s.axhline(0.0, color="k", lw=0.5)
        ax_s.set_ylabel("steering [deg]")
        for a in (ax_v, ax_s, ax_err):
            for i, (_, end, _) in enumerate(lap_bounds):
                a.axvline(end, color=LAP_COLORS(i % 10), ls="--", lw=0.9)
        for i, (_, end, label) in enumerate(lap_bounds):
            ax_v.annotate(label, (end, 1.0), xycoords=("data", "axes fraction"), fontsize=8,
                          ha="right", va="bottom", color=LAP_COLORS(i % 10))
        for i, (start, end, label) in enumerate(lap_bounds):
            sel = (dist >= start) & (dist <= end)
            ax_lap.plot(dist[sel] - start, v[sel], color=LAP_COLORS(i % 10), lw=1.2, label=label)
        if lap_bounds:
            ax_lap.legend(loc="lower right", fontsize=8, ncol=min(len(lap_bounds), 5))
        ax_lap.set_xlabel("distance into the lap [m]")
        ax_lap.set_ylabel("speed [m/s]")
        ax_lap.set_title("laps overlaid", fontsize=9)
        ax_err.plot(dist, loc, color="#d62728", label="localisation error")
        ax_err.plot(dist, xte, color="#1f77b4", label="cross-track error")
        ax_err.axhline(0.0, color="k", lw=0.5)
        ax_err.set_xlabel("distance driven [m]")
        ax_err.set_ylabel("error [m]")
        ax_err.legend(loc="upper right", fontsize=8)
        for a in (ax_v, ax_s, ax_lap, ax_err):
            a.grid(alpha=0.3)
    except Exception:
        plt.close(fig)
        raise
    return fig


def _map_panel(fig, ax, track, track_color, mapped, mapped_color, path, traj, v, est, hits,
               dist, lap_bounds, title) -> None:
    _cones(ax, track, track_color, s=22, marker="^", alpha=0.35, zorder=2)
    if len(mapped):
        _cones(ax, mapped, np.zeros(0) if mapped_color is None else mapped_color,
               hollow=True, s=40, marker="o", linewidths=1.2, zorder=3)
    if len(path):
        ax.plot(path[:, 0], path[:, 1], "--", color="#2ca02c", lw=1.0, zorder=4)
    ok = np.isfinite(traj).all(axis=1) & np.isfinite(v)
    seg = np.stack([traj[:-1], traj[1:]], axis=1)[ok[:-1] & ok[1:]]
    vv = v[:-1][ok[:-1] & ok[1:]]
    vmax = max(float(np.nanmax(v)) if ok.any() else 1.0, 1e-3)
    lc = LineCollection(seg, cmap="viridis", norm=plt.Normalize(0.0, vmax), lw=3.5, zorder=5)
    lc.set_array(vv)
    ax.add_collection(lc)
    fig.colorbar(lc, ax=ax, label="speed [m/s]", shrink=0.7)
    if est is not None:  # thin and dotted: the speed colours show around it
        ax.plot(est[:, 0], est[:, 1], ":", color="black", lw=0.7, alpha=0.8, zorder=6)
    if len(hits):
        ax.plot(hits[:, 0], hits[:, 1], "x", color="#d62728", ms=11, mew=2.5, zorder=7)
    for i, (_, end, label) in enumerate(lap_bounds):
        k = min(int(np.searchsorted(dist, end)), len(traj) - 1)
        ax.plot(*traj[k], "|", color=LAP_COLORS(i % 10), ms=14, mew=2.5, zorder=8)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(title or "Track positioning", fontsize=10)
    ax.grid(alpha=0.3)
    handles = [Line2D([], [], marker="^", ls="", color="#777", alpha=0.5, label="track cones"),
               Line2D([], [], marker="o", ls="", mfc="none", color="#777", label="mapped cones"),
               Line2D([], [], ls="--", color="#2ca02c", label="planned path"),
               Line2D([], [], color=plt.get_cmap("viridis")(0.7), lw=3.5, label="driven (true)")]
    if est is not None:
        handles.append(Line2D([], [], ls=":", color="black", lw=0.7, label="estimated"))
    if len(hits):
        handles.append(Line2D([], [], marker="x", ls="", color="#d62728", mew=2.5,
                              label="cone hit"))
    if lap_bounds:
        handles.append(Line2D([], [], marker="|", ls="", color=LAP_COLORS(0), ms=12, mew=2.5,
                              label="lap end"))
    ax.legend(handles=handles, loc="best", fontsize=9)


def plot_report(out_png: str | Path, *args, **kwargs) -> Path:
    """Write :func:`report_figure` (same arguments) to ``out_png``; returns its path."""
    fig = report_figure(*args, **kwargs)
    try:
        out = Path(out_png)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=110)
    finally:
        plt.close(fig)
    return out
