"""Closed-loop driving benchmark: the planner and controller nodes, with the mission configs'
parameters, on a kinematic bicycle, judged by the simulator's referee (laps, cones hit,
off-course, the stop).

Tracks: seeded generated circuits (``fsactors.sim.tracks.generate``, trackdrive kind: 200-400 m,
corners down to 4.5 m centre-line radius), driven for a discovery lap and one global lap, then
the stop; the rule skidpad and acceleration layouts. Perception, both fed the true pose
(localisation is bench/estimation.py's):

- ``truth``: the ordered cones up to the first one not yet seen (within ``--range`` m, default
  15 as the camera model, and ±100° of the heading); the whole loop once all were seen;
- ``model``: the simulator's cone model (fsactors/configs/sensors.yaml: the paper's range error, detection
  fall-off, colour confusion, occlusion, 30 Hz, 100 ms latency) into the mapper node (cone map,
  ordering, loop closure; layout alignment on skidpad) with the mission's mapper parameters,
  its far looks (``far_boundaries``, where the mission maps them) to the planner as on the car.

Lap times against the oracle (``bench/missions.oracles``: the planner's speed-profile solver on
the true centre line with the planner's limits). ``*_runup`` ratios start the oracle standing
where the car starts and time it between the same gate crossings (like for like); the plain
ones start it standing at the gate, which the car crosses already moving (favourable). Targets:
discovery ≤ 1.30, global ≤ 1.10, zero cones, skidpad timed lap ≤ 6.5 s. Also cross-track RMSE
(against the path the controller follows), peak and 99th-percentile lateral acceleration (the
worst run's), and the per-call cost of the planner (a discovery line from a 200-cone map, with
the far looks: ``planner_ms`` p50, ``planner_p95_ms``; target ≤ 5 ms) and the controller.

    .venv/bin/python bench/driving.py [--json PATH] [--lookahead speed|speed_error] [--no-ff]
        [--seeds 1 2] [--range 15]
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import time

import numpy as np

from fsactors.actors.awareness import AwarenessNode
from fsactors.actors.base import NodeContext
from fsactors.actors.controller import ControllerNode
from fsactors.actors.mapper import MapperNode
from fsactors.actors.planner import PlannerNode
from fsactors.app.mission_run import RunOptions
from fsactors.graph.loader import build_graph
from fsactors.messages import MapAwareness, Path, TrackBoundaries, VehicleState
from fsactors.planning.geometry import curvature, resample
from fsactors.sim.perception_model import ConePerceptionModel
from fsactors.sim.referee import Referee
from fsactors.sim.sensors import load_sensors_config
from fsactors.sim.tracks import Track, acceleration, generate, skidpad
from missions import oracles  # bench/missions.py: the oracle lap times

DT = 0.01  # s, controller and integrator step


class Car:
    """Kinematic bicycle at the rear axle; steering with a 30 ms lag and a 60 °/s rate limit,
    acceleration with a 50 ms lag; v ≥ 0."""

    def __init__(self, x, y, yaw, wheelbase=1.53, steer_rate=math.radians(60)):
        self.x, self.y, self.yaw, self.v, self.steer, self.a = x, y, yaw, 0.0, 0.0, 0.0
        self.L, self.rate = wheelbase, steer_rate

    def step(self, steer_cmd, accel_cmd, dt=DT):
        d = np.clip((steer_cmd - self.steer) * dt / 0.03, -self.rate * dt, self.rate * dt)
        self.steer += d
        self.a += (accel_cmd - self.a) * dt / 0.05
        v0 = self.v
        self.v = max(0.0, self.v + self.a * dt)
        vm = 0.5 * (v0 + self.v)
        self.yaw += vm * math.tan(self.steer) / self.L * dt
        self.x += vm * math.cos(self.yaw) * dt
        self.y += vm * math.sin(self.yaw) * dt

    def state(self, t):
        return VehicleState(stamp=t, trace=(("truth", t),), x=self.x, y=self.y, yaw=self.yaw,
                            v=self.v)


def make_circuit(seed: int, width: float = 3.0, spacing: float = 4.0):
    """A smooth random closed circuit (CCW): centre line (M,2) and left/right cones."""
    rng = np.random.default_rng(seed)
    th = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    for _ in range(100):
        r = 35 * (1 + sum(rng.uniform(0, 0.12) * np.cos(k * th + rng.uniform(0, 2 * np.pi))
                          for k in (2, 3, 4)))
        c = np.column_stack([r * np.cos(th), r * np.sin(th)])
        c = resample(c, 0.25, closed=True)
        if np.abs(curvature(c, True)).max() < 1 / 7.0:
            break
    t = np.roll(c, -1, 0) - np.roll(c, 1, 0)
    t /= np.hypot(*t.T)[:, None]
    n = np.column_stack([-t[:, 1], t[:, 0]])
    cones = []
    for side in (+1, -1):
        b = c + side * 0.5 * width * n
        cones.append(resample(b, spacing, closed=True))
    return c, cones[0], cones[1]


def mission_params(mission: str) -> dict[str, dict]:
    """Each node's validated parameters in the mission's graph (what ``fsactors start`` runs)."""
    graph, _ = build_graph(RunOptions(mission=mission))
    return {name: params.model_dump() for name, params in graph.params.items()}


def _started(node, seed: int):
    node.configure(NodeContext(seed=seed))
    node.activate()
    return node


class TruthCones:
    """Ground-truth perception: the ordered boundaries up to the first cone not yet seen
    (within ``sensor_range`` m and ±100° of the heading); the whole loop once every cone has
    been seen or after the first lap."""

    def __init__(self, track: Track, sensor_range: float):
        self.left, self.right = track.left, track.right
        if track.closed:  # in driving order from the first cone ahead of the car's start
            x, y, yaw = track.start_pose
            self.left, self.right = (_from_first_ahead(b, x, y, yaw) for b in (self.left, self.right))
        self.range = sensor_range
        self.closed_track = track.closed
        self.far_boundaries = None  # every cone is where it is: no far, range-biased looks
        self.map = None  # awareness sees the boundaries only (no orange gates)
        self.seen = [np.zeros(len(track.left), bool), np.zeros(len(track.right), bool)]

    def update(self, car: Car, t: float, laps: int):
        pos = np.array([car.x, car.y])
        for cones, seen in zip((self.left, self.right), self.seen):
            rel = cones - pos
            bearing = np.arctan2(rel[:, 1], rel[:, 0]) - car.yaw
            bearing = np.arctan2(np.sin(bearing), np.cos(bearing))
            seen |= (np.hypot(*rel.T) < self.range) & (np.abs(bearing) < math.radians(100))
        closed = self.closed_track and (laps >= 1 or all(s.all() for s in self.seen))
        bl = self.left if closed else self.left[: _prefix(self.seen[0])]
        br = self.right if closed else self.right[: _prefix(self.seen[1])]
        return TrackBoundaries(stamp=t, left=bl, right=br, loop_closed=closed), None


class ModelledCones:
    """Modelled perception: the simulator's cone model into the mapper node, fed the true
    pose; returns the mapper's latest boundaries and any new layout (skidpad alignment), and
    keeps its latest ``far_boundaries`` (far looks; None unless the mission maps them)."""

    def __init__(self, track: Track, seed: int, mapper_params: dict):
        params = load_sensors_config().perception
        self.model = ConePerceptionModel(params, track.cones_xy, track.cones_color,
                                         np.random.default_rng(seed))
        self.period, self.latency = 1.0 / params.rate_hz, params.latency_s
        self.mapper = _started(MapperNode("mapper", mapper_params), seed)
        self.pending: collections.deque = collections.deque()
        self.next_frame, self.latest, self.far_boundaries, self.map = 0.0, None, None, None

    def update(self, car: Car, t: float, laps: int):
        self.mapper.on_input("state", car.state(t), t)
        if t >= self.next_frame - 1e-9:
            self.pending.append(self.model.observe(car.x, car.y, car.yaw, t))
            self.next_frame += self.period
        layout = None
        while self.pending and self.pending[0].stamp + self.latency <= t + 1e-9:
            self.mapper.on_input("cones", self.pending.popleft(), t)
            for port, msg in self.mapper.drain():
                if port == "boundaries":
                    self.latest = msg
                elif port == "far_boundaries":
                    self.far_boundaries = msg
                elif port == "map":
                    self.map = msg
                elif port == "layout":
                    layout = dict(msg.values)
        return self.latest, layout


def _from_first_ahead(cones: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """A closed boundary (N,2) rolled to start at its nearest cone ahead of pose (x, y, yaw)."""
    rel = cones - (x, y)
    d = np.where(rel @ (math.cos(yaw), math.sin(yaw)) > 0, np.hypot(*rel.T), np.inf)
    return np.roll(cones, -int(np.argmin(d)), axis=0)


def _prefix(seen: np.ndarray) -> int:
    """Length of the seen prefix of an ordered boundary (the mapper's ordered cones)."""
    return int(np.argmin(seen)) if not seen.all() else len(seen)


def drive(track: Track, mission: str, perception: str, seed: int, args, laps: int | None = None,
          awareness: bool = False) -> dict:
    """One run of ``mission`` on ``track``; the referee's summary plus the oracle ratios.
    ``awareness``: the planner takes laps and finish from the awareness node (the AS's own lap
    counting, fed the state, the map and the boundaries) instead of the referee's laps; the row
    adds ``as_laps`` and ``as_finish`` (the awareness's finish)."""
    params = mission_params(mission)
    pp = dict(params["planner"], **({"total_laps": laps} if laps else {}))
    cp = dict(params.get("controller", {}), feedforward=not args.no_ff)
    if args.lookahead:
        cp["lookahead_mode"] = args.lookahead
    planner = _started(PlannerNode("planner", pp), seed)
    ctrl = _started(ControllerNode("controller", cp), seed)
    cones = (TruthCones(track, args.range) if perception == "truth"
             else ModelledCones(track, seed, params["mapper"]))
    referee = Referee(track, mission, laps=laps)
    aware = None
    if awareness:
        ap = dict(params["awareness"], **({"laps": laps} if laps else {}))
        aware = _started(AwarenessNode("awareness", ap), seed)
    aw_msg, sent = MapAwareness(stamp=0.0), {}
    car = Car(*track.start_pose, wheelbase=planner.ctx.vehicle.wheelbase)
    t, step, xte, a_lat = 0.0, 0, [], []
    while not (referee.finished or referee.dnf_reason) and t < referee.timeout_s:
        state = car.state(t)
        boundaries, layout = cones.update(car, t, len(referee.laps))
        if aware is not None:
            aw_msg = _aware(aware, sent, state, cones.map, boundaries, t)
        else:
            aw_msg = MapAwareness(stamp=t, laps_completed=len(referee.laps))
        if step % 10 == 0:  # the planner at 10 Hz
            planner.on_input("state", state, t)
            if layout:
                planner.on_params(layout)
            if boundaries is not None and (len(boundaries.left) or len(boundaries.right)):
                planner.on_input("boundaries", boundaries, t)
            if cones.far_boundaries is not None:
                planner.on_input("far_boundaries", cones.far_boundaries, t)
            planner.on_input("awareness", aw_msg, t)
            planner.on_timer(t)
            for _, path in planner.drain():
                ctrl.on_input("path", path, t)
        ctrl.on_input("state", state, t)
        ctrl.on_timer(t)
        (_, cmd), = ctrl.drain()
        if referee.laps or mission == "skidpad":  # tracking error from the first gate on
            xte.append(ctrl.last.get("cross_track_m", 0.0))
        a_lat.append(abs(car.v**2 * math.tan(car.steer) / car.L))
        car.step(cmd.steer, cmd.accel)
        t, step = t + DT, step + 1
        referee.update(t, car.x, car.y, car.yaw, car.v)
    row = referee.summary()
    if aware is not None:
        row.update(as_laps=aw_msg.laps_completed, as_finish=aw_msg.finish_reached)
    lap_s = [lap["time_s"] for lap in row["laps"]]
    oracle = oracles(track, mission, planner.limits)
    if mission == "trackdrive" and lap_s:
        for key in ("discovery", "discovery_runup"):
            row[f"ratio_{key}"] = lap_s[0] / oracle[key]
        if len(lap_s) > 1:
            row["ratio_global"] = float(np.mean(lap_s[1:])) / oracle["global"]
    elif mission == "acceleration" and lap_s:
        row["ratio_run"], row["ratio_run_runup"] = (lap_s[0] / oracle["run"],
                                                    lap_s[0] / oracle["run_runup"])
    elif mission == "skidpad":
        timed = [lap["time_s"] for lap in row["laps"] if lap["timed"]]
        row["timed_lap_s"] = float(np.mean(timed)) if len(timed) == 2 else float("inf")
    row.update(track=track.name, perception=perception, seed=seed, oracle=oracle,
               lap_times=lap_s, sim_time_s=round(t, 2), peak_lat_accel=max(a_lat),
               p99_lat_accel=float(np.percentile(a_lat, 99)),
               xte_rmse=float(np.sqrt(np.mean(np.square(xte)))) if xte else float("nan"))
    return row


def _aware(node, sent: dict, state: VehicleState, cone_map, boundaries, t: float
           ) -> MapAwareness:
    """The awareness node's output for ``state``, after giving it the latest map and boundaries
    if they are new (``sent``: what it was given last, per port)."""
    for port, msg in (("map", cone_map), ("boundaries", boundaries)):
        if msg is not None and sent.get(port) is not msg:
            sent[port] = msg
            node.on_input(port, msg, t)
    node.on_input("state", state, t)
    (_, out), = node.drain()
    return out


def _nodes(mission: str):
    return (_started(PlannerNode("planner", {"path_mode": mission}), 1),
            _started(ControllerNode("controller", {"path_mode": mission}), 1))


def time_planner(n_cones: int = 200, reps: int = 50):
    rng = np.random.default_rng(7)
    _, left, right = make_circuit(3, spacing=1.0)
    li = np.sort(rng.choice(len(left), n_cones // 2, replace=False))
    ri = np.sort(rng.choice(len(right), n_cones // 2, replace=False))
    left, right = left[li], right[ri]
    planner, _ = _nodes("trackdrive")
    # the car on the track between left cone 10 and its nearest right cone, heading along it
    mid = 0.5 * (left[10] + right[int(np.argmin(np.hypot(*(right - left[10]).T)))])
    ahead = left[12] - left[10]
    st = VehicleState(stamp=0.0, x=float(mid[0]), y=float(mid[1]),
                      yaw=float(math.atan2(ahead[1], ahead[0])))
    planner.on_input("state", st, 0.0)
    # the discovery line from the mapped cones near the car, its end speed from the far looks
    planner.on_input("boundaries", TrackBoundaries(stamp=0.0, left=left[:16], right=right[:16]),
                     0.0)
    planner.on_input("far_boundaries", TrackBoundaries(stamp=0.0, left=left, right=right), 0.0)
    ts = []
    for i in range(reps):
        t0 = time.perf_counter()
        planner.on_timer(0.1 * i)
        ts.append(time.perf_counter() - t0)
        (_, path), = planner.drain()
    length = float(np.hypot(*np.diff(path.xy, axis=0).T).sum())
    if planner.far_used != reps or length < 10.0:  # what was timed must be a real plan
        raise RuntimeError(f"timed a {length:.1f} m line, {planner.far_used}/{reps} "
                           "with the far looks")
    planner.on_input("boundaries", TrackBoundaries(stamp=0.0, left=left, right=right,
                                                   loop_closed=True), 0.0)
    planner.on_input("awareness", MapAwareness(stamp=0.0, laps_completed=1), 0.0)
    t0 = time.perf_counter()
    planner.on_timer(10.0)
    t_global = time.perf_counter() - t0
    p50, p95 = np.percentile(ts, [50, 95])
    return 1e3 * float(p50), 1e3 * float(p95), 1e3 * t_global


def time_controller(reps: int = 2000):
    centre, _, _ = make_circuit(3)
    _, ctrl = _nodes("trackdrive")
    ctrl.on_input("path", Path(stamp=0.0, xy=centre[::2], speed=np.full(len(centre[::2]), 10.0),
                               curvature=np.zeros(len(centre[::2])), closed=True), 0.0)
    ts = []
    for i in range(reps):
        k = (i // 4) % len(centre[::2])
        x, y = centre[::2][k]
        ctrl.on_input("state", VehicleState(stamp=0.0, x=float(x), y=float(y) + 0.2, v=10.0), 0.0)
        t0 = time.perf_counter()
        ctrl.on_timer(0.001 * i)
        ts.append(time.perf_counter() - t0)
        ctrl.drain()
    return 1e3 * float(np.median(ts))


def _summary(runs: list[dict]) -> dict:
    """The headline figures: per perception the mean over circuit seeds, headline = the worse."""
    res: dict = {}
    for p in ("truth", "model"):
        circ = [r for r in runs if r["perception"] == p and r["mission"] == "trackdrive"]
        for key in ("discovery", "discovery_runup", "global"):
            res[f"lap_time_ratio_{key}_{p}"] = float(np.mean([r.get(f"ratio_{key}", np.inf)
                                                              for r in circ]))
        res[f"cross_track_rmse_m_{p}"] = float(np.mean([r["xte_rmse"] for r in circ]))
        skid = [r for r in runs if r["perception"] == p and r["mission"] == "skidpad"]
        res[f"skidpad_timed_lap_s_{p}"] = skid[0]["timed_lap_s"]
        acc = [r for r in runs if r["perception"] == p and r["mission"] == "acceleration"]
        res[f"acceleration_ratio_runup_{p}"] = acc[0].get("ratio_run_runup", np.inf)
    for key in ("discovery", "discovery_runup", "global"):
        res[f"lap_time_ratio_{key}"] = max(res[f"lap_time_ratio_{key}_{p}"] for p in ("truth", "model"))
    res["skidpad_timed_lap_s"] = max(res["skidpad_timed_lap_s_truth"], res["skidpad_timed_lap_s_model"])
    res["cross_track_rmse_m"] = max(res["cross_track_rmse_m_truth"], res["cross_track_rmse_m_model"])
    res["cones_hit"] = int(sum(r["cones_hit"] for r in runs))
    res["off_course"] = int(sum(r["off_course"] for r in runs))
    res["all_finished"] = all(r["finished"] for r in runs)
    res["max_lat_accel_mps2"] = max(r["peak_lat_accel"] for r in runs)
    res["lat_accel_p99_mps2"] = max(r["p99_lat_accel"] for r in runs)  # worst run's p99
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the figures as JSON to this path")
    ap.add_argument("--lookahead", choices=["speed", "speed_error"],
                    help="override the missions' lookahead mode")
    ap.add_argument("--no-ff", action="store_true", help="speed controller without feed-forward")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2], help="generated circuits")
    ap.add_argument("--range", type=float, default=15.0, help="truth perception range (m)")
    args = ap.parse_args()
    runs = []
    for perception in ("truth", "model"):
        for seed in args.seeds:
            runs.append(drive(generate(seed, "trackdrive"), "trackdrive", perception, seed, args,
                              laps=2))
        runs.append(drive(skidpad(), "skidpad", perception, 0, args))
        runs.append(drive(acceleration(), "acceleration", perception, 0, args))
    planner_ms, planner_p95_ms, global_ms = time_planner()
    res = {"lookahead": args.lookahead or "mission config", "feedforward": not args.no_ff,
           "truth_range_m": args.range, **_summary(runs), "planner_ms": planner_ms,
           "planner_p95_ms": planner_p95_ms, "planner_global_once_ms": global_ms,
           "controller_ms": time_controller()}
    print(f"{'mission':13s} {'track':13s} {'percept':7s} {'laps (s)':26s} {'ratios':30s} "
          f"{'cones':>5s} {'off':>3s} {'xte m':>6s} {'a_lat':>5s} done")
    for r in runs:
        ratios = " ".join(f"{k[6:]}={v:.3f}" for k, v in r.items() if k.startswith("ratio_"))
        print(f"{r['mission']:13s} {r['track']:13s} {r['perception']:7s} "
              f"{str([round(x, 2) for x in r['lap_times']]):26s} {ratios:30s} {r['cones_hit']:5d} "
              f"{r['off_course']:3d} {r['xte_rmse']:6.3f} {r['peak_lat_accel']:5.2f} "
              f"{r['finished']}")
    print(f"\n{'figure':38s} value")
    for k, v in res.items():
        print(f"{k:38s} {v:.4g}" if isinstance(v, float) else f"{k:38s} {v}")
    if args.json:
        res["runs"] = [{k: v for k, v in r.items() if k != "cones_hit_idx"} for r in runs]
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2, default=float)


if __name__ == "__main__":
    main()
