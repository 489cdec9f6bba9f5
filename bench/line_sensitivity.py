"""How far the global racing line's lap time moves when its map moves a little (issue 24).

For each layout (the development set in ``../shared/tracks`` when present, and generated
trackdrive circuits), the closed racing line through its blue and yellow cones, 0.1 m of
mapping noise added (1 sigma, seeded), is the base; then every cone is moved by ``eps`` (1
sigma, 8 draws per ``eps``) and the line's flying-lap time (the planner's speed profile with the
trackdrive's v_max) is compared with the base's. A line that is continuous in its map moves its
lap time in proportion to ``eps``; a jump at small ``eps`` is a discontinuity (a knot, a
threshold). Prints a table; ``--json PATH`` writes it.

    .venv/bin/python bench/line_sensitivity.py --json line_sensitivity.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from fsactors.planning.racing_line import racing_line
from fsactors.planning.speed_profile import SpeedLimits, lap_time, speed_profile
from fsactors.sim.track_formats import load_track
from fsactors.sim.tracks import generate

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "tracks"
EPS = (1e-5, 1e-3, 1e-2, 1e-1)  # m
LIMITS = SpeedLimits(v_max=12.0)  # the trackdrive mission's planner v_max


def _lap(line) -> float:
    prof = speed_profile(line.xy, LIMITS, closed=True, kappa=line.curvature)
    return lap_time(prof.s, prof.speed, True, line.length)


def sensitivity(left: np.ndarray, right: np.ndarray, seed: int = 0, draws: int = 8) -> dict:
    """Base lap time (s) and, per ``eps``, the largest lap-time change (s) over ``draws``."""
    rng = np.random.default_rng(seed)
    left, right = (side + rng.normal(0.0, 0.1, side.shape) for side in (left, right))
    base = _lap(racing_line(left, right, closed=True))
    out = {"lap_s": base}
    for eps in EPS:
        moved = [_lap(racing_line(left + rng.normal(0.0, eps, left.shape),
                                  right + rng.normal(0.0, eps, right.shape), closed=True))
                 for _ in range(draws)]
        out[f"max_dlap_s@{eps:g}"] = float(np.max(np.abs(np.subtract(moved, base))))
    return out


def layouts() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    found = {p.stem: load_track(p) for p in sorted(SHARED.glob("pacsim_*.yaml"))}
    found |= {f"generated:{s}": generate(s, "trackdrive") for s in (1, 2, 3, 4)}
    return {name: (t.left, t.right) for name, t in found.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the table here")
    args = ap.parse_args()
    rows = {name: sensitivity(left, right) for name, (left, right) in layouts().items()}
    cols = ["lap_s"] + [f"max_dlap_s@{eps:g}" for eps in EPS]
    print(f"{'layout':22s}" + "".join(f"{c:>18s}" for c in cols))
    for name, row in rows.items():
        print(f"{name:22s}" + "".join(f"{row[c]:18.4f}" for c in cols))
    if args.json:
        args.json.write_text(json.dumps({"eps_m": EPS, "layouts": rows}, indent=2))


if __name__ == "__main__":
    main()
