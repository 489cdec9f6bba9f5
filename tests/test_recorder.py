"""MCAP recorder: Foxglove schemas, lossless replay, crash safety, bad input."""

from __future__ import annotations

import base64
import json
import math
import os
import pickle
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest
from mcap.reader import NonSeekingReader

from fsactors import messages as m
from fsactors.recording import foxglove as fx
from fsactors.recording import generic_json as gj
from fsactors.recording import recorder as recorder_mod
from fsactors.recording.recorder import (Recorder, ReadStats, decode_protobuf, iter_records,
                                         read_messages)
from fsactors.recording.replay_io import read_raw

ROOT = Path(__file__).resolve().parent.parent


def sample_messages(rng: np.random.Generator) -> list[tuple[str, m.Message]]:
    """One message of most kinds, with non-trivial content."""
    img = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    img = cv2.GaussianBlur(img, (7, 7), 0)  # smooth: JPEG error stays small
    return [
        ("ekf/state", m.VehicleState(stamp=0.10, trace=(("gnss", 0.05),), x=3.0, y=-2.0,
                                     yaw=1.2, v=4.5, yaw_rate=0.1, cov=np.diag([1., 2, 3, 4]))),
        ("sim/truth", m.VehicleTruth(stamp=0.10, x=3.1, y=-2.1, yaw=1.19, v=4.4)),
        ("mapper/map", m.ConeMap(stamp=0.20, xy=rng.normal(0, 10, (6, 2)),
                                 color=np.array([0, 1, 2, 3, 4, 0]), ids=np.arange(6),
                                 n_obs=np.full(6, 3), visible=np.array([1, 0, 1, 1, 0, 1], bool))),
        ("perception/cones", m.ConeObservations(stamp=0.25, xy=np.array([[5.0, 1.5], [6.0, -1.5]]),
                                                color=np.array([0, 1]), cov=np.tile(np.eye(2), (2, 1, 1)))),
        ("planner/path", m.Path(stamp=0.30, xy=np.c_[np.arange(5.0), np.arange(5.0) ** 2],
                                speed=np.full(5, 3.0), curvature=np.zeros(5), mode="global",
                                closed=True)),
        ("mapper/boundaries", m.TrackBoundaries(stamp=0.3, left=np.ones((3, 2)), right=np.zeros((3, 2)))),
        ("gnss/fix", m.GnssFix(stamp=0.40, lat_deg=48.137, lon_deg=11.575, alt_m=520.0,
                               fix=m.FixType.RTK_FIXED, h_acc_m=0.03, num_sv=17)),
        ("camera/frame", m.StereoFrame(stamp=0.45, trace=(("camera", 0.45),), left=img)),
        ("ekf/heartbeat", m.Heartbeat(stamp=0.5, node="ekf", lifecycle=m.Lifecycle.ACTIVE,
                                      proc_p50_ms=float("nan"), input_age_s=(("imu", 0.01),),
                                      extra=(("resets", 2),))),
        ("can/rx", m.CanFrames(stamp=0.5, frames=(m.CanFrame(0x520, b"\x01\xff", 0.49),))),
        ("gateway/vcu", m.VcuStatus(stamp=0.5, as_state=m.AsState.READY, faults=frozenset({"b", "a"}))),
        ("master/as", m.AsStatus(stamp=0.6, state=m.AsState.DRIVING, substate="lap", mission="trackdrive")),
        ("sim/imu", m.ImuBatch(stamp=0.6, trace=(("imu", 0.6),), stamps=np.array([0.5975, 0.6]),
                               gyro=np.array([[0.0, 0.0, 0.3], [0.0, 0.0, 0.31]]),
                               accel=np.array([[1.0, 0.2, 9.8], [1.1, 0.2, 9.8]]))),
    ]


def record(path: Path, msgs: list[tuple[str, m.Message]], **kw) -> Recorder:
    with Recorder(path, **kw) as rec:
        for topic, msg in msgs:
            rec.write(topic, msg, msg.stamp)
    return rec


def test_every_payload_matches_its_schema_and_has_the_right_numbers(tmp_path):
    msgs = sample_messages(np.random.default_rng(1))
    rec = record(tmp_path / "a.mcap", msgs)
    assert rec.errors == {} and sum(rec.counts.values()) == len(msgs)
    stats = ReadStats()
    got = {}
    for topic, t, payload in read_messages(tmp_path / "a.mcap", stats=stats):
        got.setdefault(topic, []).append((t, payload))
    assert not stats.truncated and stats.bad == 0
    # every JSON payload validates against its class's schema; the Foxglove ones are the
    # SDK's protobuf messages (they decoded above with the schemas the file carries)
    encodings = {}
    for mtopic, schema_name, enc, _, data in iter_records(tmp_path / "a.mcap"):
        encodings[schema_name] = enc
        if enc == "json":
            cls = getattr(m, schema_name.removeprefix("fsactors."))
            jsonschema.validate(json.loads(data), gj.dataclass_schema(cls))
    assert {n: e for n, e in encodings.items() if n.startswith("foxglove.")} == {
        n: "protobuf" for n in ("foxglove.SceneUpdate", "foxglove.FrameTransform",
                                "foxglove.LocationFix", "foxglove.CompressedImage")}
    assert stats.schema["/mapper/map"] == "foxglove.SceneUpdate"
    assert stats.schema["/tf"] == "foxglove.FrameTransform"
    assert stats.schema["/gnss/fix"] == "foxglove.LocationFix"
    assert stats.schema["/camera/frame"] == "foxglove.CompressedImage"
    assert stats.schema["/ekf/heartbeat"] == "fsactors.Heartbeat"

    # cones: one cylinder per cone at the map position, coloured by class, large orange taller
    cmap = msgs[2][1]
    ent = got["/mapper/map"][0][1]["entities"][0]
    assert ent["frame_id"] == "map" and ent["timestamp"] == "1970-01-01T00:00:00.200Z"
    cyl = ent["cylinders"]
    assert len(cyl) == 6
    np.testing.assert_allclose([[c["pose"]["position"]["x"], c["pose"]["position"]["y"]] for c in cyl],
                               cmap.xy, atol=1e-12)
    assert cyl[0]["color"]["b"] > 0.9 and cyl[1]["color"]["r"] == 1.0 and cyl[1]["color"]["b"] == 0.0
    assert cyl[3]["size"]["z"] == pytest.approx(0.505) and cyl[0]["size"]["z"] == pytest.approx(0.325)
    assert [c["color"]["a"] for c in cyl] == [1.0, 0.5, 1.0, 1.0, 0.5, 1.0]  # unseen: faded
    obs = got["/perception/cones"][0][1]["entities"][0]
    assert obs["frame_id"] == "base_link" and len(obs["cylinders"]) == 2

    # the two states: one map→base_link, one map→base_link_truth; quaternion of the yaw
    tfs = {p["child_frame_id"]: p for _, p in got["/tf"]}
    assert set(tfs) == {"base_link", "base_link_truth"}
    q = tfs["base_link"]["rotation"]
    assert q["z"] == pytest.approx(math.sin(0.6)) and q["w"] == pytest.approx(math.cos(0.6))
    assert tfs["base_link"]["translation"] == {"x": 3.0, "y": -2.0, "z": 0.0}
    car = got["/ekf/state"][0][1]["entities"][0]["cubes"][0]["pose"]["position"]
    assert car["x"] == pytest.approx(3.0 + 0.765 * math.cos(1.2))  # half the ADS-DV wheelbase
    assert got["/ekf/state/fields"][0][1]["v"] == 4.5

    # path: a closed line loop through the waypoints
    line = got["/planner/path"][0][1]["entities"][0]["lines"][0]
    assert line["type"] == "LINE_LOOP" and [p["y"] for p in line["points"]] == [0, 1, 4, 9, 16]

    # GNSS: lat/lon and a diagonal covariance from the horizontal accuracy
    fix = got["/gnss/fix"][0][1]
    assert fix["latitude"] == 48.137 and fix["position_covariance_type"] == "DIAGONAL_KNOWN"
    assert fix["position_covariance"][0] == pytest.approx(0.03 ** 2)

    # image: JPEG of the left image, decodes to the same picture
    jpg = base64.b64decode(got["/camera/frame"][0][1]["data"])
    back = cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_COLOR)
    assert back.shape == (48, 64, 3)
    assert np.abs(back.astype(int) - msgs[7][1].left.astype(int)).mean() < 6.0

    # generic JSON: NaN → null, enums → names, bytes → base64, sets sorted
    hb = got["/ekf/heartbeat"][0][1]
    assert hb["proc_p50_ms"] is None and hb["lifecycle"] == "ACTIVE" and hb["extra"] == [["resets", 2]]
    assert base64.b64decode(got["/can/rx"][0][1]["frames"][0]["data"]) == b"\x01\xff"
    vcu = got["/gateway/vcu"][0][1]
    assert vcu["as_state"] == "READY" and vcu["faults"] == ["a", "b"]
    imu = got["/sim/imu"][0][1]  # a step's IMU samples: arrays as rows, one per sample
    assert imu["stamps"] == [0.5975, 0.6] and imu["gyro"][1] == [0.0, 0.0, 0.31]


def test_raw_channel_gives_back_identical_messages(tmp_path):
    msgs = sample_messages(np.random.default_rng(2))
    record(tmp_path / "r.mcap", msgs, raw_images=True)
    back = list(read_raw(tmp_path / "r.mcap"))
    assert [(t, ts) for t, ts, _ in back] == [(t, msg.stamp) for t, msg in msgs]
    assert [m.digest(x) for _, _, x in back] == [m.digest(x) for _, x in msgs]
    # by default camera frames are not pickled (their JPEG is there); the rest still is
    record(tmp_path / "d.mcap", msgs)
    topics = [t for t, _, _ in read_raw(tmp_path / "d.mcap")]
    assert "camera/frame" not in topics and len(topics) == len(msgs) - 1
    assert [t for t, _, _ in read_raw(tmp_path / "d.mcap", topics={"ekf/state"})] == ["ekf/state"]


def test_driver_callback_records_at_step_times(tmp_path):
    with Recorder(tmp_path / "c.mcap") as rec:
        cb = rec.callback(step_s=0.01)
        for k in range(5):
            cb("ekf/state", k, m.VehicleState(stamp=0.0, x=float(k)))
    got = list(read_raw(tmp_path / "c.mcap"))
    assert [round(t, 9) for _, t, _ in got] == [0.0, 0.01, 0.02, 0.03, 0.04]
    assert [x.x for _, _, x in got] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert rec.counts == {"ekf/state": 5}


def test_a_callback_for_some_topics_records_only_those(tmp_path):
    with Recorder(tmp_path / "t.mcap") as rec:
        cb = rec.callback(step_s=0.01, topics={"camera/frame"})
        cb("ekf/state", 0, m.VehicleState(stamp=0.0, x=1.0))
        cb("camera/frame", 1, m.StereoFrame(stamp=0.01, left=np.zeros((8, 8, 3), np.uint8)))
    assert rec.counts == {"camera/frame": 1}
    assert {t for t, *_ in iter_records(tmp_path / "t.mcap")} == {"/camera/frame"}


def test_a_callback_without_flush_each_reaches_the_file_at_flush(tmp_path):
    """The driver's way: messages of one batch go to the OS together, at ``flush``."""
    path = tmp_path / "b.mcap"
    with Recorder(path) as rec:
        cb = rec.callback(step_s=0.01, flush_each=False)
        cb("ekf/state", 0, m.VehicleState(stamp=0.0, x=0.0))  # with the channels and schemas
        rec.flush()
        size = path.stat().st_size
        cb("ekf/state", 1, m.VehicleState(stamp=0.0, x=1.0))  # ~1.3 kB: in the file's buffer
        assert path.stat().st_size == size
        rec.flush()
        assert path.stat().st_size > size
        assert [x.x for _, _, x in read_raw(path)] == [0.0, 1.0]
    rec.flush()  # closed: nothing to do


def test_the_drivers_flushes_come_when_idle_or_once_per_period(tmp_path, monkeypatch):
    """``on_drained(idle=False)`` (a burst dispatched) flushes only once ``FLUSH_PERIOD_S`` has
    passed since the last flush; ``on_drained(idle=True)`` (nothing arrived) always."""
    clock = [100.0]
    monkeypatch.setattr(recorder_mod.time, "monotonic", lambda: clock[0])
    path = tmp_path / "d.mcap"
    with Recorder(path) as rec:
        cb = rec.callback(step_s=0.01, flush_each=False)
        cb("ekf/state", 0, m.VehicleState(stamp=0.0, x=0.0))
        rec.flush()
        size = path.stat().st_size
        cb("ekf/state", 1, m.VehicleState(stamp=0.0, x=1.0))
        clock[0] += 0.5 * recorder_mod.FLUSH_PERIOD_S
        rec.on_drained(idle=False)
        assert path.stat().st_size == size  # too soon
        clock[0] += 0.5 * recorder_mod.FLUSH_PERIOD_S
        rec.on_drained(idle=False)
        assert path.stat().st_size > size  # the period has passed
        size = path.stat().st_size
        cb("ekf/state", 2, m.VehicleState(stamp=0.0, x=2.0))
        rec.on_drained(idle=True)  # at once
        assert path.stat().st_size > size
        assert [x.x for _, _, x in read_raw(path)] == [0.0, 1.0, 2.0]


def test_plain_messages_wait_in_the_queue_and_keep_their_order(tmp_path):
    """With ``flush_each=False`` a message with its pickle is queued until the flush (not
    counted, not in the file); one without (it may view shared memory) is written at once,
    after what was queued; close writes what is still queued."""
    path = tmp_path / "q.mcap"
    raw: list[bytes | None] = [None]
    rec = Recorder(path)
    cb = rec.callback(step_s=0.01, raw=lambda: raw[0], flush_each=False)

    def send(k: int, plain: bool) -> None:
        msg = m.VehicleState(stamp=k * 0.01, x=float(k))
        raw[0] = pickle.dumps(msg, protocol=5) if plain else None
        cb("ekf/state", k, msg)

    send(0, True)
    send(1, True)
    assert rec.counts == {} and not list(read_raw(path))
    with pytest.raises(ValueError, match="log_time_s"):
        cb("ekf/state", -1, m.VehicleState(stamp=0.0))  # refused at once, not at the flush
    rec.flush()
    assert rec.counts == {"ekf/state": 2}
    assert [x.x for _, _, x in read_raw(path)] == [0.0, 1.0]
    send(2, True)
    send(3, False)  # written now, after 2
    rec.flush()
    assert [x.x for _, _, x in read_raw(path)] == [0.0, 1.0, 2.0, 3.0]
    send(4, True)
    rec.close()
    assert [x.x for _, _, x in read_raw(path)] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert rec.counts == {"ekf/state": 5}
    with pytest.raises(ValueError, match="closed"):
        send(5, True)


WRITER = textwrap.dedent("""
    import sys, numpy as np
    from fsactors import messages as m
    from fsactors.recording.recorder import Recorder
    rec = Recorder(sys.argv[1])
    rng = np.random.default_rng(0)
    k = 0
    while True:
        t = k * 0.01
        rec.write("ekf/state", m.VehicleState(stamp=t, x=float(k)), t)
        if k % 3 == 0:
            rec.write("mapper/map", m.ConeMap(stamp=t, xy=rng.normal(size=(40, 2)),
                      color=np.zeros(40, int), ids=np.arange(40), n_obs=np.ones(40, int),
                      visible=np.ones(40, bool)), t)
        print(k, flush=True)
        k += 1
""")


def test_file_of_a_sigkilled_writer_reads_back(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        last = -1
        while last < 300:
            line = proc.stdout.readline()
            if not line:
                pytest.fail(f"writer exited early: {proc.communicate(timeout=10)[1][-2000:]}")
            last = int(line)
        proc.send_signal(signal.SIGKILL)  # no close(): no summary, no footer, maybe a torn record
    finally:
        proc.kill()
        proc.wait(timeout=10)
    # mcap's own non-seeking reader reads the prefix (it only fails at the missing footer)
    n = 0
    with open(path, "rb") as f:
        with pytest.raises(Exception):
            for _schema, channel, _msg in NonSeekingReader(f).iter_messages(log_time_order=False):
                n += channel.topic == "/fsactors/raw/ekf/state"
    assert n >= 301
    stats = ReadStats()
    states = [x for t, _, x in read_raw(path, stats=stats) if t == "ekf/state"]
    assert stats.truncated and stats.bad == 0
    assert len(states) == n  # every state write() returned from is in the file, in order
    assert [s.x for s in states] == [float(k) for k in range(len(states))]
    assert stats.counts["/mapper/map"] >= 101


def test_truncation_anywhere_keeps_every_whole_message(tmp_path):
    path = tmp_path / "full.mcap"
    ends = []  # file size after each write() returned
    with Recorder(path) as rec:
        for k in range(20):
            rec.write("ekf/state", m.VehicleState(stamp=k * 0.1, x=float(k)), k * 0.1)
            ends.append(path.stat().st_size)
    data = path.read_bytes()
    rng = np.random.default_rng(3)
    cuts = sorted(rng.integers(ends[0] - 50, ends[-1] + 1, 30))
    for cut in cuts:
        (tmp_path / "cut.mcap").write_bytes(data[:cut])
        stats = ReadStats()
        got = [x.x for _, _, x in read_raw(tmp_path / "cut.mcap", stats=stats)]
        expected = sum(e <= cut for e in ends)
        # every whole write (each ends a chunk), in order; and the next one where the cut falls
        # in the message indexes after its chunk only
        assert got == [float(k) for k in range(len(got))], cut
        assert expected <= len(got) <= expected + 1, cut
        assert stats.bad == 0 and stats.truncated
    full = ReadStats()
    assert len(list(read_raw(path, stats=full))) == 20 and not full.truncated


def test_bad_input_is_rejected_or_counted(tmp_path):
    rec = Recorder(tmp_path / "b.mcap")
    with pytest.raises(ValueError, match="log_time_s"):
        rec.write("ekf/state", m.VehicleState(stamp=0.0), float("nan"))
    with pytest.raises(ValueError, match="log_time_s"):
        rec.write("ekf/state", m.VehicleState(stamp=0.0), -1.0)
    with pytest.raises(TypeError, match="Message"):
        rec.write("ekf/state", {"x": 1}, 0.0)
    # a malformed cone map (3 positions, 2 colours) cannot be drawn: counted, still kept raw
    bad = m.ConeMap(stamp=1.0, xy=np.zeros((3, 2)), color=np.zeros(2, int))
    rec.write("mapper/map", bad, 1.0)
    assert "3 cone positions but 2 colours" in rec.last_error
    rec.write("camera/frame", m.StereoFrame(stamp=1.0), 1.0)  # empty image: no JPEG
    assert rec.errors == {"mapper/map": 1, "camera/frame": 1}
    assert rec.last_error.startswith("camera/frame: ValueError")
    rec.close()
    with pytest.raises(ValueError, match="closed"):
        rec.write("ekf/state", m.VehicleState(stamp=0.0), 0.0)
    assert [t for t, _, _ in read_raw(tmp_path / "b.mcap")] == ["mapper/map"]
    assert rec.counts == {"mapper/map": 1, "camera/frame": 1}
    # not an MCAP file at all: a clear error
    (tmp_path / "junk.mcap").write_bytes(b"hello, not an mcap file")
    with pytest.raises(ValueError, match="not an MCAP file"):
        list(read_messages(tmp_path / "junk.mcap"))


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


def test_raw_records_that_are_not_messages_are_refused(tmp_path):
    path = tmp_path / "evil.mcap"
    rec = Recorder(path)
    rec.write("ekf/state", m.VehicleState(stamp=0.0, x=1.0), 0.0)
    # forge three raw records (given as the message's pickle): code execution on load, a
    # harmless non-message, garbage
    for k, forged in enumerate([pickle.dumps(_Evil()), pickle.dumps(("not", "a", "message")),
                                b"\x80\x05garbage"]):
        rec.write("ekf/state", m.VehicleState(stamp=0.0, x=9.0), 0.01 * (k + 1), raw=forged)
    rec.write("ekf/state", m.VehicleState(stamp=0.1, x=2.0), 0.1)
    rec.close()
    stats = ReadStats()
    got = [x.x for _, _, x in read_raw(path, stats=stats)]
    assert got == [1.0, 2.0] and stats.bad == 3


def test_heartbeats_are_thinned_to_10_hz_and_kept_on_every_change(tmp_path):
    rec = Recorder(tmp_path / "hb.mcap")
    write = rec.callback(0.01)
    for k in range(100):  # 1 s of 10 ms steps; ekf not ok from step 42 to 44
        write("ekf/heartbeat", k, m.Heartbeat(stamp=k * 0.01, node="ekf", seq=k,
                                              ok=not 42 <= k <= 44))
        write("ekf/state", k, m.VehicleState(stamp=k * 0.01))
    rec.close()
    assert rec.counts["ekf/state"] == 100  # data topics in full
    # every 0.1 s per node and at each change: steps 0..40 by 10, 42 (not ok), 45 (ok again),
    # then 55..95 by 10
    assert rec.counts["ekf/heartbeat"] == 12 and rec.heartbeats_thinned == 88


def _every_message_kind(rng: np.random.Generator) -> list[m.Message]:
    """Each message class with its defaults, plus the samples above (non-trivial values)."""
    kinds = [cls for cls in vars(m).values() if isinstance(cls, type)
             and issubclass(cls, m.Message) and cls is not m.Message]
    return [cls(stamp=0.5) for cls in kinds] + [msg for _, msg in sample_messages(rng)] + [
        m.ConeMap(stamp=1.0, xy=np.array([[1.0, np.nan], [2.5, -1e-7]]), color=np.array([0, 1]),
                  ids=np.arange(2), n_obs=np.ones(2, int), visible=np.ones(2, bool)),
        m.GnssFix(stamp=1.0, lat_deg=float("inf"), fix=m.FixType.NONE),
        m.VehicleState(stamp=1.0, x=np.float32(0.1), v=np.float64("nan"),
                       cov=np.eye(4)[:, ::2]),  # off-hint scalar types, non-contiguous array
        m.MissionStatus(stamp=1.0, lap_times_s=(6.1, float("nan"))),
    ]


def test_fast_json_is_the_same_document_as_the_reference_conversion():
    """The orjson path (per-field plan) gives exactly ``to_jsonable``'s view of every kind."""
    for msg in _every_message_kind(np.random.default_rng(3)):
        got = json.loads(gj.generic_json("/x", msg).payload)
        want = json.loads(json.dumps(gj.to_jsonable(msg), allow_nan=False))
        assert got == _approx(want), type(msg).__name__


def _approx(v):
    """Floats compared to 1e-6 relative (float32 values print shorter through orjson)."""
    if isinstance(v, float):
        return pytest.approx(v, rel=1e-6, abs=1e-12)
    if isinstance(v, list):
        return [_approx(x) for x in v]
    if isinstance(v, dict):
        return {k: _approx(x) for k, x in v.items()}
    return v


def _decoded(e) -> dict:
    """A Foxglove record (protobuf) as a dict."""
    return decode_protobuf(e.schema.name, e.schema.data, e.payload)


def test_scene_points_and_cylinders_keep_every_finite_point():
    xy = np.array([[1.0, 2.0], [np.nan, 0.0], [-3.25e-5, 1e17], [4.0, np.inf], [5.0, 6.0]])
    line = _decoded(fx.to_foxglove("p", m.Path(stamp=1.0, xy=xy, speed=np.ones(5),
                                                curvature=np.zeros(5)))[0])
    pts = line["entities"][0]["lines"][0]["points"]
    assert pts == [{"x": 1.0, "y": 2.0, "z": 0.02}, {"x": -3.25e-5, "y": 1e17, "z": 0.02},
                   {"x": 5.0, "y": 6.0, "z": 0.02}]
    empty = _decoded(fx.to_foxglove("p", m.Path(stamp=1.0, xy=np.zeros((0, 2)), speed=np.ones(0),
                                                 curvature=np.zeros(0)))[0])
    assert empty["entities"][0]["lines"][0]["points"] == []
    cones = _decoded(fx.to_foxglove("c", m.ConeObservations(
        stamp=1.0, xy=xy, color=np.array([0, 1, 3, 2, 9]), cov=np.tile(np.eye(2), (5, 1, 1))))[0])
    cyl = cones["entities"][0]["cylinders"]
    assert [(c["pose"]["position"]["x"], c["size"]["z"]) for c in cyl] == \
        [(1.0, 0.325), (-3.25e-5, 0.505), (5.0, 0.325)]  # unknown colour 9 drawn as a small cone
    assert cyl[2]["color"] == {"r": 0.6, "g": 0.6, "b": 0.6, "a": 1.0}


def test_summary_statistics_count_every_message(tmp_path):
    """The footer's Statistics agree with the records."""
    from mcap.reader import make_reader

    msgs = sample_messages(np.random.default_rng(2))
    record(tmp_path / "s.mcap", msgs)
    per_channel: dict[int, int] = {}
    times = []
    with open(tmp_path / "s.mcap", "rb") as f:
        reader = make_reader(f)
        for _, channel, msg in reader.iter_messages():
            per_channel[channel.id] = per_channel.get(channel.id, 0) + 1
            times.append(msg.log_time)
        st = reader.get_summary().statistics
    assert st.message_count == sum(per_channel.values()) > len(msgs)
    assert dict(st.channel_message_counts) == per_channel
    assert (st.message_start_time, st.message_end_time) == (min(times), max(times)) \
        == (100_000_000, 600_000_000)


def _summary(path: Path):
    from mcap.reader import make_reader

    per_channel: dict[int, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _, channel, _ in reader.iter_messages():
            per_channel[channel.id] = per_channel.get(channel.id, 0) + 1
        summary = reader.get_summary()
    return summary, per_channel


def test_records_encoded_elsewhere_make_one_file(tmp_path):
    """Two hosts' encoders (ids of their own) and the recorder's own writes, interleaved: one
    valid file, every message read back, counted and in the summary; an id defined twice
    differently is refused and nothing of it written."""
    from fsactors.recording import mcap_records as mr
    from fsactors.recording.mcap_records import RecordEncoder, encoder_ids

    msgs = sample_messages(np.random.default_rng(5))
    rec = Recorder(tmp_path / "h.mcap")
    hosts = [RecordEncoder(encoder_ids(0)), RecordEncoder(encoder_ids(1))]
    for i, (topic, msg) in enumerate(msgs):
        if i % 3 == 2:
            rec.write(topic, msg, msg.stamp, flush=False)
            continue
        enc = hosts[i % 3]
        enc.encode(topic, msg, round(msg.stamp * 1e9))
        summary, records = enc.take()
        rec.append(pickle.dumps(summary), pickle.dumps(records))
    assert hosts[0].take()[1] == ([], [], [])  # taken
    clash = RecordEncoder(encoder_ids(0))  # a second encoder on host 0's ids: other topics
    clash.encode("other/topic", m.ControlCommand(stamp=0.7, steer=1.0), 700_000_000)
    summary, records = clash.take()
    rec.flush()
    size = (tmp_path / "h.mcap").stat().st_size
    with pytest.raises(ValueError, match="defined twice"):
        rec.append(pickle.dumps(summary), pickle.dumps(records))
    rec.flush()
    assert (tmp_path / "h.mcap").stat().st_size == size
    ranges = {(cid - 1) // mr.IDS_PER_ENCODER for cid in rec._file.defs}
    assert ranges == {0, 1, 2}  # the recorder's own ids and both hosts'
    rec.close()
    with pytest.raises(ValueError, match="closed"):
        rec.append(pickle.dumps(summary), pickle.dumps(records))
    got = [(t, msg) for t, _, msg in read_raw(tmp_path / "h.mcap")]
    want = [(t, msg) for t, msg in msgs if t != "camera/frame"]  # frames: JPEG only
    assert [t for t, _ in got] == [t for t, _ in want]
    assert all(m.digest(a) == m.digest(b) for (_, a), (_, b) in zip(got, want))
    assert rec.counts == {t: 1 for t, _ in msgs} and "other/topic" not in rec.counts
    summary, per_channel = _summary(tmp_path / "h.mcap")
    st = summary.statistics
    assert dict(st.channel_message_counts) == per_channel
    assert st.message_count == sum(per_channel.values())
    assert set(summary.channels) == set(per_channel)
    assert summary.chunk_indexes  # indexed


def test_an_encoder_out_of_ids_counts_what_it_cannot_record():
    from fsactors.recording import mcap_records as mr

    enc = mr.RecordEncoder(1)
    for k in range(mr.IDS_PER_ENCODER):  # one raw channel per topic: the ids run out
        enc.encode(f"n{k}/out", m.Heartbeat(stamp=0.0, node="n"), 0)
    _, by_topic, errors, _ = enc.take()[0]
    recorded = sum(by_topic.values())
    assert recorded < mr.IDS_PER_ENCODER
    assert sum(errors.values()) == mr.IDS_PER_ENCODER - recorded
    assert "more than 1000 MCAP channels" in enc.last_error
    with pytest.raises(ValueError, match="run out"):
        mr.encoder_ids(64)


RECORDED_GRAPH = """
clock: {mode: lockstep, step_s: 0.01}
nodes:
  src: {kind: source, group: a, params: {rate_hz: 100}}
  r: {kind: relay, group: b, inputs: {in: src/out}}
  sink: {kind: sink, group: b, inputs: {in: r/out}}
  cam: {kind: frame_source, group: c, params: {rate_hz: 10}}
"""


def _recorded_run(tmp_path, clock: str, sim_s: float, **run_kw):
    """RECORDED_GRAPH run on Ray with the hosts recording: (driver, recorder, messages the
    driver got per topic)."""
    from fsactors.graph.validate import validate_graph
    from fsactors.graph.yaml_io import load_merged
    from fsactors.runtime.driver import Driver
    from fsactors.runtime.runs import cleanup_run, make_run

    p = tmp_path / "g.yaml"
    p.write_text(textwrap.dedent(RECORDED_GRAPH).replace("lockstep", clock))
    data, origin = load_merged(p)
    g = validate_graph(data, p.resolve(), origin)
    run = make_run(g, record_mcap=True, **run_kw)
    rec = Recorder(tmp_path / "run.mcap")
    write = rec.callback(run.step_s if clock == "lockstep" else None,
                         raw=lambda: driver.last_raw, flush_each=False)
    seen: dict[str, int] = {}

    def on_message(topic: str, step: int, msg: m.Message) -> None:
        seen[topic] = seen.get(topic, 0) + 1
        if topic == "cam/out":
            write(topic, step, msg)

    driver = Driver(g, data, run, on_message=on_message, on_records=rec.append,
                    on_drained=rec.on_drained, restart_policy=lambda group, t: True)
    try:
        driver.start()
        if clock == "wall":
            driver.run_wall(lambda d: False, sim_s)
        else:
            driver.run_lockstep(lambda d: False, sim_s)
    finally:
        driver.shutdown()
        cleanup_run(run)
        rec.close()
    return driver, rec, seen


def _raw_counts(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    for topic, _, _ in read_raw(path):
        counts[topic] = counts.get(topic, 0) + 1
    return counts


@pytest.mark.usefixtures("ray_cluster")
def test_a_run_records_on_its_hosts_and_the_frames_on_the_driver(tmp_path):
    """record_mcap on Ray: each host records its topics and heartbeats, the driver the camera
    frames and appends the rest; a host that crashed and restarted records under new ids (on the
    same channels of the file). The file has every message, the summary counts them."""
    from fsactors.runtime.faults import Fault
    from fsactors.recording.mcap_records import recorded_by_driver

    driver, rec, seen = _recorded_run(tmp_path, "lockstep", 0.6,
                                      faults=(Fault.parse("r:crash@0.3"),))
    assert recorded_by_driver(driver.graph) == {"cam/out"}
    assert [e.what for e in driver.stats.events] == ["died", "restarted"]
    assert set(seen) == {"cam/out"}  # the driver was sent the frames only
    counts = _raw_counts(tmp_path / "run.mcap")
    assert 61 <= counts["src/out"] <= 64  # steps 0..60, hosts up to 3 steps ahead
    assert 40 <= counts["r/out"] < counts["src/out"]  # r's host was down for a few steps
    assert counts["r/out"] == counts["sink/seen"]
    # r's host sends its records as it crashes: every step before the crash is kept
    r_times = sorted(t for topic, t, _ in read_raw(tmp_path / "run.mcap") if topic == "r/out")
    before = [t for t in r_times if t < 0.3 - 1e-9]
    assert before == [round(0.01 * k, 2) for k in range(len(before))]  # no gap before the loss
    assert before[-1] >= 0.3 - 0.01 - 1e-9
    for node in ("src", "r", "sink", "cam"):  # 10 Hz per node (and on each change)
        assert 6 <= counts[f"{node}/heartbeat"] <= 12, node
    images = sum(1 for topic, *_ in iter_records(tmp_path / "run.mcap") if topic == "/cam/out")
    assert images == seen["cam/out"] == rec.counts["cam/out"] and 7 <= images <= 8
    assert {t: n for t, n in rec.counts.items() if t != "cam/out"} == counts
    summary, per_channel = _summary(tmp_path / "run.mcap")
    assert dict(summary.statistics.channel_message_counts) == per_channel
    r_channels = {c.id for c in summary.channels.values() if c.topic == "/fsactors/raw/r/out"}
    assert len(r_channels) == 1  # both incarnations of r's host log on the one channel


@pytest.mark.usefixtures("ray_cluster")
def test_a_wall_clock_run_records_on_its_hosts(tmp_path):
    """The same on the wall clock (the car's): every topic and heartbeat in the file, log times
    on the run clock and in order per topic, the summary counting them."""
    driver, rec, seen = _recorded_run(tmp_path, "wall", 1.5)
    counts = _raw_counts(tmp_path / "run.mcap")
    assert 80 <= counts["src/out"] <= 170  # 100 Hz for ~1.5 s (a VM may stall)
    assert 0 < counts["sink/seen"] <= counts["r/out"] <= counts["src/out"]
    assert {f"{n}/heartbeat" for n in ("src", "r", "sink", "cam")} <= set(counts)
    assert rec.counts["cam/out"] == seen["cam/out"] > 5
    times: dict[str, list[float]] = {}
    for topic, t, _ in read_raw(tmp_path / "run.mcap"):
        times.setdefault(topic, []).append(t)
    assert all(ts == sorted(ts) and 0 <= ts[0] and ts[-1] < 10 for ts in times.values())
    summary, per_channel = _summary(tmp_path / "run.mcap")
    assert dict(summary.statistics.channel_message_counts) == per_channel


def test_point_lists_are_converted_once_per_content():
    """A point list seen again (another array, same numbers; NaN rows too) reuses its line; a
    changed one, even changed in place, or one of another look is made anew; the oldest is
    forgotten."""
    import foxglove.messages as fm

    def points(line) -> list:
        scene = fm.SceneUpdate(entities=[fm.SceneEntity(lines=[line])])
        return decode_protobuf("foxglove.SceneUpdate", fm.SceneUpdate.get_schema().data,
                               scene.encode())["entities"][0]["lines"][0]["points"]

    fx._RECENT_LINES = fx._Recent(size=2)
    blue = (0.0, 0.0, 1.0, 1.0)
    xy = np.array([[0.0, 1.0], [np.nan, 2.0], [3.5, -4.0]])
    orig = xy.copy()
    first = fx._line(xy, blue)
    assert points(first) == [{"x": 0.0, "y": 1.0, "z": 0.02}, {"x": 3.5, "y": -4.0, "z": 0.02}]
    assert fx._line(orig, blue) is first
    assert fx._line(xy, blue, z=0.5) is not first  # another height
    xy[0, 0] = 9.0  # in place
    changed = fx._line(xy, blue)
    assert changed is not first and points(changed)[0]["x"] == 9.0
    again = fx._line(orig, blue)  # pushed out by the two since (size 2): made anew
    assert again is not first and points(again) == points(first)


def test_the_recording_benchmark_probe_attaches_through_the_hooks(tmp_path, monkeypatch):
    """bench/recording.py measures the hosts' share through bench/hostprobe/recording_probe.py,
    which every host attaches by name (RunInfo.host_hooks) around its recording's hooks: in a
    recording host it counts CPU and batches and reports when the loop ends; elsewhere it stays
    out."""
    from fsactors.recording.mcap_records import encoder_ids
    from fsactors.graph.yaml_io import load_merged
    from fsactors.runtime.inprocess import InProcess

    monkeypatch.syspath_prepend(str(ROOT / "bench" / "hostprobe"))
    monkeypatch.setenv("FSACTORS_RECORDING_PROBE", str(tmp_path))
    p = tmp_path / "g.yaml"
    p.write_text(textwrap.dedent(RECORDED_GRAPH))
    data, _ = load_merged(p)
    for record in (True, False):
        run = InProcess(data, p.resolve(), record_mcap=record, record_first_id=encoder_ids(0),
                        host_hooks=("recording_probe:attach",))
        try:
            hooks = run.host.hooks
            assert len(hooks.on_step_done) == (3 if record else 0)  # start, recording, stop
            run.run_for(0.5)
            hooks.exit()
        finally:
            run.close()
    (report,) = [json.loads(f.read_text()) for f in tmp_path.glob("*.json")]
    assert report["group"] == "all" and report["pid"] == os.getpid()
    assert report["recording_cpu_s"] > 0 and len(report["batch_ms"]) >= 4  # every 0.1 s
