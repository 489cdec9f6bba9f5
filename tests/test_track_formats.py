"""Track file formats: EUFS/FSDS CSV, FSSIM YAML, PacSim YAML: parsing, round trips, errors."""

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from fsactors.messages import ConeColor
from fsactors.sim.track_formats import TrackFormatError, load_track, save_track
from fsactors.sim.tracks import (Track, acceleration, arc_length, gate_forward, generate, skidpad,
                                  tangents, transform)

DATA = Path(__file__).parent / "data" / "tracks"
CONFIGS = Path(__file__).parent.parent / "fsactors" / "configs" / "tracks"
OVAL_LAP = 2 * 20 + 2 * math.pi * 8  # centre line of the sample oval


def same_cones(a, b):
    ka = sorted(zip(a.cones_xy[:, 0].round(9), a.cones_xy[:, 1].round(9), a.cones_color))
    kb = sorted(zip(b.cones_xy[:, 0].round(9), b.cones_xy[:, 1].round(9), b.cones_color))
    return ka == kb


@pytest.mark.parametrize("name", ["oval_eufs.csv", "oval_fssim.yaml", "oval_pacsim.yaml"])
def test_sample_files_parse(name):
    tr = load_track(DATA / name)
    assert tr.closed and tr.kind == "custom"
    assert tr.start_pose == pytest.approx((-1.0, -8.0, 0.0))
    assert np.count_nonzero(tr.cones_color == ConeColor.BLUE) == 31
    assert np.count_nonzero(tr.cones_color == ConeColor.YELLOW) == 37
    # ordered boundaries: first cone just after the start gate (x = 5), consecutive cones close
    for side in (tr.left, tr.right):
        assert 5.0 < side[0][0] < 8.0 and abs(side[0][1] + 8.0) < 2.0 and side[1][0] > side[0][0]
        assert np.linalg.norm(np.diff(side, axis=0), axis=1).max() < 5.5  # the sample leaves ~5 m at the start
    # centre line through the middle of the oval, starting at the gate at x = 5
    assert arc_length(tr.centerline, closed=True)[-1] == pytest.approx(OVAL_LAP, rel=0.02)
    assert tr.centerline[0] == pytest.approx([5.0, -8.0], abs=0.3)
    assert len(tr.gates) == 1
    assert gate_forward(tr.gates[0]) == pytest.approx([1.0, 0.0], abs=1e-6)


def test_format_specifics():
    eufs = load_track(DATA / "oval_eufs.csv")
    assert eufs.meta["ignored_rows"] == 3 and eufs.meta["ignored_tags"] == {"midpoint": 3}
    assert eufs.gates[0][0] == pytest.approx([5.0, -6.25])  # from the big orange cones
    fssim = load_track(DATA / "oval_fssim.yaml")
    # front wing at x = 1.03: rear axle = wheelbase 1.53 + overhang 0.5 behind it
    assert fssim.start_pose[0] == pytest.approx(1.03 - 2.03)
    assert fssim.gates[0][0] == pytest.approx([5.0, -5.5])  # tk_device posts, left post first
    pac = load_track(DATA / "oval_pacsim.yaml")
    assert pac.meta["ignored_rows"] == 1  # the invisible helper is no cone ...
    assert [12.0, -6.25] in pac.left.tolist()  # ... but still shapes the boundary
    assert np.count_nonzero(pac.cones_color == ConeColor.ORANGE) == 2
    assert np.count_nonzero(pac.cones_color == ConeColor.UNKNOWN) == 1
    assert [5.0, -6.25] in pac.left.tolist()  # a big-orange cone in the left lane stays there


def test_pacsim_lane_and_class_kept_apart(tmp_path):
    # skidpad style: a yellow-class cone in the left lane keeps its lane and its colour
    text = (DATA / "oval_pacsim.yaml").read_text().replace(
        "- position: [8.57, -6.25, 0.0]\n    class: blue", "- position: [8.57, -6.25, 0.0]\n    class: yellow")
    p = tmp_path / "mixed.yaml"
    p.write_text(text)
    tr = load_track(p)
    i = int(np.argmin(np.linalg.norm(tr.cones_xy - [8.57, -6.25], axis=1)))
    assert tr.cones_color[i] == ConeColor.YELLOW
    assert [8.57, -6.25] in tr.left.tolist()


TRACKS = {
    "skidpad": skidpad,
    "acceleration": acceleration,
    "trackdrive": lambda: transform(generate(9), 30.0, -70.0, 2.5),
}


@pytest.mark.parametrize("fmt,ext", [("eufs", "csv"), ("fssim", "yaml"), ("pacsim", "yaml")])
@pytest.mark.parametrize("kind", list(TRACKS))
def test_round_trip(tmp_path, kind, fmt, ext):
    tr = TRACKS[kind]()
    back = load_track(save_track(tr, tmp_path / f"{kind}.{ext}", fmt))
    assert same_cones(tr, back)
    assert back.kind == tr.kind and back.closed == tr.closed
    assert back.start_pose == pytest.approx(tr.start_pose, abs=1e-9)
    assert len(back.gates) == len(tr.gates)
    for (a1, a2), (b1, b2) in zip(tr.gates, back.gates):
        assert np.allclose([a1, a2], [b1, b2], atol=0.05)
    assert np.allclose(back.left, tr.left) and np.allclose(back.right, tr.right)
    if tr.closed:  # centre line rebuilt from the boundaries: within 0.25 m of the generator's
        from fsactors.sim.tracks import point_polyline_distance
        assert point_polyline_distance(back.centerline, tr.centerline, closed=True).max() < 0.25
    else:  # rule layouts take the rule geometry
        assert np.allclose(back.centerline, tr.centerline) and np.allclose(back.stop_zone, tr.stop_zone)


def test_shipped_rule_layouts_match_generators():
    for name, make in (("skidpad", skidpad), ("acceleration", acceleration)):
        tr = load_track(CONFIGS / f"{name}.csv")
        assert tr.meta.get("rule_layout") and same_cones(tr, make())


def test_moved_skidpad_file_keeps_rule_geometry(tmp_path):
    moved = transform(skidpad(), -12.0, 40.0, -1.1)
    tr = load_track(save_track(moved, tmp_path / "my_skidpad.csv"))
    assert tr.kind == "skidpad" and tr.meta["rule_layout"]
    assert np.allclose(tr.centerline, moved.centerline) and np.allclose(tr.gates[0][0], moved.gates[0][0])


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


HEADER = "tag,x,y,direction,x_variance,y_variance,xy_covariance\n"


@pytest.mark.parametrize("body,where", [
    ("blue,1.0,2.0,0,0,0,0\nyellow,abc,2.0,0,0,0,0\n", "line 3"),
    ("blue,1.0,2.0,0,0,0,0\nblue,1.0,2.0\n", "line 3"),
    ("blue,1.0,nan,0,0,0,0\n", "line 2"),
    ("bl ue!,1.0,2.0,0,0,0,0\n", "line 2"),
])
def test_malformed_csv_names_the_line(tmp_path, body, where):
    p = write(tmp_path, "bad.csv", HEADER + body)
    with pytest.raises(TrackFormatError, match=f"bad.csv.*{where}"):
        load_track(p)


def test_malformed_csv_header_and_empty(tmp_path):
    with pytest.raises(TrackFormatError, match="line 1"):
        load_track(write(tmp_path, "h.csv", "name,x,y\nblue,1,2\n"))
    with pytest.raises(TrackFormatError, match="no cones"):
        load_track(write(tmp_path, "e.csv", HEADER + "car_start,0,0,0,0,0,0\n"))


@pytest.mark.parametrize("text,key", [
    ("cones_left: [[0, 1], [1, 1]]\n", "cones_right"),
    ("cones_left: [[0, 1], [1]]\ncones_right: [[0, -1], [1, -1]]\n", r"cones_left\[1\]"),
    ("cones_left: [[0, 1], [1, x]]\ncones_right: [[0, -1], [1, -1]]\n", r"cones_left\[1\]"),
    ("cones_left: 5\ncones_right: [[0, -1]]\n", "cones_left"),
    ("cones_left: [[0, 1]]\ncones_right: [[0, -1]]\ntk_device: [[0, 1]]\n", "tk_device"),
    ("cones_left: [[0, 1]]\ncones_right: [[0, -1]]\nstarting_pose_front_wing: [1, 2]\n",
     "starting_pose_front_wing"),
])
def test_malformed_fssim_names_the_key(tmp_path, text, key):
    with pytest.raises(TrackFormatError, match=f"f.yaml.*{key}"):
        load_track(write(tmp_path, "f.yaml", text))


@pytest.mark.parametrize("old,new,key", [
    ("class: yellow", "class: purple", r"track.right\[0\].class"),
    ("position: [2.86, -6.25, 0.0]", "position: [2.86]", r"track.left\[0\].position"),
    ("lanesFirstWithLastConnected: true", "lanesFirstWithLastConnected: 3", "lanesFirstWithLastConnected"),
    ("orientation: [0.0, 0.0, 0.0]", "orientation: [0.0]", "track.start.orientation"),
])
def test_malformed_pacsim_names_the_key(tmp_path, old, new, key):
    text = (DATA / "oval_pacsim.yaml").read_text().replace(old, new, 1)
    with pytest.raises(TrackFormatError, match=f"p.yaml.*{key}"):
        load_track(write(tmp_path, "p.yaml", text))


def test_bad_yaml_and_unknown_files(tmp_path):
    with pytest.raises(TrackFormatError, match="y.yaml: line 2"):
        load_track(write(tmp_path, "y.yaml", "cones_left: [[0, 1]\nfoo: ]\n"))
    with pytest.raises(TrackFormatError, match="neither"):
        load_track(write(tmp_path, "n.yaml", "cones: []\n"))
    with pytest.raises(TrackFormatError, match="extension"):
        load_track(shutil.copy(DATA / "oval_eufs.csv", tmp_path / "oval.txt"))
    with pytest.raises(TrackFormatError, match="no such file"):
        load_track(tmp_path / "missing.csv")
    with pytest.raises(ValueError, match="fmt"):
        save_track(skidpad(), tmp_path / "x.yaml")


# --- layouts as other simulators ship them (issue 24) --------------------------------------------

SHARED_TRACKS = Path(__file__).resolve().parents[2] / "shared" / "tracks"


def _circle_centre(xy: np.ndarray) -> np.ndarray:
    """Least-squares (Kasa) centre of points on one circle."""
    A = np.c_[2 * xy, np.ones(len(xy))]
    sol, *_ = np.linalg.lstsq(A, (xy**2).sum(axis=1), rcond=None)
    return sol[:2]


def _along_start(tr, xy) -> float:
    sx, sy, syaw = tr.start_pose
    return float((np.asarray(xy) - [sx, sy]) @ [math.cos(syaw), math.sin(syaw)])


def test_fssim_circuit_closed_by_a_repeated_cone_runs_forward():
    """FSSIM lists each boundary in driving order and closes it by repeating its first cone,
    here the cone beside the car: the duplicate made the nearest-neighbour chain run backwards
    (centre line and timing line reversed, so the referee timed no lap)."""
    tr = load_track(DATA / "fssim_circuit.yaml", "autocross")
    ref = generate(4, "autocross", length_m=(160.0, 200.0))  # as make_layouts.py
    assert tr.closed and tr.kind == "autocross"
    assert len(tr.cones_xy) == len(ref.cones_xy)  # the repeated cones are one cone each
    (p1, p2), = tr.gates
    heading = np.array([math.cos(tr.start_pose[2]), math.sin(tr.start_pose[2])])
    assert gate_forward((p1, p2)) @ heading > 0.95 and 5.0 < _along_start(tr, (p1 + p2) / 2) < 7.0
    assert (tr.centerline[1] - tr.centerline[0]) @ heading > 0
    lap = arc_length(ref.centerline, closed=True)[-1]
    assert arc_length(tr.centerline, closed=True)[-1] == pytest.approx(lap, rel=0.02)


@pytest.mark.parametrize("turn", [0.0, 2.3])
def test_pacsim_acceleration_is_the_rule_layout_with_its_own_gates(tmp_path, turn):
    """The acceleration lane as PacSim ships it: 3.8 m wide, the start 1.98 m before the first
    of two timekeeping gates, invisible helpers and a braking zone ending at 150 m. It is the
    rule layout (the cones off its lines by 0.15 m), timed on the file's gates, the centre line
    down the lane's middle from the car, the stop zone ending where the file's lane ends."""
    path = DATA / "pacsim_acceleration.yaml"
    if turn:
        path = save_track(transform(load_track(path), 10.0, -4.0, turn), tmp_path / "acc.yaml", "pacsim")
    tr = transform(load_track(path, "acceleration"), 0.0, 0.0, 0.0)
    if turn:  # back into the file's own frame to compare
        tr = transform(transform(tr, -10.0, 4.0, 0.0), 0.0, 0.0, -turn)
    assert tr.meta["rule_layout"] and tr.meta["rule_fit_median_m"] == pytest.approx(0.15, abs=0.01)
    assert [((a + b) / 2).round(6).tolist() for a, b in tr.gates] == [[0.0, 0.0], [75.0, 0.0]]
    assert all(gate_forward(g) == pytest.approx([1.0, 0.0], abs=1e-6) for g in tr.gates)
    assert np.abs(tr.centerline[:, 1]).max() < 1e-6
    assert tr.centerline[0, 0] <= tr.start_pose[0] + 0.5 and tr.centerline[-1, 0] > 150.0
    assert tr.stop_zone[:, 0].min() == pytest.approx(75.0, abs=1e-6)
    assert tr.stop_zone[:, 0].max() == pytest.approx(150.0, abs=1e-6)
    assert len(tr.left) == len(tr.right) == 14


def test_pacsim_skidpad_is_placed_from_its_cones():
    """The skidpad as PacSim ships it (rings 0.15 m outside the lane, cones placed from the top
    of each ring, lanes holding either colour, the start 16.68 m before the centre) in a turned
    and shifted frame: the rule layout fitted to the cones puts its circles on the cones'
    circles, not where the start pose alone would (1.68 m short)."""
    tr = load_track(DATA / "pacsim_skidpad.yaml", "skidpad")
    assert tr.meta["rule_layout"] and tr.kind == "skidpad"
    yaw = tr.start_pose[2]
    assert yaw == pytest.approx(0.6)
    c, s = math.cos(yaw), math.sin(yaw)
    # the cones' own circles: the two inner rings (16 cones each)
    inner = [tr.cones_xy[np.abs(np.linalg.norm(tr.cones_xy - k, axis=1) - 7.475) < 0.05]
             for k in ([35.0 + s * 9.125, -12.0 - c * 9.125], [35.0 - s * 9.125, -12.0 + c * 9.125])]
    assert [len(q) for q in inner] == [16, 16]
    centres = [_circle_centre(q) for q in inner]  # right circle, left circle
    # the placed centre line: its two loops' centres
    line = tr.centerline
    n = int(round(2 * math.pi * 9.125 / 0.5))
    first = int(np.argmin(np.linalg.norm(line - (centres[0] + centres[1]) / 2, axis=1)))
    loops = [line[first:first + n], line[first + 2 * n:first + 3 * n]]
    for loop, centre in zip(loops, centres):
        assert np.linalg.norm(_circle_centre(loop) - centre) < 0.03
    # timing line from the file's posts, crossed along the entry; the car starts on the line
    (p1, p2), = tr.gates
    assert np.linalg.norm((p1 + p2) / 2 - (centres[0] + centres[1]) / 2) < 0.03
    assert gate_forward((p1, p2)) @ [c, s] > 0.999
    assert np.linalg.norm(line[0] - tr.start_pose[:2]) < 0.01
    # the stop zone ends at the file's last exit cones (21 m past the centre line, not 25)
    assert max(_along_start(tr, q) for q in tr.stop_zone) == pytest.approx(16.68 + 21.0, abs=0.02)


def test_fssim_rule_layouts_are_recognised_whatever_their_colours_and_start():
    """FSSIM's acceleration (front wing 2 m behind the line, 5 deg off the lane) and skidpad
    (colours the other way round, front wing 16.5 m before the centre): both the rule layout on
    the file's timekeeping posts, the centre line reaching back to the car's start."""
    acc = load_track(DATA / "fssim_acceleration.yaml", "acceleration")
    assert acc.meta["rule_layout"] and len(acc.cones_xy) == 14 * 2 + 41 + 8  # one closing cone
    assert [((a + b) / 2).round(6).tolist() for a, b in acc.gates] == [[0.0, 0.0], [75.0, 0.0]]
    assert acc.centerline[0] == pytest.approx([acc.start_pose[0], 0.0], abs=0.01)
    assert np.abs(acc.centerline[:, 1]).max() < 1e-6 and acc.stop_zone[:, 0].max() == pytest.approx(175.0)
    skid = load_track(DATA / "fssim_skidpad.yaml", "skidpad")
    assert skid.meta["rule_layout"] and skid.start_pose[0] == pytest.approx(-16.5 - 2.03)
    ref = skidpad()
    n_entry = int(np.argmin(np.linalg.norm(ref.centerline, axis=1)))
    assert np.abs(skid.centerline[-len(ref.centerline) + n_entry:] - ref.centerline[n_entry:]).max() < 0.01
    assert skid.centerline[0] == pytest.approx([-18.53, 0.0], abs=0.01)
    assert skid.stop_zone[:, 0].max() == pytest.approx(21.0, abs=0.01)  # its last exit cones


@pytest.mark.parametrize("kind", ["skidpad", "acceleration"])
def test_rule_fit_recovers_the_layout_from_noisy_cones_and_a_rough_start(kind):
    """Whatever the frame: cones with 3 cm of noise, the start pose off by up to 4 m along and
    8 deg across; the fit places the layout within a few cm, and a circuit is no rule layout."""
    from fsactors.sim import track_formats as F

    rng = np.random.default_rng(5)
    make = skidpad if kind == "skidpad" else acceleration
    for _ in range(4):
        x, y, yaw = rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-math.pi, math.pi)
        tr = transform(make(), x, y, yaw)
        cones = tr.cones_xy + rng.normal(0, 0.03, tr.cones_xy.shape)
        sx, sy, syaw = tr.start_pose
        along, turn = rng.uniform(-4, 4), math.radians(rng.uniform(-8, 8))
        start = (sx + along * math.cos(syaw), sy + along * math.sin(syaw), syaw + turn)
        mids = np.array([(a + b) / 2 for a, b in tr.gates])
        fit = F._match_rule_layout(kind, cones, start, mids)
        assert fit is not None
        R, t, median = fit
        truth = make()  # the rule frame: where the moved layout must map back to
        assert np.abs(tr.centerline @ R.T + t - truth.centerline).max() < 0.05
        assert median < 0.05
    circuit = generate(3)
    assert F._match_rule_layout(kind, circuit.cones_xy, circuit.start_pose, np.zeros((0, 2))) is None


def test_a_rule_layout_loaded_again_reuses_its_fit_and_other_cones_are_fitted_anew(tmp_path):
    """The fit is remembered by its inputs' values: the same file again (as each node of a run
    loads it) gives the same track without fitting; moved cones are fitted again; a caller
    changing the fit it got changes no later load."""
    from fsactors.sim import track_formats as F

    path = save_track(transform(skidpad(), 7.0, -3.0, 0.4), tmp_path / "skidpad.yaml", "pacsim")
    first = load_track(path)
    misses = F._fit_cached.cache_info().misses
    again = load_track(path)
    assert F._fit_cached.cache_info().misses == misses
    for field in ("cones_xy", "cones_color", "centerline", "left", "right", "stop_zone"):
        assert np.array_equal(getattr(first, field), getattr(again, field)), field
    assert first.start_pose == again.start_pose and first.meta == again.meta
    moved = load_track(save_track(transform(skidpad(), 9.0, -3.0, 0.4), tmp_path / "b_skidpad.yaml",
                                  "pacsim"))
    assert F._fit_cached.cache_info().misses == misses + 1
    assert moved.centerline[0] == pytest.approx(first.centerline[0] + [2.0, 0.0], abs=0.01)
    tr = transform(skidpad(), 7.0, -3.0, 0.4)
    mids = np.array([(a + b) / 2 for a, b in tr.gates])
    R, t, _ = F._match_rule_layout("skidpad", tr.cones_xy, tr.start_pose, mids)
    R[:], t[:] = 0.0, 0.0
    R2, t2, _ = F._match_rule_layout("skidpad", tr.cones_xy, tr.start_pose, mids)
    assert np.abs(R2).max() > 0.5 and np.abs(t2).max() > 0.5


def test_a_file_without_a_timing_line_is_timed_at_its_start(tmp_path):
    """No timekeeping posts and no big orange cones: the lap starts and ends at a line across
    the lane just ahead of the start pose."""
    tr = generate(6, "autocross")
    keep = np.isin(tr.cones_color, [ConeColor.BLUE, ConeColor.YELLOW])
    bare = Track(tr.name, tr.kind, tr.cones_xy[keep], tr.cones_color[keep], tr.start_pose, [], True,
                 tr.centerline, tr.left, tr.right)
    heading = np.array([math.cos(tr.start_pose[2]), math.sin(tr.start_pose[2])])
    for fmt, ext in (("eufs", "csv"), ("fssim", "yaml"), ("pacsim", "yaml")):
        back = load_track(save_track(bare, tmp_path / f"bare_{fmt}.{ext}", fmt), "autocross")
        (p1, p2), = back.gates
        assert back.meta["start_gate"]
        assert _along_start(back, (p1 + p2) / 2) == pytest.approx(1.0, abs=1e-6)
        assert gate_forward((p1, p2)) @ heading > 0.999
        assert np.linalg.norm(p1 - p2) == pytest.approx(tr.meta["width_m"], abs=0.6)


@pytest.mark.skipif(not SHARED_TRACKS.is_dir(), reason="no development-set layouts here")
def test_development_set_layouts_run_along_their_start_heading():
    """Every real layout of the development set: the centre line and the timing line run along
    the start heading (FSS22_V1's lanes hairpin: its own cone order is kept where a
    nearest-neighbour chain cut across and reversed the lap)."""
    files = sorted(SHARED_TRACKS.glob("*.yaml"))
    assert files
    for f in files:
        tr = load_track(f, "autocross")
        sx, sy, syaw = tr.start_pose
        heading = np.array([math.cos(syaw), math.sin(syaw)])
        i = int(np.argmin(np.linalg.norm(tr.centerline - [sx, sy], axis=1)))
        assert tangents(tr.centerline, True)[i] @ heading > 0.9, f.name
        assert gate_forward(tr.gates[0]) @ heading > 0.9, f.name
        assert 0.0 < _along_start(tr, sum(tr.gates[0]) / 2) < 15.0, f.name
        gaps = np.linalg.norm(np.diff(np.vstack([tr.centerline, tr.centerline[:1]]), axis=0), axis=1)
        assert gaps.max() < 1.0, f.name  # one unbroken loop


# --- FSDS CSV and 'fsactors track' (issue 30) ----------------------------------------------------

FORMAT_EXT = {"eufs": "csv", "fsds": "csv", "fssim": "yaml", "pacsim": "yaml"}


def _same_layout(a, b, atol=1e-6) -> bool:
    """The same cones with the same colours (in any order), to ``atol`` m."""
    ka = sorted(zip(a.cones_xy[:, 0].round(4), a.cones_xy[:, 1].round(4), a.cones_color))
    kb = sorted(zip(b.cones_xy[:, 0].round(4), b.cones_xy[:, 1].round(4), b.cones_color))
    if [k[2] for k in ka] != [k[2] for k in kb]:
        return False
    return np.allclose(np.array(ka, float)[:, :2], np.array(kb, float)[:, :2], atol=atol)


def test_a_headerless_fsds_csv_loads(tmp_path):
    """FSDS's custom map rows (no header, no start row): the car spawns at the origin facing +x,
    the start line from the big orange cones."""
    rows = [f"{c},{x},{y},0.0,0.01,0.01,0.0" for x in range(0, 60, 5)
            for c, y in (("blue", 1.75), ("yellow", -1.75))]
    rows += [f"big_orange,{x},{y},0.0,0.01,0.01,0.0" for x in (2.0, 2.4) for y in (1.9, -1.9)]
    tr = load_track(write(tmp_path, "fsds_lane.csv", "\n".join(rows) + "\n"))
    assert tr.meta["format"] == "fsds" and "no_start_pose" not in tr.meta
    assert tr.start_pose == (0.0, 0.0, 0.0)
    assert np.count_nonzero(tr.cones_color == ConeColor.BLUE) == 12
    assert np.count_nonzero(tr.cones_color == ConeColor.LARGE_ORANGE) == 4
    assert tr.gates[0][0][0] == pytest.approx(2.2)  # the big orange pair's middle
    with pytest.raises(TrackFormatError, match="fsds_bad.csv: line 2: 3 fields, line 1 has 7"):
        load_track(write(tmp_path, "fsds_bad.csv", rows[0] + "\nblue,1,2\n"))


@pytest.mark.parametrize("kind", list(TRACKS))
@pytest.mark.parametrize("src", list(FORMAT_EXT))
@pytest.mark.parametrize("dst", list(FORMAT_EXT))
def test_track_convert_round_trips_every_format(tmp_path, kind, src, dst):
    """``fsactors track convert`` from each format to each: the same cones, colours and start
    pose (FSDS has no start pose: its frame is the start pose's)."""
    from typer.testing import CliRunner

    from fsactors.cli import app
    from fsactors.sim.track_formats import in_start_frame

    tr = TRACKS[kind]()
    a = save_track(tr, tmp_path / f"{kind}_a.{FORMAT_EXT[src]}", src)
    b = tmp_path / f"{kind}_b.{FORMAT_EXT[dst]}"
    r = CliRunner().invoke(app, ["track", "convert", str(a), str(b), "--to", dst])
    assert r.exit_code == 0, r.output
    back = load_track(b)
    want = in_start_frame(tr) if "fsds" in (src, dst) else tr
    assert _same_layout(back, want)
    assert back.start_pose == pytest.approx(want.start_pose, abs=1e-6)
    assert back.kind == tr.kind and back.closed == tr.closed


def test_track_generate_writes_the_seeded_circuit(tmp_path):
    from typer.testing import CliRunner

    from fsactors.cli import app

    r = CliRunner().invoke(app, ["track", "generate", "--seed", "5", "--kind", "autocross",
                                 str(tmp_path / "autocross.yaml"), "--to", "pacsim"])
    assert r.exit_code == 0, r.output
    back = load_track(tmp_path / "autocross.yaml")
    assert same_cones(back, generate(5, "autocross")) and back.kind == "autocross"
    assert back.start_pose == pytest.approx(generate(5, "autocross").start_pose)


@pytest.mark.parametrize("args,text", [
    (["convert", "{d}/none.csv", "{d}/o.csv"], "none.csv: no such file"),
    (["convert", "{d}/h.csv", "{d}/o.csv"], "h.csv: line 1: expected header"),
    (["convert", "{d}/ok.csv", "{d}/o.yaml"], "--to: o.yaml is YAML"),
    (["convert", "{d}/ok.csv", "{d}/o.txt"], "unknown extension '.txt'"),
    (["convert", "{d}/ok.csv", "{d}/o.csv", "--to", "pacsim"], "--to pacsim: writes .yaml"),
    (["convert", "{d}/ok.csv", "{d}/o.csv", "--to", "kml"], "--to"),
    (["convert", "{d}/ok.csv", "{d}/dir.csv"], "dir.csv: cannot write"),
    (["generate", "{d}/g.csv"], "--seed"),
    (["generate", "--seed", "-1", "{d}/g.csv"], "--seed"),
    (["generate", "--seed", "1", "--kind", "skidpad", "{d}/g.csv"], "--kind"),
])
def test_track_commands_bad_input_is_one_line_and_exit_2(tmp_path, args, text):
    from typer.testing import CliRunner

    from fsactors.cli import app

    write(tmp_path, "h.csv", "name,x,y\nblue,1,2\n")
    save_track(generate(2), tmp_path / "ok.csv")
    (tmp_path / "dir.csv").mkdir()
    r = CliRunner().invoke(app, ["track", *[a.format(d=tmp_path) for a in args]])
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert text in lines[0], lines
