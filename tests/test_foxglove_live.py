"""Live view: the recorder's messages served to Foxglove through foxglove-sdk's WebSocket server
(``fsactors start --foxglove PORT``), read by a WebSocket client as Foxglove would."""

from __future__ import annotations

import base64
import json
import socket
import struct
import threading
import time

import numpy as np
import pytest
import websocket

from fsactors import messages as m
from fsactors.recording.recorder import Recorder, decode_protobuf

PROTOCOL = "foxglove.sdk.v1"  # the SDK server's WebSocket subprotocol


class LiveClient:
    """A Foxglove WebSocket client: connects (retrying until ``timeout_s``), collects the
    advertised channels, subscribes to ``topics`` as they appear and decodes what arrives."""

    def __init__(self, port: int, topics: set[str], timeout_s: float = 5.0):
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.ws = websocket.create_connection(f"ws://127.0.0.1:{port}",
                                                      subprotocols=[PROTOCOL], timeout=2.0)
                break
            except (ConnectionError, OSError, websocket.WebSocketException):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.topics = topics
        self.server_info = json.loads(self.ws.recv())
        self.channels: dict[int, dict] = {}  # id → advertised channel
        self.subscribed: dict[int, dict] = {}  # subscription id → channel
        self.received: dict[str, list[tuple[int, dict]]] = {}  # topic → (log ns, message)

    def poll(self, until, timeout_s: float) -> None:
        """Read until ``until(self)`` holds or ``timeout_s`` passed."""
        deadline = time.monotonic() + timeout_s
        while not until(self) and time.monotonic() < deadline:
            try:
                frame = self.ws.recv()
            except websocket.WebSocketTimeoutException:
                continue
            if isinstance(frame, str):
                self._control(json.loads(frame))
            else:
                self._data(frame)

    def _control(self, op: dict) -> None:
        if op["op"] != "advertise":
            return
        subs = []
        for ch in op["channels"]:
            self.channels[ch["id"]] = ch
            if ch["topic"] in self.topics:
                sid = len(self.subscribed) + 1
                self.subscribed[sid] = ch
                subs.append({"id": sid, "channelId": ch["id"]})
        if subs:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def _data(self, frame: bytes) -> None:
        assert frame[0] == 0x01  # message data: subscription id, log time, payload
        sid, log_ns = struct.unpack_from("<IQ", frame, 1)
        ch = self.subscribed[sid]
        payload = frame[13:]
        msg = decode_protobuf(ch["schemaName"], base64.b64decode(ch["schema"]), payload) \
            if ch["encoding"] == "protobuf" else json.loads(payload)
        self.received.setdefault(ch["topic"], []).append((log_ns, msg))

    def close(self) -> None:
        self.ws.close()


def _cone_map(t: float) -> m.ConeMap:
    xy = np.array([[5.0, 1.5], [5.0, -1.5], [10.0, 1.5]])
    return m.ConeMap(stamp=t, xy=xy, color=np.array([0, 1, 0]), ids=np.arange(3),
                     n_obs=np.ones(3, int), visible=np.ones(3, bool))


def test_the_recorder_serves_its_messages_live():
    """Without a file: a client sees the server, the Foxglove channels advertised (the raw
    replay channels not), and the map's cones and the car's pose as they are recorded."""
    rec = Recorder(None, live_port=0)
    client = None
    try:
        assert rec.port and rec.path is None
        client = LiveClient(rec.port, {"/mapper/map", "/ekf/state", "/tf"})
        assert client.server_info["op"] == "serverInfo"
        rec.write("mapper/map", _cone_map(0.1), 0.1)
        rec.write("ekf/state", m.VehicleState(stamp=0.1, x=1.0, y=2.0, yaw=0.5), 0.1)
        client.poll(lambda c: len(c.subscribed) == 3, 5.0)
        assert {c["schemaName"] for c in client.subscribed.values()} == {
            "foxglove.SceneUpdate", "foxglove.FrameTransform"}
        assert not any(c["topic"].startswith("/fsactors/raw") for c in client.channels.values())
        time.sleep(0.2)  # the subscriptions reach the server
        for k in range(2, 5):
            t = k * 0.1
            rec.write("mapper/map", _cone_map(t), t)
            rec.write("ekf/state", m.VehicleState(stamp=t, x=float(k), y=2.0, yaw=0.5), t)
        client.poll(lambda c: all(len(c.received.get(t, [])) >= 3 for t in c.topics), 5.0)
    finally:
        if client is not None:
            client.close()
        rec.close()
    (_, cmap), *_ = client.received["/mapper/map"]
    cones = cmap["entities"][0]["cylinders"]
    assert [(c["pose"]["position"]["x"], c["pose"]["position"]["y"]) for c in cones] == \
        [(5.0, 1.5), (5.0, -1.5), (10.0, 1.5)]
    tfs = [(t, msg["translation"]["x"]) for t, msg in client.received["/tf"]]
    assert tfs[-3:] == [(200_000_000, 2.0), (300_000_000, 3.0), (400_000_000, 4.0)]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.usefixtures("ray_cluster")
def test_a_run_with_foxglove_serves_the_map_and_the_car_live(tmp_path):
    """``--foxglove PORT`` (``RunOptions.foxglove_port``) without ``--record``: a client that
    connects while the skidpad runs gets the map and the car's pose (its scene and transform)
    as the run makes them; no run.mcap is written."""
    from fsactors.app.mission_run import RunOptions, run_mission

    port = _free_port()
    report: dict = {}
    runner = threading.Thread(target=lambda: report.update(run_mission(RunOptions(
        mission="skidpad", out=tmp_path, record=False, foxglove_port=port, max_time_s=4.0))))
    runner.start()
    client = None
    try:
        client = LiveClient(port, {"/mapper/map", "/ekf/state", "/tf", "/master/as_status"},
                            timeout_s=240.0)
        client.poll(lambda c: {"/mapper/map", "/ekf/state", "/tf"} <= set(c.received)
                    or not runner.is_alive(), 240.0)
    finally:
        if client is not None:
            client.close()
        runner.join(300)
    assert report["sim_time_s"] >= 3.9
    assert not (tmp_path / "run.mcap").exists()
    got = client.received
    assert {"/mapper/map", "/ekf/state", "/tf"} <= set(got), set(got)
    assert any(e["cylinders"] for _, msg in got["/mapper/map"] for e in msg["entities"])
    car = got["/ekf/state"][-1][1]["entities"][0]
    assert car["id"] == "car_estimate" and car["cubes"] and car["arrows"]
    assert {msg["child_frame_id"] for _, msg in got["/tf"]} >= {"base_link", "base_link_truth"}
    times = [t for t, _ in got["/ekf/state"]]
    assert times == sorted(times) and times[-1] <= 4.1e9


def test_a_busy_foxglove_port_is_one_clear_error(tmp_path):
    """Before anything runs (no Ray): one line naming the option and the port."""
    from fsactors.app.mission_run import RunError, RunOptions, run_mission

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(RunError, match=rf"^--foxglove {port}: cannot serve Foxglove on "
                                           rf"127.0.0.1:{port}: .*in use"):
            run_mission(RunOptions(mission="skidpad", out=tmp_path, foxglove_port=port))
