"""bench/missions.py without running a mission: which runs count as clean and the summary of
repeated wall-clock runs against lockstep, on made-up run results."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import missions as bm  # noqa: E402


def _row(mission: str, clock: str = "wall", **kw) -> dict:
    r = {"mission": mission, "clock": clock, "perception": "model", "completed": True,
         "final_as_state": "finished", "emergency_reason": "", "cones_hit": 0, "off_course": 0,
         "laps_s": [6.2, 6.3], "latency_wall": {"imu->command": {"p50_ms": 4.0, "p99_ms": 9.0}}}
    r.update(kw)
    return r


def test_a_clean_run_finished_as_its_mission_should():
    assert bm.clean(_row("skidpad"))
    assert not bm.clean(_row("skidpad", cones_hit=1))
    assert not bm.clean(_row("autocross", off_course=2))
    assert not bm.clean(_row("skidpad", final_as_state="emergency",
                             emergency_reason="can_gateway: command timeout"))
    assert not bm.clean(_row("skidpad", completed=False))
    assert not bm.clean({"mission": "skidpad", "clock": "wall", "error": "no Ray"})
    # the EBS test ends in AS Emergency by the RES, as it should
    assert bm.clean(_row("ebs_test", final_as_state="emergency",
                         emergency_reason="res: E-stop pressed"))
    assert not bm.clean(_row("ebs_test"))


def test_the_repeat_summary_counts_clean_runs_and_compares_laps_with_lockstep():
    rows = [_row("skidpad", clock="lockstep", laps_s=[6.20, 6.30]),
            _row("skidpad", laps_s=[6.21, 6.30]),
            _row("skidpad", laps_s=[6.20, 6.33], cones_hit=1),
            _row("skidpad", laps_s=[6.20, 6.30])]
    bm._laps_vs_lockstep(rows)
    (s,) = bm.repeat_summary(rows)
    assert (s["mission"], s["runs"], s["clean"]) == ("skidpad", 3, 2)
    assert s["cones"] == [0, 1, 0] and s["ends"] == ["finished"] * 3
    assert s["laps_vs_lockstep_pct"] == [0.16, 0.48, 0.0]
    assert s["imu_p50_ms"] == [4.0] * 3
