"""The HIL car: the simulated world (:class:`~fsactors.sim.world.SimWorld`: vehicle, ADS-DV VCU
and RES, sensors, referee) stepped every 10 ms of wall time (the VCU's cycle) on the car's own
transports:

* CAN (python-can, ``udp_multicast`` on this host by default): the VCU's seven VCU2AI frames and
  the PCAN-GPS module's IMU and magnetometer frames out, the AI's frames in;
* GNSS: the receiver's UBX NAV-PVT bytes into a pseudo-terminal, linked at a stable path that
  the car file names; what the driver writes to it (its receiver configuration) is read back
  and counted;
* camera: :mod:`fsactors.hil.camera_stream` (its own process) is given the pose every step.

The world's clock starts when the AS first appears on the bus (its first AI2VCU frame), so a
slow start of the AS costs the referee nothing; until then the car is switched off. The loop
runs as a real-time thread (:mod:`fsactors.runtime.realtime`) where the OS allows it.
"""

from __future__ import annotations

import os
import queue
import select
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from fsactors.hw.pcan_gps import PCAN_GPS_ID_RANGE
from fsactors.messages import AsState, ConeObservations, ImuBatch, MagHeading, SerialChunk
from fsactors.sim.bridge import VCU_TX_IDS, BusPort, SerialPort
from fsactors.sim import tracks as T
from fsactors.sim.pcan_gps import SimPcanGps
from fsactors.sim.referee import GATE_MARGIN_M
from fsactors.sim.vcu import PERIOD_S
from fsactors.sim.world import MISSION_AMI, SimWorld

PCAN_GPS_IDS = frozenset(range(PCAN_GPS_ID_RANGE[0], PCAN_GPS_ID_RANGE[1] + 1))
AS_NAMES = {s: s.name.lower() for s in AsState}
AT_REST_MPS = 0.01  # the car's speed (m/s) below which it stands
PATH_PERIOD_S = 0.1  # world s between the ground-truth poses kept for the report
LINE_REACH_M = 10.0  # crossings of a timing line this far from its centre are reported


@dataclass
class HilLimits:
    """When the HIL stops: ``wait_s`` for the AS's first frame; ``drive_s`` of world time after
    it (the mission's time limit); ``linger_s`` after the run is over (Finished; Emergency at
    rest), so the AS sees the final state, unless the AS goes silent for ``silent_s`` first."""

    wait_s: float = 600.0
    drive_s: float = 120.0
    linger_s: float = 5.0
    silent_s: float = 1.0


class Operator:
    """Operator commands from another thread (the keyboard), applied at the next step:
    ``asms`` / ``ts`` toggle the switches (ASMS on also selects the mission), ``go`` presses
    the RES Go, ``estop`` the RES E-stop."""

    COMMANDS = ("asms", "ts", "go", "estop")

    def __init__(self) -> None:
        self.pending: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.log: list[tuple[float, str]] = []
        self.asms = self.tsms = False  # the switches as this operator set them

    def put(self, command: str) -> bool:
        if command not in self.COMMANDS:
            return False
        self.pending.put(command)
        return True

    def apply(self, world: SimWorld, now: float) -> None:
        vcu = world.vcu
        while True:
            try:
                cmd = self.pending.get_nowait()
            except queue.Empty:
                return
            if cmd == "asms":
                self.asms = not self.asms
                if self.asms:
                    vcu.set_mission(MISSION_AMI[world.mission])
                vcu.set_asms(self.asms)
            elif cmd == "ts":
                self.tsms = not self.tsms
                vcu.set_tsms(self.tsms)
            elif cmd == "go":
                vcu.press_go()
            elif cmd == "estop":
                world.res_estop(now)
            self.log.append((round(now, 3), cmd))


class HilCar:
    """The loop; :meth:`run` returns the report. ``camera``: an object with ``pose(t, x, y,
    yaw, v, yaw_rate)`` (monotonic time), or None; ``cones``: a
    :class:`~fsactors.hw.cone_link.ConeLinkSender` for the modelled perception, or None."""

    def __init__(self, world: SimWorld, bus: BusPort, serial: SerialPort, *,
                 pcan: SimPcanGps | None = None, camera: Any = None, cones: Any = None,
                 operator: Operator | None = None, limits: HilLimits | None = None,
                 realtime: Any = None, say: Callable[[str], None] = print,
                 stop_event: threading.Event | None = None):
        self.world = world
        self.bus = bus
        self.serial = serial
        self.pcan = pcan or SimPcanGps()
        self.camera = camera
        self.cones = cones
        self.operator = operator
        self.limits = limits or HilLimits()
        self.realtime = realtime
        self.say = say
        self.stop_event = stop_event or threading.Event()  # set: stop (a signal, a test)
        self.t0: float | None = None  # monotonic s of world time 0 (the AS's first frame)
        self.last_ai_t: float | None = None  # world s of the last AI frame received
        self.emergency: dict[str, Any] | None = None
        self.as_history: list[tuple[float, str]] = []
        self.gnss_bytes_from_driver = 0
        self.max_step_gap_s = 0.0
        self.steps = 0
        self.end_reason = ""
        # the VCU's faults when the run was over (an AS that then exits adds AI_COMMS_LOST)
        self.faults_at_end: list[str] | None = None
        # the ground truth every PATH_PERIOD_S: world s, x, y (m), yaw (rad), v (m/s)
        self.path: list[tuple[float, ...]] = []

    # --- the loop ------------------------------------------------------------------------------

    def run(self) -> dict[str, Any]:
        """The loop on the calling thread (real-time while it runs); the report."""
        guard = self.realtime.enter("vcu") if self.realtime is not None else None
        if self.realtime is not None:
            self.realtime.companions()
        try:
            if self._wait_for_as():
                self._drive(guard)
        finally:
            if guard is not None and guard.realtime:  # the rest is no real-time work
                try:
                    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
                except OSError:
                    pass
        return self.report()

    def _wait_for_as(self) -> bool:
        """Until the AS's first frame (world time starts then); False if it never came."""
        self.say(f"hil: waiting for the AS on the bus (up to {self.limits.wait_s:.0f} s)")
        deadline = time.monotonic() + self.limits.wait_s
        while not self.stop_event.is_set():
            now = time.monotonic()
            if now > deadline:
                self.end_reason = f"no AS on the bus in {self.limits.wait_s:.0f} s"
                return False
            self._read_serial()
            if self._ai_frames(self.bus.receive(0.0)):
                self.t0 = now
                self.last_ai_t = 0.0
                self.say("hil: the AS is on the bus: the car is on")
                return True
            time.sleep(PERIOD_S)
        self.end_reason = "stopped"
        return False

    def _drive(self, guard: Any) -> None:
        lim = self.limits
        next_t = time.monotonic()
        over_t: float | None = None  # world s the run was over
        last = None
        while not self.stop_event.is_set():
            next_t += PERIOD_S
            now_m = time.monotonic()
            t = now_m - self.t0
            if last is not None:
                self.max_step_gap_s = max(self.max_step_gap_s, now_m - last)
            last = now_m
            busy0 = time.thread_time()
            self._step(t)
            if guard is not None:
                guard.period(time.thread_time() - busy0)
            if over_t is None and self._over():
                over_t = t
                self.faults_at_end = sorted(self.world.vcu.faults)
                self.say(f"hil: the run is over at {t:.2f} s "
                         f"(VCU {AS_NAMES[self.world.vcu.as_state]})")
            if over_t is not None and (t - over_t > lim.linger_s
                                       or t - (self.last_ai_t or 0.0) > lim.silent_s):
                self.end_reason = f"VCU {AS_NAMES[self.world.vcu.as_state]}"
                break
            if t > lim.drive_s:
                self.end_reason = f"time limit {lim.drive_s:.0f} s"
                break
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()  # late: no burst of catch-up steps
        else:
            self.end_reason = self.end_reason or "stopped"

    def _step(self, t: float) -> None:
        w = self.world
        self._read_serial()
        if self.operator is not None:
            self.operator.apply(w, t)
        if self._ai_frames(rx := self.bus.receive(t)):
            self.last_ai_t = t
        w.receive(rx, t)
        out = w.step(t)
        self.steps += 1
        frames = list(out.frames)
        for m in out.messages:
            if isinstance(m, (ImuBatch, MagHeading)):
                pcan, _ = self.pcan.encode([m])
                frames += pcan
            elif isinstance(m, SerialChunk):
                self.serial.write(m.data)
            elif isinstance(m, ConeObservations) and self.cones is not None:
                self.cones.send(t - m.stamp, m.xy, m.color, m.cov)
        self.bus.send(frames)
        state = w.vcu.as_state
        if not self.as_history or self.as_history[-1][1] != AS_NAMES[state]:
            self.as_history.append((round(t, 3), AS_NAMES[state]))
            self.say(f"hil: t={t:7.2f} s  VCU {AS_NAMES[state]}")
        if state is AsState.EMERGENCY and self.emergency is None:
            self._on_emergency(t)
        tr = out.truth
        if not self.path or t >= self.path[-1][0] + PATH_PERIOD_S:
            self.path.append((round(t, 3), round(tr.x, 3), round(tr.y, 3), round(tr.yaw, 4),
                              round(tr.v, 3)))
        if self.camera is not None:
            self.camera.pose(self.t0 + t, tr.x, tr.y, tr.yaw, tr.v, tr.yaw_rate)

    def _on_emergency(self, t: float) -> None:
        faults = sorted(self.world.vcu.faults)
        since_ai = None if self.last_ai_t is None else t - self.last_ai_t
        self.emergency = {
            "t_s": round(t, 3), "faults": faults,
            "cause": ("comms_loss" if "AI_COMMS_LOST" in faults
                      else "ai_estop" if "AI_ESTOP_REQUEST" in faults
                      else "res_estop" if self.world.estop_t is not None else
                      ",".join(faults) or "shutdown circuit"),
            "since_last_ai_frame_ms": round(since_ai * 1e3, 1) if since_ai is not None else None,
            "speed_mps": round(self.world.car.state.v, 3),
        }

    def _over(self) -> bool:
        state = self.world.vcu.as_state
        at_rest = self.world.car.state.v < AT_REST_MPS
        return state is AsState.FINISHED or (state is AsState.EMERGENCY and at_rest)

    def _ai_frames(self, frames) -> bool:
        """Whether ``frames`` hold one of the AI's (not our own PCAN-GPS frames, which a
        multicast bus hands back)."""
        return any(f.arbitration_id not in PCAN_GPS_IDS for f in frames)

    def _read_serial(self) -> None:
        """Take what the GNSS driver wrote to the receiver (its configuration) off the pty."""
        fd = self.serial.pty.master
        while select.select([fd], [], [], 0)[0]:
            try:
                data = os.read(fd, 4096)
            except (BlockingIOError, OSError):
                return
            if not data:
                return
            self.gnss_bytes_from_driver += len(data)

    # --- the report ----------------------------------------------------------------------------

    def report(self) -> dict[str, Any]:
        w = self.world
        ref = w.referee.status() if w.referee is not None else None
        laps = w.referee.summary()["laps"] if w.referee is not None else []
        comms = self.emergency is not None and self.emergency["cause"] == "comms_loss"
        return {
            "mission": w.mission,
            "track": w.track.name,
            "as_on_bus": self.t0 is not None,
            "end_reason": self.end_reason,
            "final_vcu_state": AS_NAMES[w.vcu.as_state],
            "finished": w.vcu.as_state is AsState.FINISHED,
            "as_history": [list(h) for h in self.as_history],
            "vcu_faults": self.faults_at_end if self.faults_at_end is not None
            else sorted(w.vcu.faults),
            "emergency": self.emergency,
            "comms_loss": {"detected": comms, "timeout_ms": round(w.vcu.comms_timeout_s * 1e3, 1),
                           "after_ms": self.emergency["since_last_ai_frame_ms"] if comms else None},
            # end_s: world s; circle: the skidpad circle the referee saw the lap on
            "laps": [{"index": i + 1, "time_s": round(lap["time_s"], 3), "timed": lap["timed"],
                      "end_s": round(lap["end_s"], 3),
                      **({"circle": lap["circle"]} if "circle" in lap else {})}
                     for i, lap in enumerate(laps)],
            "cones_hit": ref.cones_hit if ref is not None else 0,
            "cones_hit_xy": [[round(x, 2), round(y, 2)] for x, y in ref.hit_xy]
            if ref is not None else [],
            "off_course": ref.off_course if ref is not None else 0,
            "dnf": bool(ref.dnf) if ref is not None else False,
            "dnf_reason": ref.dnf_reason if ref is not None else "",
            "referee_finished": bool(ref.finished) if ref is not None else None,
            "stop_distance_m": round(d, 3) if (d := w.stop_distance()) is not None else None,
            "max_speed_mps": round(w.max_speed, 3),
            "world_time_s": round(w.t, 3),
            "steps": self.steps,
            "max_step_gap_ms": round(self.max_step_gap_s * 1e3, 1),
            "bus": self.bus.health(),
            "vcu_bad_frames": w.vcu.bad_frames,
            "gnss": {**self.serial.counts, "bytes_from_driver": self.gnss_bytes_from_driver,
                     "path": str(self.serial.link or self.serial.path)},
            "operator": [list(c) for c in self.operator.log] if self.operator else None,
            "cone_link": {"sent": self.cones.sent, "errors": self.cones.errors}
            if self.cones is not None else None,
            "path": {"fields": ["t_s", "x_m", "y_m", "yaw_rad", "v_mps"],
                     "rows": [list(r) for r in self.path]},
            "line_crossings": [line_crossings(self.path, g, w.referee.wheelbase)
                               for g in w.track.gates] if w.referee is not None else [],
        }


def line_crossings(path: list[tuple[float, ...]], gate, wheelbase: float,
                   reach_m: float = LINE_REACH_M) -> list[dict[str, Any]]:
    """Where the car crossed a timing line (``gate``: its two posts, map m) forwards, as the
    referee judges it (the point half a wheelbase ahead of base_link), from the path's rows
    (world s, x, y, yaw, ...): each crossing within ``reach_m`` of the line's centre with its
    time (world s, interpolated), its offset along the line from the centre (m, + towards the
    left post) and whether it was within the posts and the referee's margin, where a
    crossing counts. A car that leaves the lane at the line crosses it outside."""
    p1, p2 = (np.asarray(g, float) for g in gate)
    mid, half = 0.5 * (p1 + p2), 0.5 * float(np.hypot(*(p1 - p2)))
    axis = (p1 - p2) / (2.0 * half)
    fwd = T.gate_forward(gate)
    rows = np.asarray(path, float).reshape(-1, 5)
    t, yaw = rows[:, 0], rows[:, 3]
    c = rows[:, 1:3] + 0.5 * wheelbase * np.column_stack([np.cos(yaw), np.sin(yaw)]) - mid
    ahead = c @ fwd
    out = []
    for k in np.flatnonzero((ahead[:-1] < 0.0) & (ahead[1:] >= 0.0)):
        w = -ahead[k] / (ahead[k + 1] - ahead[k])
        off = float(((1 - w) * c[k] + w * c[k + 1]) @ axis)
        if abs(off) <= reach_m:
            out.append({"t_s": round(float((1 - w) * t[k] + w * t[k + 1]), 3),
                        "offset_m": round(off, 2),
                        "in_gate": abs(off) <= half + GATE_MARGIN_M})
    return out


def own_ids() -> frozenset[int]:
    """What the HIL sends (the VCU's and the PCAN-GPS module's IDs), not received back."""
    return VCU_TX_IDS | PCAN_GPS_IDS


def world_for(graph: Any, seed: int, *, perception: bool = False,
              operator: Any = None) -> SimWorld:
    """The simulated world of a mission's graph as its ``sim`` node builds it (track, sensors,
    operator script, physics rate, the node's random stream for ``seed``); ``perception``:
    modelled cone perception (off where the camera streams: nothing would carry it);
    ``operator``: an :class:`~fsactors.sim.world.OperatorScript` instead of the graph's."""
    from fsactors.actors.base import NodeContext
    from fsactors.sim.scenario import resolve_track
    from fsactors.sim.sensors import load_sensors_config

    p = graph.params["sim"]
    sensors = load_sensors_config() if p.sensors == "default" else load_sensors_config(p.sensors)
    if not perception:
        sensors = sensors.model_copy(update={
            "perception": sensors.perception.model_copy(update={"enabled": False})})
    rng = NodeContext(seed=seed).rng("sim")
    return SimWorld(resolve_track(p.track, p.mission, seed), p.mission, graph.vehicle, sensors,
                    rng, operator or p.operator, p.physics_hz)
