"""Missions end to end on the session's Ray cluster, in lockstep simulation: the report a team
reads, the AS states, and the EBS on faults (issues 2, 3, 10)."""

from __future__ import annotations

import json
import math

import pytest

from fsactors.app.mission_run import RunError, RunOptions, run_mission
from fsactors.causes import EmergencyCause, NodeFailure, parse_emergency_reason
from fsactors.runtime.driver import TICK_WINDOW
from fsactors.sim import tracks
from fsactors.sim.track_formats import save_track
from tests.helpers.ahead import RAY_RUN_CORES, Runs, join_ray, takes, wanted

pytestmark = [pytest.mark.usefixtures("ray_cluster"), pytest.mark.slow]

MOVING_AT_S = 10.5  # the car leaves the line at ~9.2 s (Go 6 s after Ready, then 3 s R2D hold)
CRASHED = ["ekf", "mapper", "planner", "controller", "master"]
TRACE_SEEDS = (5, 5, 6)


def run(tmp_path, **kw):
    kw.setdefault("record", False)  # recording has its own test; it costs the driver CPU
    return run_mission(RunOptions(out=tmp_path, **kw))


def _track_files(d) -> dict[str, str]:
    """The track files of the runs from files: moved off the origin and turned (not facing
    east), and a short circuit."""
    files = {"skidpad_pacsim": d / "skidpad.yaml", "acceleration": d / "acceleration.yaml",
             "trackdrive": d / "short.csv"}
    save_track(tracks.transform(tracks.skidpad(), 30.0, -12.0, math.radians(35)),
               files["skidpad_pacsim"], "pacsim")
    save_track(tracks.transform(tracks.acceleration(), -40.0, 25.0, math.radians(-120)),
               files["acceleration"], "fssim")
    # ~150 m laps keep the 10 laps short
    save_track(tracks.generate(4, "trackdrive", length_m=(140.0, 160.0)), files["trackdrive"], "eufs")
    return {k: str(v) for k, v in files.items()}


def _runs(f: dict[str, str]) -> dict[str, dict]:
    """Every mission run of the module: its key and its options."""
    skid = {"mission": "skidpad"}
    crash = {f"crash_{n}": {**skid, "faults": (f"{n}:crash@{MOVING_AT_S}",)} for n in CRASHED}
    return {
        "skidpad": {**skid, "record": True},
        "ebs_test": {"mission": "ebs_test"},
        **crash,
        "vision_crash_detector": {**skid, "perception": "vision",
                                  "faults": (f"detector:crash@{MOVING_AT_S}",)},
        **{f"controller_{k}": {**skid, "faults": (f"controller:{k}@{MOVING_AT_S}",)}
           for k in ("hang", "nan")},
        "gateway_crash": {**skid, "faults": (f"can_gateway:crash@{MOVING_AT_S}",)},
        # the first trace run is recorded too: the replay test replays it, and its trace must
        # still be the unrecorded same-seed run's
        **{f"trace{i}": {**skid, "seed": seed, "max_time_s": 11.0, "trace": True,
                         "record": i == 0} for i, seed in enumerate(TRACE_SEEDS)},
        # one full skidpad for the crashes in Ready and the track file: the restarts are over
        # before the car moves, and the file's checks are a clean run's
        "skidpad_file_pacsim": {**skid, "track": f["skidpad_pacsim"], "seed": 3,
                                "faults": ("ekf:crash@3.0", "master:crash@4.0")},
        "acceleration_rule layout": {"mission": "acceleration", "seed": 1},
        "acceleration_moved file": {"mission": "acceleration", "track": f["acceleration"], "seed": 1},
        "autocross": {"mission": "autocross", "seed": 0},
        "trackdrive": {"mission": "trackdrive", "track": f["trackdrive"], "seed": 2},
    }


class Missions:
    """The module's runs side by side, each in its own folder under ``root``."""

    def __init__(self, request, root, address: str):
        self.root = root
        jobs = {k: (_run_in, (root / k, kw)) for k, kw in _runs(_track_files(root)).items()}
        # the ten laps first: started last, they would run on alone at the end
        keys = sorted(wanted(request), key=lambda k: k != "trackdrive")
        self.runs = Runs(jobs, keys, join_ray, (address,), RAY_RUN_CORES)

    def report(self, key: str) -> dict:
        return self.runs.result(key)

    def out(self, key: str):
        return self.root / key


def _run_in(out, kw: dict) -> dict:
    return run(out, **kw)


@pytest.fixture(scope="module")
def missions(request, ray_cluster, tmp_path_factory):
    m = Missions(request, tmp_path_factory.mktemp("e2e"),
                 ray_cluster.get_runtime_context().gcs_address)
    yield m
    m.runs.close()


@takes(lambda: ["skidpad"])
def test_skidpad_completes(missions):
    r = missions.report("skidpad")
    tmp_path = missions.out("skidpad")
    assert json.loads((tmp_path / "report.json").read_text()) == r
    assert r["completed"] is True
    assert r["final_as_state"] == "finished"
    assert [lap["timed"] for lap in r["laps"]] == [False, True, False, True]
    assert all(5.0 < lap["time_s"] < 8.0 for lap in r["laps"])
    assert r["cones_hit"] == 0 and r["off_course"] == 0 and r["cones_hit_xy"] == []
    assert r["ebs_triggered"] is False and r["ebs_reaction_ms"] is None
    # the FS score: the mean of the timed laps, full points alone, and its table beside
    sc = r["score"]
    mean = (r["laps"][1]["time_s"] + r["laps"][3]["time_s"]) / 2
    assert sc["run_time_s"] == pytest.approx(mean, abs=2e-3) == sc["corrected_time_s"]
    assert not sc["dq"] and sc["points"] == sc["points_max"] == 75.0
    assert f"{sc['corrected_time_s']:.3f} s" in (tmp_path / "score.md").read_text()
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
    # and the file is small, chunked, zstd-compressed and indexed (the mcap package's reader)
    from mcap.reader import make_reader

    assert (tmp_path / "run.mcap").stat().st_size <= 25e6
    with open(tmp_path / "run.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.chunk_indexes) > 10
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert summary.statistics.message_count > sum(counts.values())  # and the Foxglove channels


@takes(lambda: ["ebs_test"])
def test_ebs_test_ends_in_emergency_with_stop_distance(missions):
    r = missions.report("ebs_test")
    assert r["completed"] is True
    assert r["final_as_state"] == "emergency"
    assert r["ebs_triggered"] is True
    # RES E-stop at 10 m/s: v²/(2·a_ebs) = 100 / 18 ≈ 5.6 m (plus the VCU's reaction)
    assert 4.5 < r["stop_distance_m"] < 8.0


@takes(lambda node: [f"crash_{node}"])
@pytest.mark.parametrize("node", CRASHED)
def test_crash_in_driving_triggers_ebs_within_50ms(missions, node):
    r = missions.report(f"crash_{node}")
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


@takes(lambda node: [f"vision_crash_{node}"])
@pytest.mark.parametrize("node", ["detector"])  # the vision nodes share one actor
def test_vision_crash_in_driving_triggers_ebs_within_50ms(missions, node):
    r = missions.report(f"vision_crash_{node}")
    assert r["final_as_state"] == "emergency"
    assert r["ebs_triggered"] is True
    assert r["ebs_reaction_ms"] is not None and r["ebs_reaction_ms"] <= 50.0
    assert "perception" in r["placement"]


@takes(lambda kind: [f"controller_{kind}"])
@pytest.mark.parametrize("kind", ["hang", "nan"])
def test_hang_and_nan_in_driving_trigger_ebs(missions, kind):
    r = missions.report(f"controller_{kind}")
    assert r["final_as_state"] == "emergency"
    assert r["ebs_triggered"] is True
    assert r["ebs_reaction_ms"] is not None and r["ebs_reaction_ms"] <= 50.0


@takes(lambda: ["gateway_crash"])
def test_gateway_crash_trips_the_vcu_comms_loss(missions):
    r = missions.report("gateway_crash")
    assert r["final_as_state"] == "emergency"
    assert r["ebs_triggered"] is True
    assert r["estop_request_t_s"] is None  # nobody asked: the VCU's own 100 ms timeout braked
    assert 90.0 <= r["ebs_reaction_ms"] <= 130.0


@takes(lambda: ["skidpad_file_pacsim"])
def test_crash_in_ready_restarts_and_the_mission_completes(missions):
    # the EKF's and the master's hosts each crash in Ready (one run for both, the track file
    # test's: a full skidpad each is 30 s of the suite): each is restarted, the restarted
    # master rejoins the VCU's READY and takes its Go (no fresh 5 s hold), and the mission
    # completes
    r = missions.report("skidpad_file_pacsim")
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


@takes(lambda: [f"trace{i}" for i in range(len(TRACE_SEEDS))])
def test_same_seed_same_trace_other_seed_other_noise(missions):
    """Lockstep on Ray: the same mission and seed give an identical message trace (every topic,
    stamp and content digest, in order); another seed changes the sensor noise."""
    traces = []
    for i in range(len(TRACE_SEEDS)):
        missions.report(f"trace{i}")
        traces.append(json.loads((missions.out(f"trace{i}") / "trace.json").read_text()))
    a, b, c = ([tuple(e[:1] + e[2:]) for e in t] for t in traces)  # drop the host name
    assert len(a) > 15_000
    assert a == b
    assert a != c
    imu = lambda t: [e for e in t if e[1] == "sim/imu"]  # noqa: E731
    assert [e[2] for e in imu(a)] == [e[2] for e in imu(c)]  # same sample times...
    assert [e[3] for e in imu(a)] != [e[3] for e in imu(c)]  # ...other noise


@takes(lambda: ["trace0"])
def test_replay_reproduces_a_recorded_run_and_shows_a_change(missions, tmp_path):
    from fsactors.recording.replay import replay

    missions.report("trace0")
    rec = missions.out("trace0") / "run.mcap"
    same = replay(rec, ("sim",), tmp_path / "same")
    assert same.identical
    for topic in ("gnss/fix", "ekf/state", "planner/path", "controller/command", "can_gateway/can_tx"):
        d = same.topics[topic]
        assert d.recorded > 0 and d.first_difference is None, topic
    assert "sim/imu" not in same.topics  # the replayed node is not compared with itself
    # a what-if: a gentler launch (the car accelerates at its limit here) changes the commands
    changed = replay(rec, ("sim",), tmp_path / "changed",
                     params={"controller": {"a_accel": 3.0}})
    assert changed.topics["controller/command"].first_difference is not None
    assert changed.topics["gnss/fix"].first_difference is None  # upstream of the change


# each track format end to end once: skidpad from PacSim here, acceleration from FSSIM and
# trackdrive from EUFS below (the loaders themselves: tests/test_track_formats.py)
@takes(lambda fmt: [f"skidpad_file_{fmt}"])
@pytest.mark.parametrize("fmt", ["pacsim"])
def test_skidpad_from_a_track_file_on_a_moved_layout(missions, fmt):
    r = missions.report(f"skidpad_file_{fmt}")  # not at the origin, not facing east
    assert r["completed"] is True and r["final_as_state"] == "finished"
    assert [lap["timed"] for lap in r["laps"]] == [False, True, False, True]
    assert r["cones_hit"] == 0 and r["off_course"] == 0


@takes(lambda where: [f"acceleration_{where}"])
@pytest.mark.parametrize("where", ["rule layout", "moved file"])
def test_acceleration_completes_and_stops_in_the_zone(missions, where):
    r = missions.report(f"acceleration_{where}")
    assert r["completed"] is True and r["final_as_state"] == "finished"
    assert len(r["laps"]) == 1 and 5.5 < r["laps"][0]["time_s"] < 8.0
    assert r["cones_hit"] == 0 and r["off_course"] == 0 and not r["dnf"]


@takes(lambda: ["autocross"])
def test_autocross_completes_one_discovery_lap(missions):
    r = missions.report("autocross")
    assert r["completed"] is True and r["final_as_state"] == "finished"
    assert len(r["laps"]) == 1
    assert r["cones_hit"] == 0 and r["off_course"] == 0 and not r["dnf"]


@takes(lambda: ["trackdrive"])
def test_trackdrive_completes_ten_laps_on_a_short_circuit(missions):
    r = missions.report("trackdrive")
    assert r["completed"] is True and r["final_as_state"] == "finished"
    laps = [lap["time_s"] for lap in r["laps"]]
    assert len(laps) == 10
    assert max(laps[1:]) < laps[0]  # global laps beat the discovery lap
    assert r["cones_hit"] == 0 and r["off_course"] == 0 and not r["dnf"]
