"""Hardware in the loop (issue 29, Deliver 4), its parts in one process: the MJPEG stream that
OpenCV opens like a camera, the cone link, the HIL car files, and the HIL car's VCU on a
python-can ``virtual`` bus going to emergency on its 100 ms comms-loss timeout once the AS's
frames stop (what killing the AS process does), as its report says."""

from __future__ import annotations

import os
import threading
import time

import can
import cv2
import numpy as np
import pytest

from fsactors.actors.cone_link import ConeLinkNode
from fsactors.graph.loader import GraphRequest, build_graph
from fsactors.hil.car import HilCar, HilLimits, Operator, own_ids, world_for
from fsactors.hil.mjpeg import MjpegServer
from fsactors.hw.adsdv_codec import AdsDvCodec
from fsactors.hw.can_gateway import GatewayCore
from fsactors.hw.canbus import from_can_message, to_can_message
from fsactors.hw.cone_link import ConeLinkReceiver, ConeLinkSender, decode, encode
from fsactors.messages import Ami, MissionStatus, MissionStatusCode
from fsactors.sim.bridge import BusPort, SerialPort
from fsactors.sim.world import OperatorScript


def test_opencv_reads_the_mjpeg_stream_as_a_side_by_side_camera():
    server = MjpegServer().start()
    pair = np.zeros((90, 320, 3), np.uint8)
    pair[:, 160:] = (0, 0, 255)  # the right eye red
    jpeg = cv2.imencode(".jpg", pair)[1].tobytes()
    stop = threading.Event()

    def publish() -> None:
        while not stop.is_set():
            server.publish(jpeg)
            time.sleep(0.02)

    t = threading.Thread(target=publish, daemon=True)
    t.start()
    try:
        from fsactors.hw.camera import OpenCvGrabber

        grab = OpenCvGrabber(server.url, "side_by_side")
        grab.open()
        left, right, _, _ = grab.grab()
        grab.release()
        assert left.shape == right.shape == (90, 160, 3)
        assert right[..., 2].mean() > 200 and left.mean() < 20
        assert server.frames_sent >= 1
    finally:
        stop.set()
        t.join()
        server.close()


def test_cone_link_round_trip_and_bad_datagrams_are_counted():
    xy = np.array([[3.0, 1.5], [10.0, -2.0]])
    color, cov = np.array([1, 2]), np.tile(np.eye(2) * 0.01, (2, 1, 1))
    got = decode(encode(0.05, xy, color, cov))
    assert got.age_s == 0.05 and np.allclose(got.xy, xy) and list(got.color) == [1, 2]
    for bad in (b"nonsense", b'{"age_s": 0.1, "xy": [[1, 2]], "color": [], "cov": []}',
                b'{"age_s": 0.1, "xy": [[NaN, 2]], "color": [1], "cov": [[[1,0],[0,1]]]}'):
        with pytest.raises(ValueError):
            decode(bad)
    node = ConeLinkNode("cone_link")
    node.rx = ConeLinkReceiver(0)  # (not configured: on any free port)
    port = node.rx.sock.getsockname()[1]
    tx = ConeLinkSender(port)
    try:
        tx.send(0.05, xy, color, cov)
        tx.sock.sendto(b"garbage", ("127.0.0.1", port))
        deadline = time.monotonic() + 5
        out = []
        while not out and time.monotonic() < deadline:
            time.sleep(0.01)
            node.on_timer(100.0)
            out = [m for p, m in node.drain() if p == "cones"]
        (msg,) = out
        assert msg.stamp == pytest.approx(99.95) and msg.trace == (("cone_link", msg.stamp),)
        assert np.allclose(msg.xy, xy) and node.health()["bad"] == 1
    finally:
        tx.close()
        node.rx.close()


@pytest.mark.parametrize("car, cones", [("hil", "camera"), ("hil_model", "cone_link")])
def test_hil_car_files_validate_on_the_hils_transports(car, cones):
    g, _ = build_graph(GraphRequest(mission="skidpad", hardware="car", car=car))
    gw = g.params["can_gateway"]
    assert (gw.interface, gw.channel, gw.udp_port) == ("udp_multicast", "239.74.163.30", 43130)
    assert g.params["gnss"].port == "/tmp/fsactors-hil/gnss"
    assert "sim" not in g.order and cones in g.order
    if cones == "camera":
        assert g.params["camera"].source == "http://127.0.0.1:8764/stream.mjpg"
        assert g.params["camera"].camera == "zed2i_360p"
    else:
        assert g.params["cone_link"].port == 43131 and "detector" not in g.order


class _As:
    """The AS side on the bus: a gateway core ticking every 10 ms on its own thread until
    :meth:`kill` (as if its process died)."""

    def __init__(self, channel: str):
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.core = GatewayCore(cmd_timeout_s=1.0, master_timeout_s=1.0)
        self.alive = threading.Event()
        self.alive.set()
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        t0 = time.monotonic()
        while self.alive.is_set():
            now = time.monotonic() - t0
            while (m := self.bus.recv(0)) is not None:
                self.core.on_frame(from_can_message(m, now), now)
            self.core.set_mission(MissionStatus(stamp=now, status=MissionStatusCode.SELECTED), now)
            self.core.master_alive(now)
            for f in self.core.tick(now):
                self.bus.send(to_can_message(f))
            time.sleep(0.01)
        self.done.set()

    def kill(self) -> None:
        self.alive.clear()
        self.done.wait(2.0)


def test_hil_vcu_goes_to_emergency_on_comms_loss_when_the_as_dies(tmp_path):
    ch = f"hil_{os.getpid()}_{time.monotonic_ns()}"
    graph, _ = build_graph(GraphRequest(mission="skidpad"))
    world = world_for(graph, 0, operator=OperatorScript(power_on_s=0.0,
                                                        go_after_ready_s=float("inf")))
    bus = BusPort(can.Bus(interface="virtual", channel=ch), own_ids())
    serial = SerialPort(tmp_path / "gnss")
    car = HilCar(world, bus, serial, operator=Operator(), say=lambda s: None,
                 limits=HilLimits(wait_s=10.0, drive_s=30.0, linger_s=0.5, silent_s=0.5))
    ai = _As(ch)
    result: dict = {}
    runner = threading.Thread(target=lambda: result.update(car.run()), daemon=True)
    try:
        runner.start()
        ai.thread.start()
        deadline = time.monotonic() + 20
        while not any(s == "ready" for _, s in car.as_history) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert any(s == "ready" for _, s in car.as_history), car.as_history
        assert os.path.realpath(tmp_path / "gnss") == serial.pty.slave_name
        ai.kill()
        runner.join(10.0)
        assert not runner.is_alive()
    finally:
        ai.kill()
        car.stop_event.set()
        runner.join(5.0)
        ai.bus.shutdown()
        serial.close()
        bus.close()
    assert result["final_vcu_state"] == "emergency" and "AI_COMMS_LOST" in result["vcu_faults"]
    cl = result["comms_loss"]
    assert cl["detected"] and cl["timeout_ms"] == 100.0
    # within the VCU's timeout of the AS's last frame (its handshake echo may be a cycle
    # older), plus at most a few of its 10 ms cycles on a loaded machine
    assert 80.0 <= cl["after_ms"] <= 130.0, cl
    assert result["emergency"]["cause"] == "comms_loss" and result["as_on_bus"]
    assert result["bus"]["rx_frames"] > 0 and result["gnss"]["bytes_written"] > 0
    # where the car was: the ground truth at 10 Hz of world time, from the AS's first frame
    path = np.array(result["path"]["rows"])
    assert result["path"]["fields"][0] == "t_s" and len(path) >= 5
    gaps = np.diff(path[:, 0])  # each the period, or the first step after it (a late one)
    assert path[0, 0] < 0.05 and np.all(gaps >= 0.099)
    assert np.all(gaps <= 0.1 + result["max_step_gap_ms"] / 1e3 + 0.002)
    assert np.allclose(path[:, 1:3], path[0, 1:3])  # it never moved: no Go
    assert result["line_crossings"] == [[]]  # the skidpad's one timing line, never crossed


def test_the_stream_culls_only_cones_the_renderer_would_not_draw(monkeypatch):
    import fsactors.sim.camera as sim_camera
    from fsactors.hil.camera_stream import StreamConfig, in_view, renderer_for

    monkeypatch.setattr(sim_camera, "_CONE_SHADE_SD", 0.0)  # no per-cone draw: same pixels
    renderer, xy, color = renderer_for(StreamConfig("skidpad", "skidpad", 0, "zed2i_360p", 15))
    renderer._noise = None
    kept = []
    for x, y, yaw in ((-15.0, 0.3, 0.05), (0.0, 0.0, 0.0), (9.1, -9.1, -1.57), (-6.0, 3.0, 2.5)):
        c, s = np.cos(yaw), np.sin(yaw)
        d = xy - (x, y)
        base = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])
        k = in_view(renderer, base)
        all_left, all_right, _ = renderer.render(base, color, car_pose_map=(x, y, yaw))
        left, right, _ = renderer.render(base[k], color[k], car_pose_map=(x, y, yaw))
        assert np.array_equal(left, all_left) and np.array_equal(right, all_right)
        kept.append(k.mean())
    assert 0.05 < min(kept) < 0.5  # it does drop cones (on the circles most), never all


def test_line_crossings_say_where_the_car_crossed_the_timing_line():
    from fsactors.hil.car import line_crossings

    gate = (np.array([0.0, 1.5]), np.array([0.0, -1.5]))  # the skidpad's, crossed along +x
    wb = 1.5
    rows = [(0.1 * k, -3.0 + 0.5 * k - 0.75, 0.5, 0.0, 5.0) for k in range(12)]  # at y = 0.5
    rows += [(2.0 + 0.1 * k, 3.0 - 0.5 * k - 0.75, 0.0, np.pi, 5.0) for k in range(12)]  # back
    rows += [(4.0 + 0.1 * k, -3.0 + 0.5 * k - 0.75, 3.2, 0.0, 5.0) for k in range(12)]  # wide
    got = line_crossings(rows, gate, wb)
    assert [(c["offset_m"], c["in_gate"]) for c in got] == [(0.5, True), (3.2, False)]
    assert abs(got[0]["t_s"] - 0.6) < 1e-9 and abs(got[1]["t_s"] - 4.6) < 1e-9


def test_keyboard_operator_switches_the_car_on_and_presses_the_res_estop():
    graph, _ = build_graph(GraphRequest(mission="skidpad"))
    world = world_for(graph, 0, operator=OperatorScript(power_on_s=float("inf"),
                                                        go_after_ready_s=float("inf")))
    ops = Operator()
    assert not ops.put("launch")  # not a command
    for cmd in ("asms", "ts"):
        assert ops.put(cmd)
    ops.apply(world, 1.0)
    status = AdsDvCodec("AI").decode(world.vcu.step(1.0, (0.0,) * 4, 0.0)[0])
    assert status.as_switch_status and status.ts_switch_status and status.ami_state == Ami.SKIDPAD
    assert ops.put("estop")
    ops.apply(world, 2.0)
    assert world.estop_t == 2.0 and [c for _, c in ops.log] == ["asms", "ts", "estop"]


@pytest.mark.parametrize("args, where", [
    (["--mission", "skidpadd"], "--mission"),
    (["--operator", "joystick"], "--operator"),
    (["--perception", "lidar"], "--perception"),
    (["--camera", "no_such_camera"], "--camera"),
    (["--track", "/no/such/track.csv"], "track file not found"),
])
def test_hil_bad_input_is_one_line_before_anything_starts(args, where):
    from typer.testing import CliRunner

    from fsactors.cli import app

    r = CliRunner().invoke(app, ["hil", *args])
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and where in lines[0], r.stderr
