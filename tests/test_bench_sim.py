"""bench/sim.py's per-sensor figures: each sensor alone, the step without sensors and with all
of them, as CPU µs per step."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

import sim  # noqa: E402


def test_per_sensor_times_each_sensor_alone_the_bare_step_and_all():
    out = sim.bench_per_sensor(0.3, 100.0)
    assert set(out) == set(sim.STEP_KEYS)
    assert all(v > 0 for v in out.values())
    # every sensor costs more than the bare step; together they cost more than any one
    assert all(out[f"step_us_{s}"] > out["step_us_none"] for s in ("imu", "perception"))
    assert out["step_us_all"] > max(out[f"step_us_{s}"] for s in sim.SENSORS)
