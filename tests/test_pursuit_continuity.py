"""Pure pursuit on a replaced path: the car keeps its place along the mission (issue 29: the
skidpad's layout placed again while the car drives, near the centre, where the entry, both
circles and the exit meet with one heading)."""

import math

import numpy as np
import pytest

from fsactors.control.pure_pursuit import PurePursuit
from fsactors.planning.missions import skidpad_path

R = 9.125  # the FS skidpad's centre-line radius


def _section(path, s: float) -> str:
    return [name for name, start in path.sections if start <= s][-1]


def _pose(path, s: float, lateral: float) -> tuple[float, float, float]:
    """A car at arc length ``s`` of ``path``, ``lateral`` m to its left, along its tangent."""
    sp = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path.xy, axis=0).T))])
    x, y = (np.interp(s, sp, path.xy[:, k]) for k in (0, 1))
    x1, y1 = (np.interp(s + 0.1, sp, path.xy[:, k]) for k in (0, 1))
    yaw = math.atan2(y1 - y, x1 - x)
    return x - lateral * math.sin(yaw), y + lateral * math.cos(yaw), yaw


@pytest.mark.parametrize("lateral", [-1.0, -0.4, 0.4, 1.0])
def test_a_new_skidpad_layout_near_the_centre_keeps_the_section(lateral):
    old = skidpad_path((0.0, -R), (0.0, R), (1.0, 0.0))
    new = skidpad_path((0.2, -R - 0.3), (0.2, R - 0.3), (1.0, 0.0))  # realigned: 0.36 m off
    s_c = dict(old.sections)["right_1"]
    lap = dict(old.sections)["right_2"] - s_c
    speed = np.full(len(old.xy), 8.0)
    checked = 0
    for k in range(5):  # each pass through the centre: into right 1, right 2, left 1, left 2, exit
        for ds in (-3.0, -1.5, -0.5, 0.5, 1.5):
            s_old = s_c + k * lap + ds
            pp = PurePursuit()
            pp.set_path(old.xy, False)
            for s in np.arange(0.0, s_old, 1.0):  # drive there: the progress follows the car
                pp.compute(*_pose(old, s, lateral), 8.0, speed)
            pose = _pose(old, s_old, lateral)
            assert _section(old, pp.compute(*pose, 8.0, speed).s) == _section(old, s_old)
            if k == 2:  # a path in between that the car never drove on
                pp.set_path(old.xy + 0.1, False)
            pp.set_path(new.xy, False)
            s_new = pp.compute(*pose, 8.0, np.full(len(new.xy), 8.0)).s
            assert _section(new, s_new) == _section(old, s_old), (k, ds, s_old, s_new)
            assert abs(s_new - s_old) < 1.0, (k, ds, s_old, s_new)
            checked += 1
    assert checked == 25


def test_a_new_path_that_does_not_continue_the_last_starts_nearest_the_car():
    """A path none of whose stretches lies on the last one's around the car (another mission
    phase) is searched whole, as the first path is: its point nearest the car, not the stretch
    most like the last one's (here 2.5 m to its side)."""
    pp = PurePursuit()
    line = np.column_stack([np.arange(0.0, 30.0, 0.5), np.zeros(60)])
    pp.set_path(line, False)
    for x in np.arange(0.0, 10.0, 1.0):
        pp.compute(x, 0.0, 0.0, 5.0, np.full(60, 5.0))
    up = np.column_stack([np.full(26, 9.5), np.arange(-10.0, 2.51, 0.5)])  # past the car
    along = np.column_stack([np.arange(10.0, 30.0, 0.5), np.full(40, 2.5)])  # beside the last
    other = np.vstack([up, along])
    pp.set_path(other, False)
    out = pp.compute(9.0, 0.0, 0.0, 5.0, np.full(len(other), 5.0))
    assert out.s == pytest.approx(10.0, abs=0.01)  # (9.5, 0): 10 m up the first leg
