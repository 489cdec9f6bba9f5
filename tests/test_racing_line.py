"""Racing line: inside the cones on circles, generated circuits, one-sided and hairpin tracks."""

import numpy as np
import pytest

from fsactors.planning.geometry import crossings, resample, segments
from fsactors.planning.racing_line import local_racing_line, local_window, racing_line


def _offset(centre, width=3.0, spacing=4.0, closed=True):
    if closed:
        t = np.roll(centre, -1, 0) - np.roll(centre, 1, 0)
    else:
        t = np.gradient(centre, axis=0)
    t /= np.hypot(*t.T)[:, None]
    n = np.column_stack([-t[:, 1], t[:, 0]])
    return (resample(centre + 0.5 * width * n, spacing, closed),
            resample(centre - 0.5 * width * n, spacing, closed))


def _circuit(seed):
    rng = np.random.default_rng(seed)
    th = np.linspace(0, 2 * np.pi, 1500, endpoint=False)
    r = 30 * (1 + sum(rng.uniform(0, 0.1) * np.cos(k * th + rng.uniform(0, 6)) for k in (2, 3)))
    return resample(np.column_stack([r * np.cos(th), r * np.sin(th)]), 0.25, closed=True)


def _dist_to(points, line):
    return np.array([np.hypot(*(line - p).T).min() for p in points])


def _crosses(path, cones, closed):
    a, b = segments(path, closed)
    c, d = segments(cones, closed)
    return crossings(a, b, c, d).any()


def test_circle_line_is_the_centre_circle():
    th = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    left = np.column_stack([18.5 * np.cos(th), 18.5 * np.sin(th)])
    right = np.column_stack([21.5 * np.cos(th), 21.5 * np.sin(th)])
    line = racing_line(left, right, closed=True)
    r = np.hypot(*line.xy.T)
    assert np.abs(r - 20.0).max() < 0.03
    assert np.abs(line.curvature - 0.05).max() < 0.005  # CCW: + curvature
    assert abs(line.length - 2 * np.pi * 20) < 0.5
    assert np.allclose(np.diff(line.s), 0.5, atol=0.02)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_generated_circuits_inside(seed):
    centre = _circuit(seed)
    left, right = _offset(centre)
    line = racing_line(left, right, closed=True)
    assert line.closed and len(line.xy) > 300
    assert _dist_to(line.xy[::4], centre).max() < 0.3
    assert not _crosses(line.xy, left, True) and not _crosses(line.xy, right, True)


def test_one_sided_stretch_offsets_by_half_width():
    centre = _circuit(4)
    left, right = _offset(centre)
    keep = ~((right[:, 0] > 0) & (right[:, 1] > 0))  # drop the right cones of one quadrant
    line = racing_line(left, right[keep], closed=True)
    assert line.n_offset > 10
    assert _dist_to(line.xy[::2], centre).max() < 0.5
    assert not _crosses(line.xy, left, True)


def test_hairpin_does_not_pair_across():
    # Up the x=0 leg, a tight 180° left turn (centre radius 3 m), back down x=-6.
    up = np.column_stack([np.zeros(60), np.linspace(-30, 0, 60)])
    a = np.linspace(0, np.pi, 40)
    turn = np.column_stack([-3 + 3 * np.cos(a), 3 * np.sin(a)])
    down = np.column_stack([np.full(60, -6.0), np.linspace(0, -30, 60)])
    centre = resample(np.vstack([up, turn[1:], down[1:]]), 0.25)
    left, right = _offset(centre, width=3.0, spacing=3.0, closed=False)
    line = racing_line(left, right, closed=False)
    assert line.length > 60
    assert _dist_to(line.xy, centre).max() < 0.6
    assert not _crosses(line.xy, left, False) and not _crosses(line.xy, right, False)
    # Local line from the entry of the hairpin, with the down leg's right cones missing.
    r_missing = right[right[:, 0] > -4.0]
    loc = local_racing_line(left, r_missing, (0.0, -8.0, np.pi / 2), horizon=20.0)
    assert np.allclose(loc.xy[0], [0.0, -8.0])
    assert _dist_to(loc.xy, centre).max() < 0.8
    assert not _crosses(loc.xy, left, False)


def test_start_with_few_cones():
    left = np.array([[0.0, 1.5], [4.0, 1.5]])
    right = np.array([[0.0, -1.5], [4.0, -1.5], [8.0, -1.5]])
    loc = local_racing_line(left, right, (-1.0, 0.2, 0.0), horizon=15.0)
    assert np.allclose(loc.xy[0], [-1.0, 0.2])
    assert loc.xy[-1, 0] > 4.0
    assert np.abs(loc.xy[2:, 1]).max() < 0.3  # on the centre line after the join
    only_one = racing_line(left[:1], right[:1], closed=False)
    assert np.allclose(only_one.xy, [[0.0, 0.0]])
    assert len(racing_line(np.zeros((0, 2)), np.zeros((0, 2)), closed=False).xy) == 0


def test_join_from_an_offset_car_is_not_a_bend():
    """A car 0.3 m off the midline of a straight: the line starts at the car and joins the
    midline, but carries the midline's curvature there (the controller converges at its own
    lookahead), not the kink of the join, so no speed limit comes from it."""
    xs = np.arange(-4.0, 30.0, 4.0)
    left, right = (np.column_stack([xs, np.full(len(xs), y)]) for y in (1.5, -1.5))
    loc = local_racing_line(left, right, (0.0, 0.3, 0.0), horizon=20.0)
    assert np.allclose(loc.xy[0], [0.0, 0.3])
    assert np.abs(loc.xy[loc.s > 3.0, 1]).max() < 0.05
    assert np.abs(loc.curvature).max() < 0.01
    from fsactors.planning.geometry import curvature

    assert np.abs(curvature(loc.xy)).max() > 0.1  # the geometric kink it replaces


def test_smoothing_takes_out_cone_noise_and_stays_inside():
    """Cones 0.2 m (1 sigma) off a straight: the smoothed line's curvature stays near 0 (an
    interpolating one bends at every cone) and the line stays between the cones."""
    rng = np.random.default_rng(4)
    xs = np.arange(0.0, 40.0, 4.0)
    left, right = (np.column_stack([xs, np.full(len(xs), y)]) + rng.normal(0, 0.2, (len(xs), 2))
                   for y in (1.5, -1.5))
    from fsactors.planning.racing_line import LineParams

    rough = racing_line(left, right, closed=False, params=LineParams(smoothing=0.005))
    smooth = racing_line(left, right, closed=False, params=LineParams(smoothing=0.1))
    inner = slice(4, -4)
    assert np.abs(smooth.curvature[inner]).max() < 0.5 * np.abs(rough.curvature[inner]).max()
    assert not _crosses(smooth.xy, left, False) and not _crosses(smooth.xy, right, False)


def test_bad_input_is_rejected():
    good = np.array([[0.0, 1.5], [4.0, 1.5], [8.0, 1.5]])
    with pytest.raises(ValueError, match="NaN"):
        racing_line(np.array([[0.0, np.nan], [1.0, 1.0]]), good, closed=False)
    with pytest.raises(ValueError, match="shape"):
        racing_line(np.zeros((3, 3)), good, closed=False)


def test_local_window_keeps_every_cone_when_the_nearest_is_the_first():
    """At the start of a discovery lap the car's nearest cone of a side may be that side's first
    (the orange one at the timing line) with one more mapped: both belong in the window. The
    window once dropped the last cone of a side with no cone behind the nearest, so two cones
    became one, no line came out and the car drove its start straight into the gate's cones."""
    pose = (-15.55, -21.9, -1.17)  # 3 m before a gate in a left bend (a vision run's start)
    left = np.array([[-12.47, -22.86], [-12.11, -23.11], [-9.77, -24.58]])
    right = np.array([[-14.9, -25.35], [-11.76, -27.54]])
    assert len(local_window(right, pose, 20.0)) == 2
    assert len(local_window(left, pose, 20.0)) == 3
    ring = np.array([[float(k), 0.0] for k in range(6)])  # closed: one cone behind, then ahead
    np.testing.assert_array_equal(local_window(ring, (0.1, 0.0, 0.0), 20.0, wrap=True),
                                  ring[[5, 0, 1, 2, 3, 4]])
    line = local_racing_line(left, right, pose, 20.0)
    assert len(line.xy) > 5
    for wall in (left, right):  # between the boundaries
        assert not crossings(*segments(line.xy, False), *segments(wall, False)).any()
    u = np.array([np.cos(pose[2]), np.sin(pose[2])])
    normal = np.array([-u[1], u[0]])  # to the car's left
    assert (line.xy[-1] - pose[:2]) @ normal > 1.0  # it bends left, through the gate


def _lap_s(line) -> float:
    from fsactors.planning.speed_profile import lap_time, speed_profile

    prof = speed_profile(line.xy, closed=True, kappa=line.curvature)
    return lap_time(prof.s, prof.speed, True, line.length)


@pytest.mark.parametrize("seed", [4, 7, 11])
def test_global_line_moves_by_as_little_as_its_map(seed):
    """Issue 24: the global line is driven for nine laps from one map, and a trackdrive went
    from no cone to five when the car's steering limit moved by 3e-6 (the car saw the cones a
    little differently). FITPACK's smoothing spline picked one knot more or less from maps a
    millimetre apart, and the line's lap time jumped by 0.1-0.6 s on these circuits. Now a 1 mm
    move of every cone of a mapped-like circuit (cones 0.1 m off, 1 sigma) moves the line by
    millimetres, its lap time by milliseconds, and the line stays inside the cones."""
    from fsactors.sim.tracks import generate

    track = generate(seed, "trackdrive")
    rng = np.random.default_rng(seed)
    left, right = (side + rng.normal(0.0, 0.1, side.shape) for side in (track.left, track.right))
    base = racing_line(left, right, closed=True)
    lap = _lap_s(base)
    for _ in range(4):
        moved = racing_line(left + rng.normal(0.0, 1e-3, left.shape),
                            right + rng.normal(0.0, 1e-3, right.shape), closed=True)
        assert _dist_to(moved.xy, base.xy).max() < 0.008
        assert abs(_lap_s(moved) - lap) < 0.02, (_lap_s(moved), lap)
        assert not _crosses(moved.xy, left, True) and not _crosses(moved.xy, right, True)


def test_global_line_keeps_the_local_width_where_one_side_is_missing():
    """A circuit 2.75-4.25 m wide whose right cones are missing where it is widest: the
    one-sided points there keep the width of the pairs around them, within 0.15 m of the
    centre (the median width put them 0.5 m off, a step at each end of the gap)."""
    centre = _circuit(5)
    width = 3.5 + 0.75 * np.cos(2 * np.pi * np.arange(len(centre)) / len(centre))
    t = np.roll(centre, -1, 0) - np.roll(centre, 1, 0)
    t /= np.hypot(*t.T)[:, None]
    n = np.column_stack([-t[:, 1], t[:, 0]])
    left = resample(centre + 0.5 * width[:, None] * n, 4.0, True)
    right = resample(centre - 0.5 * width[:, None] * n, 4.0, True)
    at = np.arange(len(right)) / len(right)
    line = racing_line(left, right[(at > 0.1) & (at < 0.9)], closed=True)
    assert line.n_offset > 50
    assert _dist_to(line.xy, centre).max() < 0.15


def test_global_line_smoother_never_leaves_its_midpoints_by_more_than_max_deviation():
    """A smoother strong enough to cut a loop's 7 m radius lobes by 1.7 m is pulled back there
    by its weights: no point ends farther than ``max_deviation`` (0.25 m) from the midpoints."""
    from fsactors.planning.racing_line import LineParams, _smooth_loop

    th = np.linspace(0, 2 * np.pi, 800, endpoint=False)
    r = 10.0 + 3.0 * np.cos(3 * th)
    mid = resample(np.column_stack([r * np.cos(th), r * np.sin(th)]), 0.25, closed=True)
    params = LineParams(loop_wavelength=30.0)
    assert _dist_to(_smooth_loop(mid, params, rounds=0), mid).max() > 1.0  # unweighted
    assert _dist_to(_smooth_loop(mid, params), mid).max() <= params.max_deviation
