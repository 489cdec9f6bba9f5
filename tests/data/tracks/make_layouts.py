"""Writes the regression layouts of this folder in the shapes other simulators ship them (run
from the repository root: ``.venv/bin/python tests/data/tracks/make_layouts.py``):

* ``fssim_circuit.yaml``: FSSIM, a generated autocross circuit as FSSIM's own tracks list it:
  front wing at the origin heading +x, each boundary in driving order and closed by repeating
  its first cone (the left one from the cone beside the car, as FSSIM's FSG track; the right
  one from the far side of the circuit), the timekeeping posts 1 m outside the lane, the four
  big orange cones beside the line.
* ``pacsim_acceleration.yaml``: PacSim, the acceleration lane (3.8 m wide, cones every 5 m,
  invisible helpers in the lanes, braking zone to 150 m closed by one cone), two timekeeping
  gates at 0 and 75 m, two big orange cones each side of each line, the start 1.98 m before
  the first gate.
* ``pacsim_skidpad.yaml``: PacSim, the skidpad (ring cones 0.15 m outside the 3 m lane, 16 per
  ring from the top, entry and exit lanes 3.3 m wide) with the start 16.68 m before the
  centre, the lanes holding cones of either colour (``left`` holds the left circle's outer
  yellow ring), the whole layout rotated by 0.6 rad and shifted by (35, -12) m.
* ``fssim_acceleration.yaml``, ``fssim_skidpad.yaml``: the same rule layouts as FSSIM lists
  them: the front wing 2 m behind the start line turned 5 deg off the lane, the braking zone to
  175 m with a repeated closing cone; the skidpad's colours the other way round (``cones_left``
  blue: the left circle's outer ring and the right circle's inner ring), the front wing 16.5 m
  before the centre.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from fsactors.messages import ConeColor
from fsactors.sim.tracks import generate, transform

HERE = Path(__file__).parent


def _cone(x: float, y: float, cls: str) -> dict:
    return {"position": [round(float(x), 6), round(float(y), 6), 0.0], "class": cls}


def fssim_circuit() -> dict:
    tr = generate(4, "autocross", length_m=(160.0, 200.0))
    sx, sy, syaw = tr.start_pose
    wing = np.array([sx, sy]) + (1.53 + 0.5) * np.array([math.cos(syaw), math.sin(syaw)])
    tr = transform(transform(tr, -wing[0], -wing[1], 0.0), 0.0, 0.0, -syaw)
    p1, p2 = tr.gates[0]
    out = (p1 - p2) / np.linalg.norm(p1 - p2)

    def lane(b: np.ndarray, roll: int) -> list:
        b = np.roll(b, -(roll % len(b)), axis=0)
        return [[round(float(x), 6), round(float(y), 6)] for x, y in np.vstack([b, b[:1]])]

    return {
        "cones_left": lane(tr.left, int(np.argmin(np.linalg.norm(tr.left - [-2.03, 0.0], axis=1)))),
        "cones_right": lane(tr.right, len(tr.right) // 2),
        "cones_orange": [],
        "cones_orange_big": [[round(float(x), 6), round(float(y), 6)]
                             for x, y in tr.cones_of(ConeColor.LARGE_ORANGE)],
        "starting_pose_front_wing": [0.0, 0.0, 0.0],
        "tk_device": [[round(float(v), 6) for v in p1 + out], [round(float(v), 6) for v in p2 - out]],
    }


def pacsim_acceleration() -> dict:
    def lane(y: float, col: str) -> list:
        return ([_cone(-5, y, "invisible"), _cone(0, y, "invisible")]
                + [_cone(x, y, col) for x in range(5, 75, 5)] + [_cone(75, y, "invisible")]
                + [_cone(x, y, "small-orange") for x in range(80, 155, 5)])

    big = [_cone(x, y, "big-orange") for x in (-0.3, 0.3, 74.7, 75.3) for y in (1.9, -1.9)]
    return {"track": {
        "version": 1.0, "lanesFirstWithLastConnected": False,
        "start": {"position": [-1.98, 0.0, 0.0], "orientation": [0.0, 0.0, 0.0]},
        "left": lane(1.9, "blue"), "right": lane(-1.9, "yellow"),
        "time_keeping": [_cone(x, y, "timekeeping") for x in (0, 75) for y in (4.0, -4.0)],
        "unknown": big + [_cone(150, 0, "small-orange")],
    }}


def pacsim_skidpad(yaw: float = 0.6, shift: tuple[float, float] = (35.0, -12.0)) -> dict:
    c, s = math.cos(yaw), math.sin(yaw)

    def cone(x: float, y: float, cls: str) -> dict:
        return _cone(c * x - s * y + shift[0], s * x + c * y + shift[1], cls)

    def ring(cy: float, r: float, a0: float) -> np.ndarray:
        a = a0 + 2 * math.pi * np.arange(16) / 16
        return np.c_[r * np.cos(a), cy + r * np.sin(a)]

    inner_r, outer_r, half = 7.475, 10.775, 1.65
    left_outer = [q for q in ring(9.125, outer_r, -math.pi / 2) if q[1] > half - 1e-6]
    right_outer = [q for q in ring(-9.125, outer_r, math.pi / 2) if q[1] < -half + 1e-6]
    entry, exit_ = (-15.0, -11.25), (11.0, 16.0, 21.0)

    def lane(y: float, ring_cones, col: str) -> list:
        return ([cone(-20.0, y, "invisible")] + [cone(x, y, "small-orange") for x in entry]
                + [cone(x, yy, col) for x, yy in ring_cones]
                + [cone(x, y, "small-orange") for x in exit_])

    unknown = ([cone(21.0, 0.0, "small-orange")]
               + [cone(x, y, "big-orange") for x in (-1.3, 1.3) for y in (2.0, -2.0)]
               + [cone(x, y, "yellow") for x, y in ring(-9.125, inner_r, math.pi / 2)]
               + [cone(x, y, "blue") for x, y in ring(9.125, inner_r, -math.pi / 2)])
    start = cone(-16.68, 0.0, "")["position"]
    return {"track": {
        "version": 1.0, "lanesFirstWithLastConnected": False,
        "start": {"position": start, "orientation": [0.0, 0.0, yaw]},
        "left": lane(half, left_outer, "yellow"), "right": lane(-half, right_outer, "blue"),
        "time_keeping": [cone(0.0, 2.5, "timekeeping"), cone(0.0, -2.5, "timekeeping")],
        "unknown": unknown,
    }}


def _xy(points) -> list:
    return [[round(float(x), 6), round(float(y), 6)] for x, y in points]


def fssim_acceleration() -> dict:
    xs = range(5, 75, 5)
    return {
        "cones_left": _xy((x, 1.9) for x in xs), "cones_right": _xy((x, -1.9) for x in xs),
        "cones_orange": _xy([(x, s) for x in range(80, 180, 5) for s in (1.9, -1.9)]
                            + [(175, 0.0), (175, 1.9)]),
        "cones_orange_big": _xy((x, s) for x in (-0.3, 0.3, 74.7, 75.3) for s in (1.9, -1.9)),
        "starting_pose_front_wing": [-2.0, 0.0, 0.087],
        "tk_device": _xy([(0, 2.4), (0, -2.4), (75, 2.4), (75, -2.4)]),
    }


def fssim_skidpad() -> dict:
    def ring(cy: float, r: float, a0: float) -> np.ndarray:
        a = a0 + 2 * math.pi * np.arange(16) / 16
        return np.c_[r * np.cos(a), cy + r * np.sin(a)]

    left_outer = [q for q in ring(9.125, 10.775, -math.pi / 2) if q[1] > 1.5]
    right_outer = [q for q in ring(-9.125, 10.775, math.pi / 2) if q[1] < -1.5]
    return {
        "cones_left": _xy(left_outer + list(ring(-9.125, 7.475, math.pi / 2))),
        "cones_right": _xy(list(ring(9.125, 7.475, -math.pi / 2)) + right_outer),
        "cones_orange": _xy([(x, s) for x in (-11.25, -15.0, 11.0, 16.0, 21.0) for s in (1.65, -1.65)]
                            + [(21.0, 0.0), (21.0, 1.65)]),
        "cones_orange_big": _xy([(-1.3, 2.0), (-1.3, -2.0), (1.3, 2.0), (1.3, -2.0)]),
        "starting_pose_front_wing": [-16.5, 0.0, 0.0],
        "tk_device": _xy([(0.0, 2.5), (0.0, -2.5)]),
    }


def main() -> None:
    for name, doc in (("fssim_circuit.yaml", fssim_circuit()),
                      ("fssim_acceleration.yaml", fssim_acceleration()),
                      ("fssim_skidpad.yaml", fssim_skidpad()),
                      ("pacsim_acceleration.yaml", pacsim_acceleration()),
                      ("pacsim_skidpad.yaml", pacsim_skidpad())):
        head = "# written by make_layouts.py (see its docstring)\n"
        (HERE / name).write_text(head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))


if __name__ == "__main__":
    main()
