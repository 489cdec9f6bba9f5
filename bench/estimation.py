"""Estimation and mapping benchmark: EKF accuracy per GNSS mode, map accuracy, ordering,
alignment, and latencies (the cone map's also in clutter). ``python bench/estimation.py
[--json PATH]`` (< 1 min)."""

from __future__ import annotations

import argparse
import copy
import json
import math
import time

import numpy as np
from scipy.spatial import cKDTree

from fsactors.estimation.ekf import BicycleEkf, EkfNoise, wrap_angle
from fsactors.estimation.synthetic import GNSS_SIGMA_M, bicycle_lap, sensor_events
from fsactors.mapping.alignment import align_layout
from fsactors.mapping.cone_map import ConeMapper
from fsactors.mapping.ordering import order_cones
from fsactors.mapping.perception_model import PerceptionErrorModel
from fsactors.mapping.synthetic import (acceleration_layout, cluttered_frame, hairpin_oval,
                                        observe_boundaries, ordering_score, random_circuit,
                                        skidpad_layout)


def rms(a) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def ekf_lap(mode: str, noise: EkfNoise, seed: int = 1):
    traj = bicycle_lap(duration_s=40.0)
    ekf = BicycleEkf(noise=noise)
    est, raw, hdg, lat = [], [], [], []
    for t, sensor, val in sensor_events(traj, GNSS_SIGMA_M[mode], seed=seed):
        t0 = time.perf_counter()
        if sensor == "imu":
            ekf.set_inputs(accel=val[1])
            ekf.update_yaw_rate(t, val[0])
        elif sensor == "wheels":
            ekf.update_wheels(t, *val)
        elif sensor == "heading":
            ekf.update_heading(t, *val)
        else:
            ekf.update_gnss(t, *val)
        lat.append(time.perf_counter() - t0)
        if sensor == "gnss" and t > 3.0:
            x, y, yaw, _ = traj.at(t)
            est.append(math.hypot(ekf.x[0] - x, ekf.x[1] - y))
            raw.append(math.hypot(val[0] - x, val[1] - y))
            hdg.append(math.degrees(wrap_angle(ekf.x[2] - yaw)))
    return rms(est), rms(raw), rms(hdg), float(np.median(lat) * 1e6)


def map_lap(seed: int):
    circ = random_circuit(seed)
    cones = np.vstack([circ.left, circ.right, circ.orange])
    col = np.r_[np.zeros(len(circ.left)), np.ones(len(circ.right)), [3, 3]].astype(np.int64)
    model, rng, mapper = PerceptionErrorModel(), np.random.default_rng(seed), ConeMapper()
    seen, lat = np.zeros(len(cones), int), []
    c = circ.centerline
    for i in range(len(c)):
        tang = c[(i + 1) % len(c)] - c[i - 1]
        pose = (c[i, 0], c[i, 1], math.atan2(tang[1], tang[0]))
        xy, cl, cov, idx = model.observe(cones, col, pose, rng)
        t0 = time.perf_counter()
        mapper.insert(xy, cl, pose, cov)
        lat.append((time.perf_counter() - t0, len(xy)))
        seen[idx] += 1
    snap = mapper.snapshot()
    d, _ = cKDTree(snap.xy).query(cones[seen >= 3])
    frame_us = float(np.median([t for t, _ in lat]) * 1e6)
    per_obs_us = float(sum(t for t, _ in lat) / max(1, sum(n for _, n in lat)) * 1e6)
    return rms(d), frame_us, per_obs_us


def map_clutter(repeats: int = 7, fresh_frames: int = 100) -> dict:
    """The cone map in clutter: a ~200-cone circuit mapped over one lap, then from one pose on it
    one frame of 300 detections (the cones in view, the rest false; median of ``repeats``, each
    into a copy of the map), one of 5000, the same 5000 three times, and ``fresh_frames``
    frames of 300 new false detections each (the slowest frame, the map's slots after them)."""
    circ = random_circuit(0, radius=64.0)
    cones = np.vstack([circ.left, circ.right, circ.orange])
    col = np.r_[np.zeros(len(circ.left)), np.ones(len(circ.right)), [3, 3]].astype(np.int64)
    model, rng, mapper = PerceptionErrorModel(), np.random.default_rng(0), ConeMapper()
    c = circ.centerline
    poses = []
    for i in range(0, len(c), 2):
        tang = c[(i + 1) % len(c)] - c[i - 1]
        poses.append((c[i, 0], c[i, 1], math.atan2(tang[1], tang[0])))
    for pose in poses:
        xy, cl, cov, _ = model.observe(cones, col, pose, rng)
        mapper.insert(xy, cl, pose, cov)
    pose = poses[len(poses) // 3]

    def once(frame, times=1):
        runs = []
        for _ in range(repeats):
            m = copy.deepcopy(mapper)
            t0 = time.perf_counter()
            for _ in range(times):
                m.insert(*frame, pose)
            runs.append(time.perf_counter() - t0)
        return float(np.median(runs) * 1e3)

    out = {"map_cones": mapper.count(),
           "map_insert_300_ms": once(cluttered_frame(cones, col, pose, 300, model, rng))}
    big = cluttered_frame(cones, col, pose, 5000, model, rng)
    out["map_insert_5000_ms"] = once(big)
    out["map_insert_5000_x3_ms"] = once(big, 3)
    m, worst = copy.deepcopy(mapper), 0.0
    for _ in range(fresh_frames):
        frame = cluttered_frame(cones, col, pose, 300, model, rng)
        t0 = time.perf_counter()
        m.insert(*frame, pose)
        worst = max(worst, time.perf_counter() - t0)
    out["map_clutter_worst_frame_ms"] = worst * 1e3
    out["map_clutter_slots"] = len(m)
    return out


def ordering_accuracy():
    good = total = 0
    for s in range(20):
        for circ in (random_circuit(s), hairpin_oval(30 + 2 * s, 5.0 + s % 3)):
            xy, col, tid = observe_boundaries(circ, s)
            g, t = ordering_score(order_cones(xy, col, circ.start_pose), tid)
            good, total = good + g, total + t
    return 100.0 * good / total


def ordering_time_ms(n_cones: int, repeats: int = 11) -> tuple[float, float]:
    """Ordering a clean ``n_cones`` circuit map (5 cm noise): p50 and p95 of ``repeats`` calls
    (ms), after one untimed call."""
    circ = random_circuit(1, radius=(n_cones / 2) * 4.0 / (2 * math.pi))
    xy, col, _ = observe_boundaries(circ, 1, drop=0.0, noise=0.05)
    order_cones(xy, col, circ.start_pose)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        order_cones(xy, col, circ.start_pose)
        ts.append(time.perf_counter() - t0)
    p50, p95 = np.percentile(ts, [50, 95]) * 1e3
    return float(p50), float(p95)


def alignment(method: str, seeds: int = 10):
    out = {}
    for name, make, reach, scored in (("skidpad", skidpad_layout, 14.0, None),
                                      ("acceleration", acceleration_layout, 40.0, 75.0)):
        lay = make()
        keep = np.ones(len(lay.xy), bool) if scored is None else lay.xy[:, 0] <= scored
        errs = []
        for seed in range(seeds):
            rng = np.random.default_rng(seed)
            x0, y0, yaw0 = lay.start_pose
            c, s = math.cos(-yaw0), math.sin(-yaw0)
            in_car = (lay.xy - (x0, y0)) @ np.array([[c, -s], [s, c]]).T
            a = rng.uniform(-np.pi, np.pi)
            R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            truth = in_car @ R.T + rng.normal(0, 0.3, 2)
            seen = (np.hypot(*in_car.T) < reach) & (in_car[:, 0] > -1.0)
            inward = np.column_stack([np.zeros(seen.sum()), -0.07 * np.sign(in_car[seen, 1])])
            obs = truth[seen] + inward @ R.T + rng.normal(0, 0.1, (seen.sum(), 2))
            al = align_layout(obs, lay.color[seen], lay.xy, lay.color, method=method, seed=seed)
            errs.append(rms(np.hypot(*(al.to_map(lay.xy[keep]) - truth[keep]).T)))
        out[name] = rms(errs)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", help="write the figures to this JSON file")
    args = ap.parse_args()
    res: dict = {"ekf_rmse_m": {}, "raw_rmse_m": {}, "heading_rmse_deg": {},
                 "ekf_rmse_paper_noise_m": {}}
    lat = []
    for mode in GNSS_SIGMA_M:
        e, r, h, us = ekf_lap(mode, EkfNoise.tuned())
        res["ekf_rmse_m"][mode], res["raw_rmse_m"][mode], res["heading_rmse_deg"][mode] = e, r, h
        res["ekf_rmse_paper_noise_m"][mode] = ekf_lap(mode, EkfNoise.paper())[0]
        lat.append(us)
    maps = [map_lap(s) for s in range(3)]
    res["map_rmse_m"] = rms([m[0] for m in maps])
    res["ordering_correct_pct"] = ordering_accuracy()
    res["alignment_rmse_m"] = alignment("kabsch")
    res["alignment_rmse_paper_m"] = alignment("paper")
    res["latency"] = {
        "ekf_predict_update_us": float(np.median(lat)),
        "map_insert_frame_us": float(np.median([m[1] for m in maps])),
        "map_insert_per_cone_us": float(np.median([m[2] for m in maps])),
        **map_clutter(),
        **dict(zip(("ordering_200_ms", "ordering_200_p95_ms"), ordering_time_ms(200))),
        "ordering_ms": {n: ordering_time_ms(n, 5)[0] for n in (100, 200, 400, 800)},
    }
    print(f"{'figure':<34}{'value':>12}")
    for k, v in res.items():
        for k2, v2 in (v.items() if isinstance(v, dict) else [("", v)]):
            for k3, v3 in (v2.items() if isinstance(v2, dict) else [("", v2)]):
                name = ".".join(str(p) for p in (k, k2, k3) if p != "")
                print(f"{name:<34}{v3:>12.4f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
