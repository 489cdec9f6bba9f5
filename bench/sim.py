"""Simulator benchmark: simulated seconds per wall second of the vehicle model with every
simulated sensor and modelled perception, and the rendering rate of a 1280x720 camera frame.

The car follows the centre line of a generated trackdrive circuit (a small pure-pursuit law in
this file) at ~8 m/s, stepped at ``--step-hz`` (lockstep), with the default ``fsactors/configs/sensors.yaml``
(GNSS as UBX bytes, IMU 400 Hz, magnetometer, wheel speeds, modelled cone perception 30 Hz).
The clock runs only in the simulator's code (vehicle step, truth, sensors), not in the
follower that stands in for the AS. Real-time factors are the best of ``--repeats`` runs (the
machine is shared and noisy); each also per CPU second of the benchmark's thread (``*_cpu``).
``--per-sensor`` adds the CPU µs per step of ``SensorSuite.step`` with one sensor on
(``step_us_<sensor>``; ``none``: the step's own cost, ``all``: every sensor; best of the runs) on
the truth of the vehicle's drive.

``--base REV`` compares with another commit: this script runs on a temporary git worktree of
REV and on this tree in turn (``--repeats`` child runs each, interleaved, no camera), and the
table gets a column per tree and their ratio; the JSON has each figure as ``NAME`` and
``NAME_base``.

    .venv/bin/python bench/sim.py [--json PATH] [--seconds S] [--repeats N] [--step-hz HZ]
                                  [--frames N] [--base REV] [--per-sensor]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from fsactors.sim.sensors import SensorSuite, load_sensors_config


def load_track():
    """A generated trackdrive circuit, or a 60 m ring of cones if tracks.py is missing."""
    try:
        from fsactors.sim.tracks import generate
    except ImportError:
        ang = np.linspace(0, 2 * np.pi, 60, endpoint=False)
        ring = lambda r: np.column_stack([r * np.cos(ang), r * np.sin(ang)])  # noqa: E731
        xy = np.vstack([ring(18.0), ring(22.0)])
        color = np.r_[np.zeros(60, int), np.ones(60, int)]
        return "ring (tracks.py missing)", xy, color, ring(20.0), (20.0, 0.0, math.pi / 2)
    tr = generate(1, "trackdrive")
    return tr.name, tr.cones_xy, tr.cones_color, tr.centerline, tr.start_pose


class Follower:
    """Pure pursuit on a closed polyline with a 5 m lookahead (steer in rad, + left)."""

    def __init__(self, line: np.ndarray, wheelbase: float, lookahead_m: float = 5.0):
        self.line, self.wheelbase, self.ld = line, wheelbase, lookahead_m
        seg = np.hypot(*np.diff(np.vstack([line, line[:1]]), axis=0).T)
        self.ahead = int(math.ceil(lookahead_m / max(float(np.median(seg)), 1e-3)))

    def steer(self, x: float, y: float, yaw: float) -> float:
        i = int(np.argmin((self.line[:, 0] - x) ** 2 + (self.line[:, 1] - y) ** 2))
        tx, ty = self.line[(i + self.ahead) % len(self.line)]
        alpha = math.atan2(ty - y, tx - x) - yaw
        return math.atan2(2 * self.wheelbase * math.sin(alpha), self.ld)


def truth_row(car) -> tuple[float, ...]:
    """The car's truth as the simulator hands it to the sensors (``SimWorld``); a base commit
    from before ``BicycleModel.truth_row`` builds it from the accessors as it did."""
    if hasattr(car, "truth_row"):
        return car.truth_row()
    s = car.state
    return (s.x, s.y, s.yaw, s.v, car.yaw_rate, car.ax, car.ay, s.steer, *car.wheel_rpm())


def bench_vehicle(seconds: float, step_hz: float, with_sensors: bool) -> dict[str, float]:
    from fsactors.sim.vehicle import BicycleModel

    name, cones_xy, cones_color, line, start = load_track()
    car = BicycleModel()
    car.reset(*start)
    suite = SensorSuite(load_sensors_config(), np.random.default_rng(0),
                        cones=(cones_xy, cones_color))
    follow = Follower(line, car.p.wheelbase)
    dt = 1.0 / step_hz
    n = round(seconds * step_hz)
    counts: dict[str, int] = {}
    motor_rpm = 8.0 / (2 * math.pi * car.p.wheel_radius) * 60 * car.p.motor_ratio
    wall = cpu = 0.0
    for k in range(1, n + 1):
        s = car.state
        steer = follow.steer(s.x, s.y, s.yaw)
        t0, c0 = time.perf_counter(), time.thread_time()
        car.step(dt, 0.0, 150.0, motor_rpm, 0.0, steer, False)
        out = suite.step([k * dt], [truth_row(car)]) if with_sensors else ()
        wall += time.perf_counter() - t0
        cpu += time.thread_time() - c0
        for m in out:
            counts[type(m).__name__] = counts.get(type(m).__name__, 0) + 1
    out = {"rtf": seconds / wall, "rtf_cpu": seconds / cpu, "final_speed_mps": car.state.v,
           "track": name}
    out.update({f"msgs_{k}": float(v) for k, v in sorted(counts.items())})
    return out


def bench_sensors_alone(seconds: float, step_hz: float) -> dict[str, float]:
    """Sensors and perception on a synthetic circular drive (no vehicle model)."""
    name, cones_xy, cones_color, line, _ = load_track()
    suite = SensorSuite(load_sensors_config(), np.random.default_rng(0),
                        cones=(cones_xy, cones_color))
    dt, n = 1.0 / step_hz, round(seconds * step_hz)
    rows = [(float(x), float(y), 0.1 * k * dt, 8.0, 0.1, 0.0, 0.8, 0.05, 400.0, 400.0, 400.0,
             400.0) for k in range(1, n + 1) for x, y in [line[k % len(line)]]]
    t0, c0 = time.perf_counter(), time.thread_time()
    for k, row in enumerate(rows, 1):
        suite.step([k * dt], [row])
    return {"rtf": seconds / (time.perf_counter() - t0),
            "rtf_cpu": seconds / (time.thread_time() - c0)}


SENSORS = ("gnss", "imu", "mag", "wheels", "perception")
STEP_KEYS = tuple(f"step_us_{k}" for k in (*SENSORS, "none", "all"))


def bench_per_sensor(seconds: float, step_hz: float) -> dict[str, float]:
    """CPU µs per step of ``SensorSuite.step`` with one sensor on (and with none, and all) on
    the truth rows of the vehicle's drive, recorded first."""
    from fsactors.sim.vehicle import BicycleModel

    _, cones_xy, cones_color, line, start = load_track()
    car = BicycleModel()
    car.reset(*start)
    follow = Follower(line, car.p.wheelbase)
    dt, n = 1.0 / step_hz, round(seconds * step_hz)
    motor_rpm = 8.0 / (2 * math.pi * car.p.wheel_radius) * 60 * car.p.motor_ratio
    rows = []
    for _ in range(n):
        s = car.state
        car.step(dt, 0.0, 150.0, motor_rpm, 0.0, follow.steer(s.x, s.y, s.yaw), False)
        rows.append(truth_row(car))
    cfg = load_sensors_config()
    out = {}
    for key in STEP_KEYS:
        on = key.removeprefix("step_us_")
        only = cfg.model_copy(update={name: getattr(cfg, name).model_copy(
            update={"enabled": on in (name, "all")}) for name in SENSORS})
        suite = SensorSuite(only, np.random.default_rng(0), cones=(cones_xy, cones_color))
        c0 = time.thread_time()
        for k, row in enumerate(rows, 1):
            suite.step([k * dt], [row])
        out[key] = (time.thread_time() - c0) / n * 1e6
    return out


def bench_camera(frames: int) -> dict[str, float | str]:
    try:
        from fsactors.hw.stereo import load_camera_config
        from fsactors.sim.camera import StereoRenderer
    except ImportError as err:
        return {"camera_error": f"fsactors.sim.camera.StereoRenderer missing: {err}"}
    cfg = load_camera_config("zed2i")
    cal = cfg.calibration
    if (cal.width, cal.height) != (1280, 720):
        return {"camera_error": f"zed2i calibration is {cal.width}x{cal.height}, not 1280x720"}
    _, cones_xy, cones_color, _, start = load_track()
    x, y, yaw = start
    c, s = math.cos(yaw), math.sin(yaw)
    d = cones_xy - [x, y]
    base = np.column_stack([d @ [c, s], d @ [-s, c]])
    ahead = (base[:, 0] > 0.5) & (np.hypot(*base.T) < 30.0)
    r = StereoRenderer(cal, np.random.default_rng(0), cfg.mount)
    r.render(base[ahead], cones_color[ahead], car_pose_map=start)  # warm caches
    out: dict[str, float | str] = {}
    for key, stereo in (("camera_fps", True), ("camera_fps_left_only", False)):
        t0 = time.perf_counter()
        for _ in range(frames):
            r.render(base[ahead], cones_color[ahead], car_pose_map=start, stereo=stereo)
        out[key] = frames / (time.perf_counter() - t0)
    out["camera_cones_in_view"] = float(ahead.sum())
    return out


RTF_KEYS = ("sensors_alone_rtf", "vehicle_only_rtf", "vehicle_rtf")
#: the same figures per CPU second of the benchmark's thread (``time.thread_time``): what a
#: shared machine's load changes least
KEYS = RTF_KEYS + tuple(f"{k}_cpu" for k in RTF_KEYS)


def compare_with_base(args: argparse.Namespace) -> dict[str, float | str] | None:
    """The real-time factors of this tree and of ``args.base`` (best of ``args.repeats`` child
    runs each, interleaved); None (after one line on stderr) if the base cannot be built."""
    from abtree import ROOT, BaseTreeError, base_tree, run_in

    child = ["--seconds", str(args.seconds), "--step-hz", str(args.step_hz), "--repeats", "1",
             "--frames", "0", *(["--per-sensor"] if args.per_sensor else [])]
    runs: dict[str, list[dict]] = {"base": [], "this": []}
    try:
        with base_tree(args.base) as (tree, commit):
            for _ in range(args.repeats):
                runs["base"].append(run_in(tree, Path(__file__), child))
                runs["this"].append(run_in(ROOT, Path(__file__), child))
    except BaseTreeError as err:
        print(f"--base {args.base}: {err}", file=sys.stderr)
        return None
    res: dict[str, float | str] = {"step_hz": args.step_hz, "sim_seconds": args.seconds,
                                   "base": commit}
    for key in KEYS:
        res[key] = max(r[key] for r in runs["this"])
        res[f"{key}_base"] = max(r[key] for r in runs["base"])
    for key in STEP_KEYS if args.per_sensor else ():
        res[key] = min(r[key] for r in runs["this"])
        res[f"{key}_base"] = min(r[key] for r in runs["base"])
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the figures to this JSON file")
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3, help="runs per figure (best is kept)")
    ap.add_argument("--step-hz", type=float, default=100.0, help="lockstep rate")
    ap.add_argument("--frames", type=int, default=20, help="rendered camera frames (0: none)")
    ap.add_argument("--base", metavar="REV", help="compare with this commit (e.g. "
                    "1f0220d, the code before issue 27's work)")
    ap.add_argument("--per-sensor", action="store_true",
                    help="also the CPU µs per step with one sensor on")
    args = ap.parse_args()
    if args.seconds <= 0 or args.repeats < 1 or args.step_hz <= 0 or args.frames < 0:
        print("--seconds and --step-hz must be > 0, --repeats >= 1, --frames >= 0",
              file=sys.stderr)
        return 2
    if args.base:
        ab = compare_with_base(args)
        if ab is None:
            return 2
        print(f"{'figure':<24} {'base ' + str(ab['base'])[:8]:>14} {'this tree':>10} {'ratio':>6}")
        for key in KEYS + (STEP_KEYS if args.per_sensor else ()):
            a, b = ab[f"{key}_base"], ab[key]
            print(f"{key:<24} {a:>14.1f} {b:>10.1f} {b / a:>6.2f}")
        print(f"target vehicle_rtf >= 100x: {'met' if ab['vehicle_rtf'] >= 100 else 'NOT met'}")
        if args.json:
            Path(args.json).write_text(json.dumps(ab, indent=2))
        return 0
    res: dict[str, float | str] = {"step_hz": args.step_hz, "sim_seconds": args.seconds}

    def best(key: str, fn) -> dict:
        """``fn``'s runs: the best of each real-time factor into ``res``; the last run back."""
        runs = [fn() for _ in range(args.repeats)]
        res[key] = max(r["rtf"] for r in runs)
        res[f"{key}_cpu"] = max(r["rtf_cpu"] for r in runs)
        return runs[-1]

    best("sensors_alone_rtf", lambda: bench_sensors_alone(args.seconds, args.step_hz))
    try:
        best("vehicle_only_rtf", lambda: bench_vehicle(args.seconds, args.step_hz, False))
        full = best("vehicle_rtf", lambda: bench_vehicle(args.seconds, args.step_hz, True))
        res.update({k: v for k, v in full.items() if k.startswith("msgs_") or k == "track"})
        res["final_speed_mps"] = full["final_speed_mps"]
    except ImportError as err:
        res["vehicle_error"] = f"fsactors.sim.vehicle missing: {err}"
    if args.per_sensor:
        runs = [bench_per_sensor(args.seconds, args.step_hz) for _ in range(args.repeats)]
        res.update({key: min(r[key] for r in runs) for key in STEP_KEYS})
    if args.frames:
        res.update(bench_camera(args.frames))
    width = max(map(len, res))
    for k, v in res.items():
        print(f"{k:<{width}}  {v:.1f}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    if "vehicle_rtf" in res:
        print(f"{'target vehicle_rtf >= 100x':<{width}}  "
              f"{'met' if res['vehicle_rtf'] >= 100 else 'NOT met'}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
