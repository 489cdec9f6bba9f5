"""Run a mission end to end: build the graph from the CLI options, start it on Ray, drive the
clock until the mission ends, and write ``report.json`` (and the run plot) to the output folder."""

from __future__ import annotations

import json
import math
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from fsactors.app.awareness_laps import AwarenessLaps
from fsactors.hw.adsdv_codec import AdsDvCodec, CodecError
from fsactors.hw.can_gateway import STANDSTILL_RPM

AI2VCU_STATUS_ID, VCU2AI_STATUS_ID = 0x510, 0x520
from fsactors.graph.loader import GraphRequest, build_graph
from fsactors.graph.spec import ConfigError, Graph
from fsactors.messages import AsState, Message
from fsactors.missions import get_mission
from fsactors.runtime.faults import Fault
from fsactors.runtime.interrupt import Interrupt
from fsactors.runtime.session import describe as describe_session

if TYPE_CHECKING:
    from fsactors.runtime.driver import Driver

MONITORED = ("master/as_status", "master/mission", "sim/referee", "sim/truth", "ekf/state",
             "planner/path", "controller/command", "can_gateway/can_tx", "sim/can_rx",
             "supervisor/health", "mapper/map", "master/emergency")
# what the car itself reports, watched where no simulator's topics tell it (a graph without
# the sim node) or where the gateway drives a bus and so publishes no can_tx (the wall clock):
# the VCU's state and the gateway's E-stop from the gateway, standstill from the wheels, laps
# from map awareness
CAR_MONITORED = ("can_gateway/vcu", "can_gateway/wheels", "awareness/awareness")
LATENCY_PATHS = {  # report name -> (topic, sensor in the trace)
    "imu->command": ("controller/command", "imu"),
    "gnss->command": ("controller/command", "gnss"),
    "camera->command": ("controller/command", "camera"),
    # to the AI2VCU frames on the bus (lockstep/dataplane gateway: its 100 Hz tick adds <= 10 ms)
    "imu->can": ("can_gateway/can_tx", "imu"),
    "gnss->can": ("can_gateway/can_tx", "gnss"),
    "camera->can": ("can_gateway/can_tx", "camera"),
}
LATENCY_TOPICS = frozenset(t for t, _ in LATENCY_PATHS.values())
_WATCHED = frozenset(MONITORED + CAR_MONITORED) | LATENCY_TOPICS  # what _Monitor looks at
AS_NAMES = {AsState.OFF: "off", AsState.READY: "ready", AsState.DRIVING: "driving",
            AsState.FINISHED: "finished", AsState.EMERGENCY: "emergency"}


RUNTIMES = ("actors", "inprocess")
LOCKSTEP_HOSTS = ("loop", "groups")  # RunOptions.lockstep_hosts


class RunError(Exception):
    """A run that cannot start: one clear line for the user (CLI exit code 2)."""


@dataclass
class RunOptions(GraphRequest):
    """A run: its graph (the fields of :class:`GraphRequest`) and how it runs."""

    seed: int = 0
    out: Path | None = None
    faults: tuple[str, ...] = ()
    address: str | None = None
    max_time_s: float | None = None
    trace: bool = False
    record: bool = True  # every topic to run.mcap (Foxglove schemas + a raw replay channel)
    foxglove_port: int | None = None  # serve the run live to Foxglove on 127.0.0.1 at this port
    dashboard: bool = False  # serve the health dashboard while the run goes
    dashboard_port: int = 8600
    dashboard_linger_s: float = 0.0  # keep showing the final state this long after the run
    best_time_s: float | None = None  # the fastest team's corrected time, for the FS points
    # on SIGINT/SIGTERM while driving, the AS requests the E-stop before the run stops (None:
    # on the car; the simulator just stops)
    estop_on_interrupt: bool | None = None
    # "actors": one Ray actor per group; "inprocess": the whole graph in this process, the
    # same message trace (fsactors.runtime.inprocess; lockstep, no dashboard)
    runtime: str = "actors"
    # lockstep on Ray: "loop", the groups of each cycle of the graph in one host (one process,
    # fsactors.runtime.layout); "groups", one host per group as on the car
    lockstep_hosts: str = "loop"


class _Monitor:
    """What the runner watches of the recorded topics while the run goes."""

    def __init__(self, wheel_radius_m: float = 0.0) -> None:
        self.codec = AdsDvCodec("VCU")
        self.wheel_radius_m = wheel_radius_m
        self.estop_request_t: float | None = None
        self.vcu_emergency_t: float | None = None
        self.vcu_state: AsState | None = None  # the car's own AS state (authoritative)
        self.left_off_t: float | None = None  # run s the VCU first left AS Off
        self.asms_seen_on = False
        self.asms_off = False  # ASMS switched off after it had been on
        self.wheel_speed: float | None = None  # m/s, the fastest wheel's (0 below standstill)
        self.laps = AwarenessLaps()
        self.as_state = AsState.OFF
        self.as_history: list[tuple[float, str]] = []
        self.latency: dict[str, list[float]] = {k: [] for k in LATENCY_PATHS}
        self.trajectory: list[tuple[float, float, float, float]] = []  # t, x, y, v
        self.steering: list[float] = []  # rad, + left, per trajectory point
        self.estimate: list[tuple[float, float, float]] = []
        self.last_path: Message | None = None
        self.last_map: Message | None = None
        self.emergency_reason = ""  # the first E-stop request's reason

    def on_message(self, topic: str, step: int, msg: Message) -> None:
        if topic not in _WATCHED:  # a recorded run passes every topic by
            return
        if topic == "master/as_status":
            if not self.as_history or self.as_history[-1][1] != AS_NAMES[msg.state]:
                self.as_history.append((msg.stamp, AS_NAMES[msg.state]))
            self.as_state = msg.state
        elif topic == "can_gateway/can_tx" and self.estop_request_t is None:
            for f in msg.frames:
                if f.arbitration_id == AI2VCU_STATUS_ID and self._decode(f, "estop_request"):
                    self.estop_request_t = f.timestamp or msg.stamp
                    break
        elif topic == "sim/can_rx":
            for f in msg.frames:
                state = self._decode(f, "as_state") if f.arbitration_id == VCU2AI_STATUS_ID else None
                if state in AS_NAMES:
                    self._vcu(AsState(state), f.timestamp or msg.stamp)
        elif topic == "can_gateway/vcu":
            if self.estop_request_t is None and msg.estop_request_t is not None:
                self.estop_request_t = msg.estop_request_t
            if msg.trace:  # a state the VCU sent (not the default before its first frame)
                self._vcu(msg.as_state, msg.trace[0][1])
                self.asms_seen_on = self.asms_seen_on or msg.asms_on
                self.asms_off = self.asms_seen_on and not msg.asms_on
        elif topic == "can_gateway/wheels":
            rpm = max(msg.fl_rpm, msg.fr_rpm, msg.rl_rpm, msg.rr_rpm)
            # below the VCU's standstill the wheel sensors' noise is no motion
            self.wheel_speed = (rpm * 2 * math.pi / 60 * self.wheel_radius_m
                                if rpm >= STANDSTILL_RPM else 0.0)
        elif topic == "awareness/awareness":
            self.laps.on_awareness(msg)
        elif topic == "sim/truth":
            self.trajectory.append((msg.stamp, msg.x, msg.y, msg.v))
            self.steering.append(msg.steer)
        elif topic == "ekf/state":
            self.estimate.append((msg.stamp, msg.x, msg.y))
            self.laps.on_speed(msg.stamp, msg.v)
        elif topic == "planner/path":
            self.last_path = msg
        elif topic == "mapper/map":
            self.last_map = msg
        elif topic == "master/emergency" and not self.emergency_reason:
            self.emergency_reason = f"{msg.source}: {msg.reason}"
        if topic in LATENCY_TOPICS and self.as_state is AsState.DRIVING:  # a live command
            for name, (t, sensor) in LATENCY_PATHS.items():
                if t == topic:
                    stamps = [s for sen, s in msg.trace if sen == sensor]
                    if stamps:
                        self.latency[name].append((msg.stamp - stamps[0]) * 1e3)

    def _vcu(self, state: AsState, t: float) -> None:
        """The VCU reported ``state`` at run time ``t`` (s)."""
        self.vcu_state = state
        if state is not AsState.OFF and self.left_off_t is None:
            self.left_off_t = t
        if state is AsState.EMERGENCY and self.vcu_emergency_t is None:
            self.vcu_emergency_t = t

    def _decode(self, frame: Any, field: str) -> Any:
        """One field of a decoded frame, or None for a frame the codec rejects (counted by the
        gateway and the VCU, not here)."""
        try:
            return getattr(self.codec.decode(frame), field)
        except CodecError:
            return None


def _sim_track(graph: Graph, opts: RunOptions):
    """The simulator's track (as its node resolved it), or None in a graph without one."""
    if "sim" not in graph.spec.nodes:
        return None
    from fsactors.sim.scenario import resolve_track

    return resolve_track(graph.params["sim"].track, graph.params["sim"].mission, opts.seed)


def _plot(track, mon: _Monitor, out: Path, report: dict[str, Any]) -> None:
    """``track.png`` (track, last planned path, trajectory by speed) and ``report.png`` (the same
    with the cone map and the lap ends, plus speed and steering against distance with the lap
    ends, the laps' speed overlaid, and localisation and cross-track error)."""
    if track is None or not mon.trajectory:
        return
    from fsactors.app.report_plot import plot_report
    from fsactors.sim.plot import plot_run

    traj = np.asarray(mon.trajectory)
    path = mon.last_path.xy if mon.last_path is not None else None
    laps = ", ".join(f"{lap['time_s']:.2f}" for lap in report["laps"])
    title = (f"{report['mission']}: {report['final_as_state']}, laps [{laps}] s, "
             f"cones hit {report['cones_hit']}")
    plot_run(track, path, traj[:, 1:3], traj[:, 3], out / "track.png", title=title)
    est = {round(t, 4): (x, y) for t, x, y in mon.estimate}
    est_xy = np.array([est.get(round(t, 4), (np.nan, np.nan)) for t in traj[:, 0]])
    step = np.hypot(*np.diff(traj[:, 1:3], axis=0).T)
    distance = np.concatenate([[0.0], np.cumsum(step)])
    loc_err = np.hypot(*(est_xy - traj[:, 1:3]).T)
    cross = _centreline_distance(track, traj[:, 1:3])
    cmap = mon.last_map
    laps = [(float(np.interp(lap["end_s"] - lap["time_s"], traj[:, 0], distance)),
             float(np.interp(lap["end_s"], traj[:, 0], distance)),
             f"lap {lap['index']}: {lap['time_s']:.2f} s")
            for lap in report["laps"] if lap.get("end_s") is not None]
    plot_report(out / "report.png", track.cones_xy, track.cones_color,
                cmap.xy if cmap is not None else None, cmap.color if cmap is not None else None,
                path, traj[:, 1:3], traj[:, 3], est_xy, distance, loc_err, cross, title=title,
                hit_xy=np.asarray(report["cones_hit_xy"] or [], float).reshape(-1, 2),
                steering_rad=np.asarray(mon.steering, float), laps=laps)


def _percentiles(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    a = np.asarray(values)
    return {"p50_ms": round(float(np.percentile(a, 50)), 3), "p99_ms": round(float(np.percentile(a, 99)), 3),
            "n": int(a.size)}


def fault_problems(graph: Graph, faults: tuple[Fault, ...] | list[Fault]) -> list[str]:
    """Faults that name no node of the graph, or a kind their node cannot play: a line each."""
    problems = []
    for f in faults:
        if f.node not in graph.spec.nodes:
            problems.append(f"--fault: names no node of this graph: {f.node!r} "
                            f"(nodes: {', '.join(graph.order)})")
            continue
        kinds = graph.node_class(f.node).fault_kinds
        if f.on_node and f.kind not in kinds:
            problems.append(f"--fault: {f.kind}: node {f.node!r} does not support it "
                            f"(supports: {', '.join(kinds) or 'none'})")
    return problems


def run_mission(opts: RunOptions, progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run one mission; returns the report (also written to ``opts.out/report.json``)."""
    if opts.seed < 0:  # numpy's generators refuse one, deep inside a node
        raise RunError(f"--seed: must be >= 0, not {opts.seed}")
    try:
        faults = tuple(Fault.parse(f) for f in opts.faults)
    except ValueError as e:
        raise RunError(str(e)) from None
    try:
        graph, data = build_graph(opts)
    except ConfigError as e:
        raise RunError("invalid graph:\n" + "\n".join(e.problems)) from None
    if problems := fault_problems(graph, faults):
        raise RunError(problems[0])
    if opts.runtime not in RUNTIMES:
        raise RunError(f"--runtime: must be one of {', '.join(RUNTIMES)}, not {opts.runtime!r}")
    if opts.lockstep_hosts not in LOCKSTEP_HOSTS:
        raise RunError(f"lockstep_hosts: must be one of {', '.join(LOCKSTEP_HOSTS)}, "
                       f"not {opts.lockstep_hosts!r}")
    inprocess = opts.runtime == "inprocess"
    if inprocess and (graph.spec.clock.mode != "lockstep" or opts.dashboard or opts.address):
        raise RunError("--runtime inprocess: runs the lockstep clock, without --dashboard "
                       "or --address")
    # Ray is imported only here, once the run starts: the CLI's pre-flight builds the graph first
    if inprocess:
        from fsactors.runtime.inprocess import InProcessDriver as Driver
    else:
        from fsactors.runtime.driver import Driver
    from fsactors.runtime.runs import cleanup_run, make_run

    if opts.dashboard:
        _check_port_free(opts.dashboard_port)
    mission = get_mission(graph.spec.mission or opts.mission)
    out = Path(opts.out or Path("runs") / time.strftime("%Y%m%d-%H%M%S"))
    out.mkdir(parents=True, exist_ok=True)
    monitor = _Monitor(graph.vehicle.wheel_radius)
    simulated = "sim" in graph.spec.nodes
    watched = MONITORED + (CAR_MONITORED if not simulated or graph.spec.clock.mode == "wall"
                           else ())
    run = make_run(graph, seed=opts.seed, faults=faults, trace=opts.trace,
                   record=tuple(t for t in watched if t.partition("/")[0] in graph.spec.nodes),
                   record_mcap=opts.record or opts.foxglove_port is not None,
                   heartbeats_to_driver=opts.dashboard, lockstep_hosts=opts.lockstep_hosts,
                   run_dir=str(out.resolve()))
    max_time = opts.max_time_s or graph.spec.max_sim_time_s
    # a car may wait in AS Off for as long as its team needs: without a simulator the limit
    # counts from the VCU leaving AS Off
    limit_from_off = not simulated and graph.spec.clock.mode == "wall"
    time_limited: dict[str, float] = {}

    recorder = None
    on_message = monitor.on_message
    if run.record_mcap:  # the hosts record; the driver appends, and records the camera frames
        from fsactors.recording.mcap_records import recorded_by_driver
        from fsactors.recording.recorder import Recorder

        try:
            recorder = Recorder(out / "run.mcap" if opts.record else None, metadata={
                "mission": mission.name, "seed": str(opts.seed), "clock": run.clock,
                "step_s": repr(run.step_s), "graph_path": str(graph.path),
                "graph": json.dumps(data, default=str)}, live_port=opts.foxglove_port)
        except RuntimeError as e:  # the SDK's server could not listen
            cleanup_run(run)
            raise RunError(f"--foxglove {opts.foxglove_port}: cannot serve Foxglove on "
                           f"127.0.0.1:{opts.foxglove_port}: {e}") from None
        write = recorder.callback(run.step_s if run.clock == "lockstep" else None,
                                  raw=lambda: driver.last_raw, flush_each=False,
                                  topics=recorded_by_driver(graph))

        def on_message(topic: str, step: int, msg: Message) -> None:
            monitor.on_message(topic, step, msg)
            write(topic, step, msg)

    driver = Driver(graph, data, run, on_message=on_message,
                    restart_policy=lambda group, t: mission.may_restart(monitor.as_state),
                    on_drained=recorder.on_drained if recorder is not None else None,
                    on_records=recorder.append if recorder is not None else None)
    dashboard = None
    run_end = mission.run_end()
    interrupt = Interrupt()
    estop_first = (opts.hardware == "car" if opts.estop_on_interrupt is None
                   else opts.estop_on_interrupt)
    master = next((n for n, s in graph.spec.nodes.items() if s.kind == "master"), None)
    interrupted: dict[str, Any] = {}

    def stop_after_signal(d: Driver) -> bool:
        """After SIGINT/SIGTERM: stop now; or, where the AS must first request the E-stop (the
        car) while it drives, once it has: the master is deactivated, so its heartbeat stops
        and the gateway's watchdog requests the E-stop, as when the master dies (or once
        ``ESTOP_WAIT_S`` passed)."""
        interrupted.setdefault("t_s", round(d.t, 3))
        driving = AsState.DRIVING in (monitor.as_state, monitor.vcu_state)
        if "estop_asked_t_s" not in interrupted:
            if not (estop_first and driving and master is not None):
                return True
            interrupted["estop_asked_t_s"] = round(d.t, 3)
            try:
                d.lifecycle(master, "deactivate")
            except Exception:  # noqa: BLE001 - its host is gone: the gateway's watchdog acts
                pass
        return (monitor.estop_request_t is not None or monitor.vcu_emergency_t is not None
                or time.monotonic() - interrupt.at > ESTOP_WAIT_S)

    def until(d: Driver) -> bool:
        if interrupt.signal is not None:
            return stop_after_signal(d)
        if limit_from_off and past_limit(d.t, monitor.left_off_t, max_time):
            time_limited["after_s"] = round(d.t - monitor.left_off_t, 3)
            return True
        truth = d.latest.get("sim/truth")
        ref = d.latest.get("sim/referee")
        speed = truth.v if truth is not None else monitor.wheel_speed
        return run_end(d.t, monitor.as_state, monitor.vcu_state, monitor.vcu_emergency_t is not None,
                       speed, ref is not None and ref.dnf, asms_off=monitor.asms_off)

    def show(d: Driver) -> None:
        if progress is None:
            return
        truth = d.latest.get("sim/truth") or d.latest.get("ekf/state")  # the car: its estimate
        ms = d.latest.get("master/as_status")
        mst = d.latest.get("master/mission")
        progress({"t": d.t, "as": AS_NAMES[monitor.as_state],
                  "substate": ms.substate if ms else "", "lap": mst.lap if mst else 0,
                  "speed": truth.v if truth else 0.0})

    wall0 = time.perf_counter()
    node_stats: dict[str, Any] = {}
    clocks: dict[str, Any] | None = None  # each node's clock against the driver's (>= 2 nodes)
    with interrupt:  # a signal while starting aborts the start; while driving, ends the run
        try:
            if not inprocess:
                from fsactors.runtime.ray_host import init_ray

                try:  # join the cluster at opts.address, or start a local one
                    init_ray(address=opts.address, include_dashboard=opts.dashboard)
                except ConnectionError as e:
                    raise RunError(f"cannot reach the Ray cluster: {e}") from None
                interrupt.install()  # again: ray.init put its own SIGTERM handler (an exit)
                from fsactors.runtime.cluster_probe import check_run_clocks

                # on the wall clock each host stamps with its own clock: they must agree
                clocks = check_run_clocks(graph.spec.clock.max_offset_ms)
                if clocks is not None and clocks["problems"] and run.clock == "wall":
                    raise RunError(clocks["problems"][0])
            if opts.dashboard:
                from fsactors.dashboard.server import Dashboard
                from fsactors.dashboard.health_view import HealthView

                try:
                    dashboard = Dashboard(HealthView(driver, monitor).snapshot,
                                          port=opts.dashboard_port).start()
                except OSError as e:
                    raise RunError(f"cannot serve the dashboard on 127.0.0.1:"
                                   f"{opts.dashboard_port}: {e}") from None
            driver.start()
            interrupt.phase = "drive"
            limit = math.inf if limit_from_off else max_time
            if run.clock == "wall":
                driver.run_wall(until, limit, show)
            else:
                driver.run_lockstep(until, limit, show)
            interrupt.phase = "stop"
            node_stats = driver.host_stats()
            driver.realtime()  # (kept in driver.last_realtime for the report)
        except KeyboardInterrupt:
            interrupt.phase = "stop"  # first: no further raise from its handler
            if interrupt.signal is None:  # not one of the run's signals
                raise
        finally:
            interrupt.phase = "stop"
            driver.shutdown()
            cleanup_run(run)
            if recorder is not None:
                recorder.close()
            if interrupt.at is not None:  # the hosts stopped, the recording closed
                interrupted["stopped_after_s"] = round(time.monotonic() - interrupt.at, 3)
            if dashboard is not None:
                time.sleep(0.0 if interrupt.signal else opts.dashboard_linger_s)
                dashboard.stop()
    wall = time.perf_counter() - wall0
    track = _sim_track(graph, opts)
    rep = _report(opts, graph, mission, driver, monitor, wall, node_stats, faults, track)
    rep["time_limit"] = {"limit_s": max_time, "from": "AS Off left" if limit_from_off
                         else "run start", "reached": bool(time_limited)}
    rep["clocks"] = clocks
    if interrupt.signal is not None:
        rep["completed"] = False
        rep["interrupted"] = {"signal": interrupt.signal, "t_s": None, **interrupted}
    else:
        rep["interrupted"] = None
    text = json.dumps(rep, indent=2)
    (out / "report.json").write_text(text)
    if rep["score"] is not None:
        from fsactors.sim.scoring import score_table

        (out / "score.md").write_text(score_table(rep["score"]))
    report = json.loads(text)  # the caller gets exactly what the file says
    if interrupt.signal is None:  # asked to stop: the report now, no plots
        _plot(track, monitor, out, report)
    if opts.trace:
        (out / "trace.json").write_text(json.dumps(driver.trace))
    return report


ESTOP_WAIT_S = 1.0  # wall s an interrupted run on the car waits for its E-stop request


def past_limit(t: float, left_off_t: float | None, limit_s: float) -> bool:
    """Whether a run without a simulator is past its time limit at run time ``t`` (s): the
    limit counts from the VCU leaving AS Off (``left_off_t``; None: still in AS Off, no limit)."""
    return left_off_t is not None and t - left_off_t > limit_s


def _check_port_free(port: int) -> None:
    """RunError unless the dashboard can listen on 127.0.0.1:``port``, checked before Ray
    starts (what a busy port would otherwise leave behind: Ray's processes and temp folder)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the dashboard's server
        try:
            s.bind(("127.0.0.1", port))
        except (OSError, OverflowError) as e:
            why = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
            raise RunError(f"--dashboard-port {port}: cannot serve the dashboard on "
                           f"127.0.0.1:{port}: {why}") from None


RECOVERY_S = 0.5  # s after a fault's window still counted as its effect on localisation


def _loc_errors(mon: _Monitor) -> tuple[np.ndarray, np.ndarray]:
    """(t, |EKF position − truth|) (s, m) at every truth stamp the EKF also published."""
    est = {round(t, 4): (x, y) for t, x, y in mon.estimate}
    rows = [(t, math.hypot(e[0] - x, e[1] - y)) for t, x, y, _ in mon.trajectory
            if (e := est.get(round(t, 4))) is not None]
    a = np.asarray(rows, float).reshape(-1, 2)
    return a[:, 0], a[:, 1]


def _loc_summary(err: np.ndarray) -> dict[str, float] | None:
    """Localisation error percentiles over the run (m)."""
    if not err.size:
        return None
    p50, p99 = np.percentile(err, [50, 99])
    return {"p50_m": round(float(p50), 3), "p99_m": round(float(p99), 3),
            "max_m": round(float(err.max()), 3), "n": int(err.size)}


def _fault_effect(f: Fault, loc: tuple[np.ndarray, np.ndarray]) -> dict[str, float | None]:
    """For a fault with a duration: the largest localisation error (m) in its window and the
    ``RECOVERY_S`` after it."""
    t, err = loc
    if f.duration_s is None:
        return {}
    inside = err[(t >= f.at_s - 1e-9) & (t <= f.at_s + f.duration_s + RECOVERY_S + 1e-9)]
    return {"loc_error_max_m": round(float(inside.max()), 3) if inside.size else None}


def _cross_track_rmse(track, mon: _Monitor) -> float | None:
    """RMS distance (m) of the car (truth, while faster than 1 m/s) from the track's centre
    line; None without a simulator or motion."""
    if track is None or not mon.trajectory:
        return None
    traj = np.asarray(mon.trajectory)
    moving = traj[traj[:, 3] > 1.0, 1:3]
    if not len(moving) or len(track.centerline) < 2:
        return None
    return round(float(np.sqrt(np.mean(_centreline_distance(track, moving) ** 2))), 3)


def _centreline_distance(track, xy: np.ndarray) -> np.ndarray:
    """Distance (m, 2 cm resolution) of each point (T,2) from the track's centre line; NaN
    where the track has no centre line."""
    if len(track.centerline) < 2:
        return np.full(len(xy), np.nan)
    from scipy.spatial import cKDTree

    from fsactors.planning.geometry import resample

    line = resample(np.asarray(track.centerline, float), 0.02, track.closed)
    return cKDTree(line).query(xy)[0]


def _score(opts: RunOptions, mission, ref, final: AsState, track) -> dict[str, Any] | None:
    """The FS score of the referee's laps and penalties (None without a referee, or for a
    mission without points): an unsafe stop unless the car stopped in the zone in AS Finished."""
    if ref is None or track is None:
        return None
    from fsactors.sim.scoring import score_run
    from fsactors.sim.tracks import arc_length

    lap_m = float(arc_length(np.asarray(track.centerline, float), track.closed)[-1])
    return score_run(mission.name, ref.laps, ref.lap_ends, ref.penalties,
                     laps_required=mission.laps, dnf_reason=ref.dnf_reason,
                     stopped_ok=ref.finished and final is AsState.FINISHED,
                     lap_length_m=lap_m, best_time_s=opts.best_time_s)


NO_REFEREE = "no referee: only a simulator knows the cones hit, the track limits and the penalties"
MISSION_WITHOUT_REFEREE = "the simulator has no referee for this mission (nothing to count)"
NO_TRUTH = "no ground truth: only a simulator knows where the car really was"
REFEREE_KEYS = ("cones_hit", "cones_hit_xy", "off_course", "penalties", "dnf", "dnf_reason")


def _report(opts: RunOptions, graph: Graph, mission, driver: Driver, mon: _Monitor, wall: float,
            node_stats: dict[str, Any], faults: tuple[Fault, ...], track) -> dict[str, Any]:
    """The report: the referee's figures where a simulator ran, else the car's own (laps from
    map awareness, the stop distance from the car's estimate) and ``null`` for what only a
    referee or ground truth knows, each with its reason in ``null_reasons``."""
    ref = driver.latest.get("sim/referee")
    final = mon.vcu_state or mon.as_state  # the VCU's word: it outlives a dead master
    sim_t = driver.stats.steps * driver.run.step_s if driver.run.clock == "lockstep" else driver.t
    score = _score(opts, mission, ref, final, track)
    if score is not None:  # the laps with their penalties
        laps = score["laps"]
    elif ref is not None:
        laps = [{"index": i + 1, "time_s": round(t, 3), "timed": timed}
                for i, (t, timed) in enumerate(ref.laps)]
    else:
        laps = mon.laps.laps()
    fault_t = min([f.at_s for f in faults] + [e.t for e in driver.stats.events if e.what in ("died", "hung")],
                  default=None)
    ebs_t = min([t for t in (mon.estop_request_t, mon.vcu_emergency_t) if t is not None], default=None)
    reaction = None
    if fault_t is not None and ebs_t is not None and ebs_t >= fault_t - 1e-9:
        reaction = round((ebs_t - fault_t) * 1e3, 1)
    expected = mission.expected_final
    laps_ok = mission.laps == 0 or len(laps) >= mission.laps
    completed = final is expected and laps_ok and (ref is None or not ref.dnf)
    loc = _loc_errors(mon)
    null_reasons: dict[str, str] = {}
    if ref is None:
        why = NO_REFEREE if "sim" not in graph.spec.nodes else MISSION_WITHOUT_REFEREE
        null_reasons.update({k: why for k in (*REFEREE_KEYS, "score")})
    if not mon.trajectory:
        null_reasons.update({k: NO_TRUTH for k in ("localisation", "cross_track_rmse_m")})
    return {
        "mission": mission.name,
        "track": opts.track or "default",
        "seed": opts.seed,
        "completed": bool(completed),
        "final_as_state": AS_NAMES[final],
        "final_master_state": AS_NAMES[mon.as_state],
        "expected_final_as_state": AS_NAMES[expected],
        "laps": laps,
        "laps_from": "referee" if ref is not None else "map awareness",
        "cones_hit": ref.cones_hit if ref is not None else None,
        "cones_hit_xy": [[round(x, 2), round(y, 2)] for x, y in ref.hit_xy] if ref is not None else None,
        "off_course": ref.off_course if ref is not None else None,
        "penalties": [{"kind": k, "t": round(t, 3), "x": round(x, 2), "y": round(y, 2)}
                      for k, t, x, y in ref.penalties] if ref is not None else None,
        "score": score,
        "dnf": bool(ref.dnf) if ref is not None else None,
        "dnf_reason": ref.dnf_reason if ref is not None else None,
        "ebs_triggered": mon.vcu_emergency_t is not None,
        "ebs_reaction_ms": reaction,
        "emergency_reason": mon.emergency_reason,
        "estop_request_t_s": mon.estop_request_t,
        "stop_distance_m": _stop_distance(mon),
        "sim_time_s": round(sim_t, 3),
        "wall_time_s": round(wall, 3),
        "realtime_factor": round(sim_t / max(driver.stats.wall_s, 1e-9), 2),
        "latency": {k: _percentiles(v) for k, v in mon.latency.items() if v},
        "as_history": [[round(t, 3), s] for t, s in mon.as_history],
        "events": [e.__dict__ for e in driver.stats.events],
        "faults": [{**f.__dict__, **_fault_effect(f, loc)} for f in faults],
        "localisation": _loc_summary(loc[1]),
        "cross_track_rmse_m": _cross_track_rmse(track, mon),
        "null_reasons": null_reasons,
        "nodes": node_stats,
        "placement": driver.placement(),
        "dataplane": driver.dataplane(),
        "realtime": driver.last_realtime,
        "session": describe_session(),
    }


def _stop_distance(mon: _Monitor) -> float | None:
    """Distance (m) the car went from the VCU's emergency to where it stood at the end: on the
    ground truth where a simulator ran, else on the car's own estimate (the EKF)."""
    if mon.vcu_emergency_t is None:
        return None
    path = [p[:3] for p in mon.trajectory] or mon.estimate
    if not path:
        return None
    start = next((p for p in path if p[0] >= mon.vcu_emergency_t), path[-1])
    return round(math.hypot(path[-1][1] - start[1], path[-1][2] - start[2]), 3)
