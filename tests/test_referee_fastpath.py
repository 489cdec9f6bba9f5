"""The referee's pure-Python per-update path against the numpy/KD-tree formulation it replaced
(tests/helpers/referee_reference.py, kept verbatim): on random drives over every track kind, fast
and slow, weaving through cones and off the track, standing still, at the physics rate and at
coarse steps, the two must agree bit for bit after every update."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from fsactors.sim import tracks as T
from fsactors.sim.referee import Referee
from fsactors.sim.tracks import acceleration, generate, skidpad, transform
from fsactors.vehicle import VehicleParams

sys.path.insert(0, str(Path(__file__).parent / "helpers"))
from referee_reference import ReferenceReferee  # noqa: E402

P = VehicleParams()


def _state(r) -> tuple:
    return (r.t, r.t0, r.distance_m, tuple(r._crossings), tuple(map(repr, r.laps)), r.off_course,
            r._off, r._off_since, r.dnf_reason, r.stopped, r.stopped_in_zone, r._finish_time,
            r._side_sum, r._side_n, r._hit.tobytes(), r.finished, tuple(r.penalties))


def _drive(track, seed: int, *, dt: float, v_max: float, weave_m: float, t_max: float,
           mission: str | None = None, stops: bool = True):
    """Random drive along the centre line: speed up to ``v_max``, weaving ``weave_m`` m either
    side, with standstills; yields (t, x, y, yaw, v) of base_link."""
    rng = np.random.default_rng(seed)
    line = T.resample(track.centerline, 0.25, track.closed)
    if track.closed:
        line = np.vstack([line, line, line])
    s_line = T.arc_length(line)
    tan = np.gradient(line, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    s, t, v = 0.0, 0.0, 0.0
    f1, f2 = rng.uniform(0.05, 0.6, 2)
    ph = rng.uniform(0, 2 * np.pi, 2)
    hold = 0.0
    while t < t_max and s < s_line[-1] - 1.0:
        t += dt
        if hold > 0:
            hold -= dt
            v = 0.0
        else:
            v = min(v_max, v + rng.uniform(-2.0, 6.0) * dt * 5)
            v = max(v, 0.0)
            if stops and rng.random() < 0.002:
                hold = rng.uniform(0.05, 0.5)
        s += v * dt
        k = min(int(np.searchsorted(s_line, s)), len(line) - 1)
        off = weave_m * (0.6 * math.sin(f1 * s + ph[0]) + 0.4 * math.sin(f2 * 3.1 * s + ph[1]))
        n = np.array([-tan[k, 1], tan[k, 0]])
        c = line[k] + off * n
        yaw = math.atan2(tan[k, 1], tan[k, 0]) + rng.normal(0, 0.05)
        x, y = c - 0.5 * P.wheelbase * np.array([math.cos(yaw), math.sin(yaw)])
        yield t, float(x), float(y), yaw, v


TRACKS = {
    "skidpad": (lambda: skidpad(), None),
    "skidpad_moved": (lambda: transform(skidpad(), 40.0, -12.0, 0.8), None),
    "acceleration": (lambda: acceleration(), None),
    "circuit": (lambda: generate(7), "trackdrive"),
    "circuit_moved": (lambda: transform(generate(3), -300.0, 120.0, -2.0), "autocross"),
}


@pytest.mark.parametrize("name", sorted(TRACKS))
@pytest.mark.parametrize("dt,v_max,weave", [(0.0025, 8.0, 0.8), (0.0025, 30.0, 3.0), (0.05, 20.0, 1.6)])
def test_fast_referee_matches_reference_bit_for_bit(name, dt, v_max, weave):
    make, mission = TRACKS[name]
    track = make()
    for seed in range(2):
        fast, ref = Referee(track, mission), ReferenceReferee(track, mission)
        n = 0
        for t, x, y, yaw, v in _drive(track, seed, dt=dt, v_max=v_max, weave_m=weave, t_max=20.0):
            fast.update(t, x, y, yaw, v)
            ref.update(t, x, y, yaw, v)
            assert _state(fast) == _state(ref), (name, seed, t)
            n += 1
        assert n > 100
        assert fast.summary() == ref.summary()
        assert fast.status() == ref.status()


def test_fast_referee_exercises_hits_crossings_and_excursions():
    """The random drives above are not vacuous: they hit cones, cross gates, leave the track
    (every wheel out), and each penalty is listed once with its time and place."""
    hits = crossings = off = 0
    for name in ("acceleration", "circuit"):
        make, mission = TRACKS[name]
        track = make()
        r = Referee(track, mission)
        for t, x, y, yaw, v in _drive(track, 1, dt=0.0025, v_max=30.0, weave_m=3.0, t_max=20.0):
            r.update(t, x, y, yaw, v)
        hits, crossings, off = hits + r.cones_hit, crossings + len(r._crossings), off + r.off_course
        kinds = [k for k, *_ in r.penalties]
        assert kinds.count("cone") == r.cones_hit and kinds.count("off_course") == r.off_course
        assert {(x, y) for k, _, x, y in r.penalties if k == "cone"} == set(r.status().hit_xy)
    assert hits > 0 and crossings > 0 and off > 0


def test_fast_car_at_physics_rate_hits_every_cone_and_gate():
    """30 m/s along the acceleration straight 1.4 m left of the centre line, judged at 400 Hz (the
    simulator's substeps, 7.5 cm apart): every blue cone the body sweeps is hit, both gates are
    crossed once, exactly as the reference referee sees it."""
    tr = acceleration()
    fast, ref = Referee(tr), ReferenceReferee(tr)
    dt, v = 1.0 / 400.0, 30.0
    x, y = tr.start_pose[0], 1.4
    t = 0.0
    while x < 120.0:
        for r in (fast, ref):
            r.update(t, x, y, 0.0, v)
        assert _state(fast) == _state(ref)
        t += dt
        x += v * dt
    blue = np.flatnonzero((tr.cones_color == 0) & (tr.cones_xy[:, 0] > 3.0)
                          & (tr.cones_xy[:, 0] < 121.0) & (tr.cones_xy[:, 1] > 0))
    assert len(blue) > 10
    assert set(blue.tolist()) <= set(fast.summary()["cones_hit_idx"])
    assert len(fast._crossings) == 2 and len(fast.laps) == 1
    # gate crossings are interpolated between updates: the run time is the 75 m at 30 m/s
    assert fast.laps[0]["time_s"] == pytest.approx(75.0 / v, abs=1e-9)
    # one 400 Hz update touching a cone is enough: a car grazing a single cone once
    tr2 = acceleration()
    cone = tr2.cones_xy[5]
    f2, r2 = Referee(tr2), ReferenceReferee(tr2)
    for k, yy in enumerate((cone[1] - 3.0, cone[1] - 0.8, cone[1] - 3.0)):
        for r in (f2, r2):
            r.update(0.0025 * k, cone[0] - 0.5 * P.wheelbase, yy, 0.0, 30.0)
    assert 5 in f2.summary()["cones_hit_idx"]
    assert f2.summary()["cones_hit_idx"] == r2.summary()["cones_hit_idx"]


def test_nearest_line_point_matches_the_kd_tree_everywhere():
    """The grid prefilter of the off-course check returns the KD tree's nearest line point, on and
    far off the track, including points exactly between two line points."""
    rng = np.random.default_rng(3)
    for track in (skidpad(), generate(7), acceleration()):
        r = Referee(track)
        lo, hi = r._line.min(axis=0) - 20.0, r._line.max(axis=0) + 20.0
        pts = np.vstack([rng.uniform(lo, hi, (3000, 2)),
                         r._line[:-1] + rng.normal(0, 0.3, (len(r._line) - 1, 2)),
                         (r._line[:-1] + r._line[1:]) / 2])  # equidistant from two points
        for px, py in pts.tolist():
            d, i = r._line_tree.query((px, py))
            d2, i2 = r._nearest_line(px, py)
            assert i2 == i and (d2 == d or abs(d2 - d) <= 1e-12 * max(d, 1.0))
