"""Closed-loop driving benchmark: planner + controller nodes on a kinematic bicycle.

Seeded circuits with ground-truth cones: a discovery lap (local line from the cones seen so far:
within ``--range`` m, default 20, and ±100° of the heading), then a flying lap on the global line; lap times against the
oracle (the same speed-profile solver on the true centre line: standing start for the discovery
lap, closed loop for the flying lap). Also the skidpad timed laps (mean of the timed right and
left circles), cones hit, cross-track RMSE, and per-call costs of the planner (200-cone map) and
the controller.

    .venv/bin/python bench/driving.py [--json PATH] [--lookahead speed|speed_error] [--no-ff]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from fsactors.actors.base import NodeContext
from fsactors.actors.controller import ControllerNode
from fsactors.actors.planner import PlannerNode
from fsactors.messages import MapAwareness, Path, TrackBoundaries, VehicleState
from fsactors.planning.geometry import curvature, polyline_length, resample
from fsactors.planning.speed_profile import SpeedLimits, oracle_lap_time

DT = 0.01  # s, controller and integrator step
CONE_R = 0.114  # m, cone base radius
CAR_HALF_WIDTH = 0.7  # m
CAR_FRONT, CAR_REAR = 2.0, -0.3  # m, body extent along x from the rear axle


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


def cones_hit(traj: np.ndarray, cones: np.ndarray) -> int:
    """Cones touched by the body rectangle along a trajectory (T,3: x, y, yaw)."""
    hit = np.zeros(len(cones), bool)
    for x, y, yaw in traj[::5]:
        rel = cones - [x, y]
        c, s = math.cos(yaw), math.sin(yaw)
        lx, ly = rel @ [c, s], rel @ [-s, c]
        hit |= ((lx > CAR_REAR - CONE_R) & (lx < CAR_FRONT + CONE_R)
                & (np.abs(ly) < CAR_HALF_WIDTH + CONE_R))
    return int(hit.sum())


def _nodes(mission, lookahead, ff, **planner_params):
    planner = PlannerNode("planner", {"mission": mission, **planner_params})
    ctrl = ControllerNode("controller", {"mission": mission, "lookahead_mode": lookahead,
                                         "feedforward": ff})
    for node in (planner, ctrl):
        node.configure(NodeContext(seed=1))
        node.activate()
    return planner, ctrl


def run_circuit(seed: int, lookahead: str, ff: bool, v_max: float = 15.0,
                sensor_range: float = 20.0, local_end_speed: float = 0.0):
    centre, left, right = make_circuit(seed)
    lap_len = polyline_length(centre, True)
    p0, p1 = centre[0], centre[1]
    car = Car(*p0, math.atan2(*(p1 - p0)[::-1]))
    planner, ctrl = _nodes("trackdrive", lookahead, ff, v_max=v_max, total_laps=2,
                           local_end_speed=local_end_speed)
    seen_l, seen_r = np.zeros(len(left), bool), np.zeros(len(right), bool)
    t, laps, lap_start, lap_times, dist = 0.0, 0, 0.0, [], 0.0
    traj, xte = [], []
    while laps < 2 and t < 200:
        pos = np.array([car.x, car.y])
        for cones, seen in ((left, seen_l), (right, seen_r)):
            rel = cones - pos
            bearing = np.arctan2(rel[:, 1], rel[:, 0]) - car.yaw
            bearing = np.arctan2(np.sin(bearing), np.cos(bearing))
            seen |= (np.hypot(*rel.T) < sensor_range) & (np.abs(bearing) < math.radians(100))
        closed = laps >= 1 or (seen_l.all() and seen_r.all())  # the mapper closed the loop
        bl = left if closed else left[: _prefix(seen_l)]
        br = right if closed else right[: _prefix(seen_r)]
        state = car.state(t)
        tb = TrackBoundaries(stamp=t, left=bl, right=br, loop_closed=closed)
        aw = MapAwareness(stamp=t, laps_completed=laps)
        if round(t / DT) % 10 == 0:
            planner.on_input("state", state, t)
            planner.on_input("boundaries", tb, t)
            planner.on_input("awareness", aw, t)
            planner.on_timer(t)
            for _, path in planner.drain():
                ctrl.on_input("path", path, t)
        ctrl.on_input("state", state, t)
        ctrl.on_timer(t)
        (_, cmd), = ctrl.drain()
        xte.append(ctrl.last.get("cross_track_m", 0.0))
        x_old = car.x - p0[0], car.y - p0[1]
        car.step(cmd.steer, cmd.accel)
        t += DT
        dist += car.v * DT
        traj.append((car.x, car.y, car.yaw))
        tang = p1 - p0
        if dist > 0.5 * lap_len * (laps + 1) and np.dot(x_old, tang) < 0 <= np.dot(
                (car.x - p0[0], car.y - p0[1]), tang) and np.hypot(car.x - p0[0], car.y - p0[1]) < 5:
            lap_times.append(t - lap_start)
            lap_start, laps = t, laps + 1
    lim = SpeedLimits(v_max=v_max)
    oracle_disc = oracle_lap_time(centre, lim, closed=True, v_start=0.0)
    oracle_glob = oracle_lap_time(centre, lim, closed=True)
    xte = np.asarray(xte[200:])
    return {
        "disc_ratio": lap_times[0] / oracle_disc if lap_times else float("inf"),
        "glob_ratio": lap_times[1] / oracle_glob if len(lap_times) > 1 else float("inf"),
        "cones_hit": cones_hit(np.asarray(traj), np.vstack([left, right])),
        "xte_rmse": float(np.sqrt(np.mean(xte**2))),
        "lap_times": lap_times, "oracle": (oracle_disc, oracle_glob),
    }


def _prefix(seen: np.ndarray) -> int:
    """Length of the seen prefix of an ordered boundary (the mapper's ordered cones)."""
    return int(np.argmin(seen)) if not seen.all() else len(seen)


def run_skidpad(lookahead: str, ff: bool, a_lat: float = 9.81):
    car = Car(0.0, 0.0, math.pi / 2)
    planner, ctrl = _nodes("skidpad", lookahead, ff, a_lat_max=a_lat)
    c = np.array([0.0, 15.0])
    t, crossings, side, xte = 0.0, [], None, []
    while t < 60 and car.v >= 0:
        st = car.state(t)
        if round(t / DT) % 10 == 0:
            planner.on_input("state", st, t)
            planner.on_timer(t)
            for _, path in planner.drain():
                ctrl.on_input("path", path, t)
        ctrl.on_input("state", st, t)
        ctrl.on_timer(t)
        (_, cmd), = ctrl.drain()
        xte.append(ctrl.last.get("cross_track_m", 0.0))
        car.step(cmd.steer, cmd.accel)
        t += DT
        new_side = car.y >= c[1]
        if side is not None and new_side and not side and abs(car.x) < 3:
            crossings.append(t)
        side = new_side
        if len(crossings) >= 6 or (len(crossings) == 5 and car.v < 0.05):
            break
    # crossings: 0 start right_1, 1 start right_2, 2 start left_1, 3 start left_2, 4 exit
    timed = [crossings[2] - crossings[1], crossings[4] - crossings[3]]
    return float(np.mean(timed)), float(np.sqrt(np.mean(np.square(xte))))


def time_planner(n_cones: int = 200, reps: int = 50):
    rng = np.random.default_rng(7)
    _, left, right = make_circuit(3, spacing=1.0)
    li = np.sort(rng.choice(len(left), n_cones // 2, replace=False))
    ri = np.sort(rng.choice(len(right), n_cones // 2, replace=False))
    left, right = left[li], right[ri]
    planner, _ = _nodes("trackdrive", "speed_error", True)
    st = VehicleState(stamp=0.0, x=float(left[10, 0]), y=float(left[10, 1]) - 1.5, yaw=0.0)
    planner.on_input("state", st, 0.0)
    planner.on_input("boundaries", TrackBoundaries(stamp=0.0, left=left, right=right), 0.0)
    ts = []
    for i in range(reps):
        t0 = time.perf_counter()
        planner.on_timer(0.1 * i)
        ts.append(time.perf_counter() - t0)
        planner.drain()
    planner.on_input("boundaries", TrackBoundaries(stamp=0.0, left=left, right=right,
                                                   loop_closed=True), 0.0)
    planner.on_input("awareness", MapAwareness(stamp=0.0, laps_completed=1), 0.0)
    t0 = time.perf_counter()
    planner.on_timer(10.0)
    t_global = time.perf_counter() - t0
    return 1e3 * float(np.median(ts)), 1e3 * t_global


def time_controller(reps: int = 2000):
    centre, _, _ = make_circuit(3)
    _, ctrl = _nodes("trackdrive", "speed_error", True)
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the figures as JSON to this path")
    ap.add_argument("--lookahead", default="speed_error", choices=["speed", "speed_error"])
    ap.add_argument("--no-ff", action="store_true", help="speed controller without feed-forward")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--range", type=float, default=20.0, help="cone sensing range (m)")
    ap.add_argument("--local-end-speed", type=float, default=0.0, help="m/s at a local horizon")
    args = ap.parse_args()
    ff = not args.no_ff
    runs = [run_circuit(s, args.lookahead, ff, sensor_range=args.range,
                        local_end_speed=args.local_end_speed) for s in args.seeds]
    skid, skid_xte = run_skidpad(args.lookahead, ff)
    planner_ms, global_ms = time_planner()
    res = {
        "lookahead": args.lookahead,
        "feedforward": ff,
        "sensor_range_m": args.range,
        "lap_time_ratio_global": float(np.mean([r["glob_ratio"] for r in runs])),
        "lap_time_ratio_discovery": float(np.mean([r["disc_ratio"] for r in runs])),
        "cones_hit": int(sum(r["cones_hit"] for r in runs)),
        "skidpad_timed_lap_s": skid,
        "cross_track_rmse_m": float(np.mean([r["xte_rmse"] for r in runs])),
        "skidpad_cross_track_rmse_m": skid_xte,
        "planner_ms": planner_ms,
        "planner_global_once_ms": global_ms,
        "controller_ms": time_controller(),
    }
    print(f"{'figure':34s} value")
    for k, v in res.items():
        print(f"{k:34s} {v:.4g}" if isinstance(v, float) else f"{k:34s} {v}")
    for s, r in zip(args.seeds, runs):
        print(f"seed {s}: laps {[round(x, 2) for x in r['lap_times']]} s, oracle "
              f"{[round(x, 2) for x in r['oracle']]} s, cones hit {r['cones_hit']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
