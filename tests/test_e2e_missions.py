"""Missions end to end on the session's Ray cluster, in lockstep simulation: the report a team
reads, the AS states, and the EBS on faults (issues 2, 3, 10)."""

from __future__ import annotations

import json

import pytest

from fsactors.app.mission_run import RunError, RunOptions, run_mission
from fsactors.causes import EmergencyCause, NodeFailure, parse_emergency_reason
from fsactors.runtime.driver import TICK_WINDOW

pytestmark = [pytest.mark.usefixtures("ray_cluster"), pytest.mark.slow]

MOVING_AT_S = 10.5  # the car leaves the line at ~9.2 s (Go 6 s after Ready, then 3 s R2D hold)


def run(tmp_path, **kw):
    kw.setdefault("record", False)  # recording has its own test; it costs the driver CPU
    return run_mission(RunOptions(out=tmp_path, **kw))


def test_skidpad_completes(tmp_path):
    r = run(tmp_path, mission="skidpad", record=True)
    assert json.loads((tmp_path / "report.json").read_text()) == r
    assert r["completed"] is True
    assert r["final_as_state"] == "finished"
    assert [lap["timed"] for lap in r["laps"]] == [False, True, False, True]
    assert all(5.0 < lap["time_s"] < 8.0 for lap in r["laps"])
    assert r["cones_hit"] == 0 and r["off_course"] == 0 and r["cones_hit_xy"] == []
    assert r["ebs_triggered"] is False and r["ebs_reaction_ms"] is None
    assert r["emergency_reason"] == ""
    assert r["cross_track_rmse_m"] < 0.3 and r["localisation"]["p99_m"] < 0.2
    assert r["realtime_factor"] > 0 and r["sim_time_s"] > 30
    assert r["latency"]["imu->command"]["p50_ms"] < 20
    # to the frame on the bus: the gateway's 100 Hz tick adds at most a step
    cmd, can = r["latency"]["imu->command"], r["latency"]["imu->can"]
    assert cmd["p50_ms"] <= can["p50_ms"] <= cmd["p50_ms"] + 10.0 and can["n"] > 1000
    for key in ("mission", "track", "seed", "wall_time_s", "events", "placement"):
        assert key in r
    assert (tmp_path / "track.png").stat().st_size > 10_000
    assert (tmp_path / "report.png").stat().st_size > 10_000
    # every topic of the run is in run.mcap, each as many times as it was published
    from fsactors.recording.replay_io import read_raw

    counts: dict[str, int] = {}
    for topic, _, _ in read_raw(tmp_path / "run.mcap"):
        counts[topic] = counts.get(topic, 0) + 1
    for topic in ("sim/imu", "gnss/fix", "ekf/state", "mapper/map", "planner/path",
                  "controller/command", "can_gateway/can_tx", "master/as_status"):
        assert counts.get(topic, 0) > 0, topic
    steps = round(r["sim_time_s"] / 0.01)  # completed steps; the hosts may be ahead
    ahead = TICK_WINDOW - 1
    assert steps <= counts["master/as_status"] <= steps + ahead
    assert steps <= counts["sim/truth"] <= steps + ahead
    # the IMU's samples travel as one batch per step: steps 1..N-1 send one each (step 0 has
    # no time behind it), and the hosts may have run up to ``ahead`` steps past the last
    # completed one
    assert steps - 1 <= counts["sim/imu"] <= steps - 1 + ahead


def test_ebs_test_ends_in_emergency_with_stop_distance(tmp_path):
    r = run(tmp_path, mission="ebs_test")
    assert r["completed"] is True
    assert r["final_as_state"] == "emergency"
    assert r["ebs_triggered"] is True
    # RES E-stop at 10 m/s: v²/(2·a_ebs) = 100 / 18 ≈ 5.6 m (plus the VCU's reaction)
    assert 4.5 < r["stop_distance_m"] < 8.0


@pytest.mark.parametrize("node", ["ekf", "mapper", "planner", "controller", "master"])
def test_crash_in_driving_triggers_ebs_within_50ms(tmp_path, node):
    r = run(tmp_path, mission="skidpad", faults=(f"{node}:crash@{MOVING_AT_S}",))
    assert r["final_as_state"] == "emergency"
    assert r["completed"] is False
    assert r["ebs_triggered"] is True
    assert r["ebs_reaction_ms"] is not None and r["ebs_reaction_ms"] <= 50.0
    assert any(e["what"] == "died" for e in r["events"])
    assert not any(e["what"] == "restarted" for e in r["events"])
    if node != "master":  # the master says why (a dead master: the gateway's watchdog brakes)
        source, _, reason = r["emergency_reason"].partition(": ")
        cause, failures = parse_emergency_reason(reason)
        assert (source, cause) == ("master", EmergencyCause.CRITICAL_FAILURE)
        assert (node, NodeFailure.MISSED_HEARTBEAT) in failures


@pytest.mark.parametrize("node", ["detector"])  # the vision nodes share one actor
def test_vision_crash_in_driving_triggers_ebs_within_50ms(tmp_path, node):
    r = run(tmp_path, mission="skidpad", perception="vision",
            faults=(f"{node}:crash@{MOVING_AT_S}",))
    assert r["final_as_state"] == "emergency"
    assert r["ebs_triggered"] is True
    assert r["ebs_reaction_ms"] is not None and r["ebs_reaction_ms"] <= 50.0
    assert "perception" in r["placement"]


@pytest.mark.parametrize("kind", ["hang", "nan"])
def test_hang_and_nan_in_driving_trigger_ebs(tmp_path, kind):
    r = run(tmp_path, mission="skidpad", faults=(f"controller:{kind}@{MOVING_AT_S}",))
    assert r["final_as_state"] == "emergency"
    assert r["ebs_triggered"] is True
    assert r["ebs_reaction_ms"] is not None and r["ebs_reaction_ms"] <= 50.0


def test_gateway_crash_trips_the_vcu_comms_loss(tmp_path):
    r = run(tmp_path, mission="skidpad", faults=(f"can_gateway:crash@{MOVING_AT_S}",))
    assert r["final_as_state"] == "emergency"
    assert r["ebs_triggered"] is True
    assert r["estop_request_t_s"] is None  # nobody asked: the VCU's own 100 ms timeout braked
    assert 90.0 <= r["ebs_reaction_ms"] <= 130.0


def test_crash_in_ready_restarts_and_the_mission_completes(tmp_path):
    # the EKF's and the master's hosts each crash in Ready (one run for both: a full skidpad
    # each is 30 s of the suite): each is restarted, the restarted master rejoins the VCU's
    # READY and takes its Go (no fresh 5 s hold), and the mission completes
    r = run(tmp_path, mission="skidpad", faults=("ekf:crash@3.0", "master:crash@4.0"))
    assert [(e["group"], e["what"]) for e in r["events"]] == [
        ("core", "died"), ("core", "restarted"), ("master", "died"), ("master", "restarted")]
    assert r["final_as_state"] == "finished"
    assert r["completed"] is True
    assert len(r["laps"]) == 4 and r["cones_hit"] == 0


def test_bad_options_give_one_clear_error(tmp_path):
    with pytest.raises(RunError, match="unknown mission 'nosuch'"):
        run(tmp_path, mission="nosuch")
    with pytest.raises(RunError, match="track file not found"):
        run(tmp_path, mission="skidpad", track=str(tmp_path / "missing.csv"))
    with pytest.raises(RunError, match="NODE:KIND@SECONDS"):
        run(tmp_path, mission="skidpad", faults=("ekf-crash",))
    with pytest.raises(RunError, match="names no node"):
        run(tmp_path, mission="skidpad", faults=("camera:crash@1",))
    with pytest.raises(RunError, match="node 'ekf' does not support it"):
        run(tmp_path, mission="skidpad", faults=("ekf:gnss_dropout@10+2",))
    with pytest.raises(RunError, match="--seed: must be >= 0"):
        run(tmp_path, mission="trackdrive", seed=-1)


def test_each_mission_graph_has_the_nodes_its_rules_need():
    from fsactors.graph.loader import build_graph
    from fsactors.missions import NAMES, get_mission

    for name in NAMES:
        g, _ = build_graph(RunOptions(mission=name))
        rules = get_mission(name)
        assert set(rules.needs) <= set(g.spec.nodes), name
        assert g.params["master"].mission == name
        # the vision graph of every mission validates; inspection has nothing to perceive
        vision, _ = build_graph(RunOptions(mission=name, perception="vision"))
        has_mapper = "mapper" in g.spec.nodes
        assert ("detector" in vision.spec.nodes) == has_mapper == (name != "inspection"), name


def test_same_seed_same_trace_other_seed_other_noise(tmp_path):
    """Lockstep on Ray: the same mission and seed give an identical message trace (every topic,
    stamp and content digest, in order); another seed changes the sensor noise."""
    traces = []
    for i, seed in enumerate((5, 5, 6)):
        out = tmp_path / f"run{i}"
        run(out, mission="skidpad", seed=seed, max_time_s=11.0, trace=True)
        traces.append(json.loads((out / "trace.json").read_text()))
    a, b, c = ([tuple(e[:1] + e[2:]) for e in t] for t in traces)  # drop the host name
    assert len(a) > 15_000
    assert a == b
    assert a != c
    imu = lambda t: [e for e in t if e[1] == "sim/imu"]  # noqa: E731
    assert [e[2] for e in imu(a)] == [e[2] for e in imu(c)]  # same sample times...
    assert [e[3] for e in imu(a)] != [e[3] for e in imu(c)]  # ...other noise


def test_replay_reproduces_a_recorded_run_and_shows_a_change(tmp_path):
    from fsactors.recording.replay import replay

    run(tmp_path / "rec", mission="skidpad", max_time_s=10.5, record=True)
    same = replay(tmp_path / "rec" / "run.mcap", ("sim",), tmp_path / "same")
    assert same.identical
    for topic in ("gnss/fix", "ekf/state", "planner/path", "controller/command", "can_gateway/can_tx"):
        d = same.topics[topic]
        assert d.recorded > 0 and d.first_difference is None, topic
    assert "sim/imu" not in same.topics  # the replayed node is not compared with itself
    # a what-if: a gentler launch (the car accelerates at its limit here) changes the commands
    changed = replay(tmp_path / "rec" / "run.mcap", ("sim",), tmp_path / "changed",
                     params={"controller": {"a_accel": 3.0}})
    assert changed.topics["controller/command"].first_difference is not None
    assert changed.topics["gnss/fix"].first_difference is None  # upstream of the change


# each track format end to end once: skidpad from PacSim here, acceleration from FSSIM and
# trackdrive from EUFS below (the loaders themselves: tests/test_track_formats.py)
@pytest.mark.parametrize("fmt,ext", [("pacsim", "yaml")])
def test_skidpad_from_a_track_file_on_a_moved_layout(tmp_path, fmt, ext):
    import math

    from fsactors.sim import tracks
    from fsactors.sim.track_formats import save_track

    path = tmp_path / f"skidpad.{ext}"  # not at the origin, not facing east
    save_track(tracks.transform(tracks.skidpad(), 30.0, -12.0, math.radians(35)), path, fmt)
    r = run(tmp_path / "run", mission="skidpad", track=str(path), seed=3)
    assert r["completed"] is True and r["final_as_state"] == "finished"
    assert [lap["timed"] for lap in r["laps"]] == [False, True, False, True]
    assert r["cones_hit"] == 0 and r["off_course"] == 0


def _moved(tmp_path, track, fmt="fssim", ext="yaml"):
    """``track`` saved as a file, moved off the origin and turned (not facing east)."""
    import math

    from fsactors.sim import tracks
    from fsactors.sim.track_formats import save_track

    path = tmp_path / f"{track.name}.{ext}"
    save_track(tracks.transform(track, -40.0, 25.0, math.radians(-120)), path, fmt)
    return str(path)


@pytest.mark.parametrize("where", ["rule layout", "moved file"])
def test_acceleration_completes_and_stops_in_the_zone(tmp_path, where):
    from fsactors.sim import tracks

    track = None if where == "rule layout" else _moved(tmp_path, tracks.acceleration())
    r = run(tmp_path / "run", mission="acceleration", track=track, seed=1)
    assert r["completed"] is True and r["final_as_state"] == "finished"
    assert len(r["laps"]) == 1 and 5.5 < r["laps"][0]["time_s"] < 8.0
    assert r["cones_hit"] == 0 and r["off_course"] == 0 and not r["dnf"]


def test_autocross_completes_one_discovery_lap(tmp_path):
    r = run(tmp_path, mission="autocross", seed=0)
    assert r["completed"] is True and r["final_as_state"] == "finished"
    assert len(r["laps"]) == 1
    assert r["cones_hit"] == 0 and r["off_course"] == 0 and not r["dnf"]


def test_trackdrive_completes_ten_laps_on_a_short_circuit(tmp_path):
    from fsactors.sim import tracks
    from fsactors.sim.track_formats import save_track

    path = tmp_path / "short.csv"  # ~150 m laps keep the 10 laps short
    save_track(tracks.generate(4, "trackdrive", length_m=(140.0, 160.0)), path, "eufs")
    r = run(tmp_path / "run", mission="trackdrive", track=str(path), seed=2)
    assert r["completed"] is True and r["final_as_state"] == "finished"
    laps = [lap["time_s"] for lap in r["laps"]]
    assert len(laps) == 10
    assert max(laps[1:]) < laps[0]  # global laps beat the discovery lap
    assert r["cones_hit"] == 0 and r["off_course"] == 0 and not r["dnf"]
