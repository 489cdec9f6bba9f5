"""Cost of the simulator cores: vehicle step, track generation, track file load/save, referee.

    python bench/sim_core.py [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from fsactors.sim.referee import Referee
from fsactors.sim.track_formats import load_track, save_track
from fsactors.sim.tracks import generate, skidpad
from fsactors.sim.vehicle import BicycleModel


def per_call(fn, n: int) -> float:
    """Median over 5 rounds of the time per call (µs)."""
    rounds = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        rounds.append((time.perf_counter() - t0) / n * 1e6)
    return float(np.median(rounds))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the figures as JSON")
    args = ap.parse_args()
    rows: dict[str, float] = {}

    car = BicycleModel()
    car.reset(0, 0, 0, v=5.0)
    rows["vehicle step 10 ms (4 substeps), us"] = per_call(
        lambda: car.step(0.01, 0, 195, 2000, 0, 0.1, False), 2000)
    gen_times = []
    for seed in range(20):
        t0 = time.perf_counter()
        generate(seed)
        gen_times.append((time.perf_counter() - t0) * 1e3)
    rows["generate() median, ms"] = float(np.median(gen_times))
    rows["generate() max of 20 seeds, ms"] = float(np.max(gen_times))
    tr = generate(3)
    with tempfile.TemporaryDirectory() as d:
        for fmt, ext in (("eufs", "csv"), ("fssim", "yaml"), ("pacsim", "yaml")):
            p = Path(d) / f"t.{ext}"
            rows[f"save {fmt} ({len(tr.cones_xy)} cones), ms"] = per_call(lambda: save_track(tr, p, fmt), 5) / 1e3
            rows[f"load {fmt}, ms"] = per_call(lambda: load_track(p), 5) / 1e3
    ref = Referee(tr)
    x, y, yaw = tr.start_pose
    state = {"t": 0.0}

    def upd():
        state["t"] += 0.01
        ref.update(state["t"], x + 0.001 * math.cos(yaw), y, yaw, 5.0)

    rows["referee update (circuit), us"] = per_call(upd, 2000)
    rows["Referee(skidpad) construction, ms"] = per_call(lambda: Referee(skidpad()), 5) / 1e3
    w = max(map(len, rows))
    print(f"{'figure':<{w}}  value")
    for k, v in rows.items():
        print(f"{k:<{w}}  {v:9.2f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
