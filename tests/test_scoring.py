"""FS scoring: penalties per lap, the corrected time and the points of each mission (FS Rules
2026 Driverless Cup), from the referee driven with a truth trajectory (no graph, no Ray)."""

import dataclasses
import math

import numpy as np
import pytest

from fsactors.app.mission_run import RunOptions, _score
from fsactors.messages import AsState
from fsactors.missions import get_mission
from fsactors.sim.referee import Referee
from fsactors.sim.scoring import lap_of, score_run, score_table
from fsactors.sim.tracks import arc_length, generate, resample


def _drive_lap(track, v=8.0, dt=0.02):
    """The referee of one lap of ``track`` driven on its centre line at ``v`` m/s (the body
    centre on the line), from 10 m before the start gate to 3 m past it, then a stop."""
    ref = Referee(track, "autocross")
    c = track.centerline
    s = arc_length(c, True)
    tail = c[s[:-1] > s[-1] - 10.0]  # the last 10 m of the lap, before the gate
    line = resample(np.vstack([tail, c, c[:len(c) // 4]]), v * dt, False)
    d = np.gradient(line, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    half = 0.5 * ref.wheelbase
    t, ended = 0.0, None
    for (x, y), a in zip(line, yaw):
        t += dt
        ref.update(t, x - half * math.cos(a), y - half * math.sin(a), a, v)
        if ref.laps and ended is None:
            ended = ref.distance_m
        if ended is not None and ref.distance_m > ended + 3.0:
            break
    for _ in range(3):
        t += dt
        ref.update(t, x - half * math.cos(a), y - half * math.sin(a), a, 0.0)
    return ref


@pytest.fixture(scope="module")
def autocross_with_cone():
    """A generated autocross with one extra cone placed on its centre line mid-lap."""
    tr = generate(3, "autocross")
    cone = tr.centerline[len(tr.centerline) // 2]
    forced = dataclasses.replace(tr, cones_xy=np.vstack([tr.cones_xy, cone]),
                                 cones_color=np.append(tr.cones_color, tr.cones_color[0]))
    return forced, cone


def test_autocross_cone_hit_is_penalised_in_its_lap_and_the_corrected_time(autocross_with_cone):
    track, cone = autocross_with_cone
    ref = _drive_lap(track)
    st = ref.status()
    assert st.finished and len(st.laps) == 1 and st.cones_hit >= 1
    assert any(np.allclose(h, cone) for h in st.hit_xy)  # the forced one among them
    score = _score(RunOptions(mission="autocross"), get_mission("autocross"), st,
                   AsState.FINISHED, track)
    lap_t = st.laps[0][0]
    assert score["rules"].startswith("FS Rules 2026")
    assert score["laps"][0]["cones"] == st.cones_hit
    assert score["laps"][0]["penalty_s"] == pytest.approx(2.0 * st.cones_hit)
    assert score["penalties_s"] == pytest.approx(2.0 * st.cones_hit)
    assert score["corrected_time_s"] == pytest.approx(lap_t + 2.0 * st.cones_hit, abs=1e-3)
    assert not score["dq"]
    # alone, the run is the fastest: full points while under Tmax (the lap at 6 m/s)
    lap_m = arc_length(track.centerline, True)[-1]
    assert score["t_max_s"] == pytest.approx(lap_m / 6.0, abs=1e-3)
    assert score["points"] == 100.0
    # against a best time 10 % faster: the linear D 9.3.2 formula
    best = 0.9 * score["corrected_time_s"]
    s2 = _score(RunOptions(mission="autocross", best_time_s=best), get_mission("autocross"), st,
                AsState.FINISHED, track)
    t_max, t_team = lap_m / 6.0, score["corrected_time_s"]
    assert s2["points"] == pytest.approx(90.0 * (t_max - t_team) / (t_max - best) + 10.0, abs=0.01)
    assert s2["t_min_from"] == "the given best time"
    # not ending in AS Finished is an unsafe stop: a DQ in autocross
    s3 = _score(RunOptions(mission="autocross"), get_mission("autocross"), st,
                AsState.EMERGENCY, track)
    assert s3["dq"] and s3["unsafe_stop"] and s3["points"] == 0.0
    table = score_table(score)
    assert "| 1 |" in table and f"{score['corrected_time_s']:.3f} s" in table


def test_skidpad_run_time_is_the_mean_of_its_timed_laps():
    laps = [(6.1, False), (5.0, True), (6.3, False), (5.4, True)]
    s = score_run("skidpad", laps, [10.0, 15.0, 21.3, 26.7], [("cone", 16.0, 0.0, 0.0)],
                  laps_required=4)
    assert s["run_time_s"] == pytest.approx(5.2)
    assert s["laps"][2]["cones"] == 1 and s["laps"][2]["penalty_s"] == pytest.approx(0.2)
    assert s["corrected_time_s"] == pytest.approx(5.4)  # the penalty after the mean (D 4.2.2)
    assert s["points"] == 75.0
    # against Tmin 5.0 s: Tmax 8.5 s, (75 - 3.75) ((8.5 - 5.4) / 3.5)^2 + 3.75
    s = score_run("skidpad", laps, [10.0, 15.0, 21.3, 26.7], [("cone", 16.0, 0.0, 0.0)],
                  laps_required=4, best_time_s=5.0)
    assert s["t_max_s"] == pytest.approx(8.5)
    assert s["points"] == pytest.approx(71.25 * (3.1 / 3.5) ** 2 + 3.75, abs=0.01)


def test_off_course_is_a_dq_in_skidpad_and_acceleration_and_10_s_elsewhere():
    pen = [("off_course", 1.0, 0.0, 0.0)]
    for m in ("skidpad", "acceleration"):
        n = 4 if m == "skidpad" else 1
        laps = [(5.0, m == "acceleration" or i in (1, 3)) for i in range(n)]
        s = score_run(m, laps, [1.0 + i for i in range(len(laps))], pen, laps_required=len(laps))
        assert s["dq"] and "off course" in s["dq_reason"] and s["points"] == 0.0, m
        assert s["corrected_time_s"] is None and s["penalty_per_off_course_s"] is None
    s = score_run("autocross", [(30.0, True)], [31.0], pen, laps_required=1, lap_length_m=300.0)
    assert s["corrected_time_s"] == pytest.approx(40.0) and not s["dq"]


def test_trackdrive_points_lap_bonus_and_unsafe_stop():
    laps = [(20.0, True)] * 10
    ends = [20.0 * (i + 1) for i in range(10)]
    s = score_run("trackdrive", laps, ends, [], laps_required=10)
    assert s["points"] == 200.0  # 0.75 * 200 * (2 - 1) + 10 * 5
    s = score_run("trackdrive", laps, ends, [], laps_required=10, best_time_s=150.0)
    assert s["points"] == pytest.approx(150.0 * (300.0 / 200.0 - 1) + 50.0)
    s = score_run("trackdrive", laps, ends, [], laps_required=10, stopped_ok=False)
    assert s["unsafe_stop"] and not s["dq"] and s["points"] == 150.0
    # a DNF after 4 laps keeps 2.5 % of Pmax per completed lap
    s = score_run("trackdrive", laps[:4], ends[:4], [], laps_required=10,
                  dnf_reason="left the track")
    assert s["dq"] and s["points"] == 20.0


def test_acceleration_slower_than_tmax_gets_pmin_and_no_points_without_a_formula():
    s = score_run("acceleration", [(10.0, True)], [10.0], [], laps_required=1, best_time_s=4.0)
    assert s["t_max_s"] == pytest.approx(9.0) and s["points"] == pytest.approx(3.75)
    assert score_run("ebs_test", [], [], [], laps_required=0) is None
    with pytest.raises(ValueError, match="best time"):
        score_run("skidpad", [], [], [], laps_required=4, best_time_s=0.0)


def test_penalties_go_to_the_lap_they_happened_in():
    ends = [10.0, 20.0, 30.0]
    assert [lap_of(t, ends) for t in (0.0, 10.0, 10.5, 29.9, 45.0)] == [0, 0, 1, 2, 2]
    assert lap_of(3.0, []) is None
