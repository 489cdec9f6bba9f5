"""The FS rule layouts' dimensions and the lines their cones stand on (pure geometry, shared by
the simulator's track files and referee and by the mapper's global map alignment).

Frame: the rule layout's own (the frame of :func:`fsactors.sim.tracks.skidpad` /
:func:`~fsactors.sim.tracks.acceleration`): skidpad timing line at the origin, entry along +x,
right circle centred at (0, −SKIDPAD_R_CENTER); acceleration start line at x = 0 along +x.
All lengths in metres.
"""

from __future__ import annotations

import numpy as np

# skidpad (FS rules D4.1): centre-line radius, inner and outer cone radii of each circle
SKIDPAD_R_CENTER = 9.125
SKIDPAD_R_INNER = 7.625
SKIDPAD_R_OUTER = 10.625
SKIDPAD_START_DIST = 15.0  # base_link behind the timing line at the start (m)
SKIDPAD_EXIT_LEN = 25.0  # exit lane length after the timing line (m)
# acceleration
ACCEL_LENGTH = 75.0  # start line to finish line (m)
ACCEL_BRAKE_LEN = 100.0  # braking / exit zone after the finish line (m)
ACCEL_LANE_WIDTH = 3.5


def rule_geometry(kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The lines an FS rule layout's cones stand on, in the rule frame: circles (K,3)
    ``[cx, cy, r]``, segments (M,4) ``[ax, ay, bx, by]`` and the midpoints (G,2) of the timing
    lines in driving order (all m). Skidpad: the inner and outer circle of both circles and the
    entry/exit lane edges; acceleration: the two lane edges. Where the cones stand along these
    lines is free (files space them differently), so a layout is fitted to the lines
    (:func:`nearest_on_lines`), not to one file's cones."""
    if kind == "skidpad":
        circles = np.array([[0.0, cy, r] for cy in (-SKIDPAD_R_CENTER, SKIDPAD_R_CENTER)
                            for r in (SKIDPAD_R_INNER, SKIDPAD_R_OUTER)])
        h = SKIDPAD_R_CENTER - SKIDPAD_R_INNER
        segs = np.array([[x0, s * h, x1, s * h] for x0, x1 in ((-SKIDPAD_START_DIST - 5.0, -SKIDPAD_R_INNER),
                                                               (SKIDPAD_R_INNER, SKIDPAD_EXIT_LEN))
                         for s in (1.0, -1.0)])
        return circles, segs, np.zeros((1, 2))
    if kind == "acceleration":
        h = ACCEL_LANE_WIDTH / 2
        end = ACCEL_LENGTH + ACCEL_BRAKE_LEN + 5.0
        segs = np.array([[-10.0, h, end, h], [-10.0, -h, end, -h]])
        return np.zeros((0, 3)), segs, np.array([[0.0, 0.0], [ACCEL_LENGTH, 0.0]])
    raise ValueError(f"no FS rule geometry for kind {kind!r}")


def nearest_on_lines(q: np.ndarray, circles: np.ndarray, segs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For points (N,2): the nearest point (N,2) on any of the circles / segments of
    :func:`rule_geometry`, and the distance (N,) to it."""
    q = np.asarray(q, float).reshape(-1, 2)
    v = q[None] - circles[:, None, :2]  # (K,N,2)
    n = np.maximum(np.sqrt(np.einsum("knj,knj->kn", v, v)), 1e-12)
    on_circle = circles[:, None, :2] + circles[:, None, 2:] * v / n[..., None]
    a, ab = segs[:, None, :2], (segs[:, 2:] - segs[:, :2])[:, None, :]  # (M,1,2)
    u = np.clip(np.einsum("mnj,mnj->mn", q[None] - a, ab) / np.einsum("mnj,mnj->mn", ab, ab), 0.0, 1.0)
    c = np.concatenate([on_circle, a + u[..., None] * ab])  # (K+M, N, 2)
    e = c - q[None]
    d = np.sqrt(np.einsum("knj,knj->kn", e, e))
    k = np.argmin(d, axis=0)
    idx = np.arange(len(q))
    return c[k, idx], d[k, idx]
