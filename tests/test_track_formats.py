"""Track file formats: EUFS/FSDS CSV, FSSIM YAML, PacSim YAML: parsing, round trips, errors."""

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from fsactors.messages import ConeColor
from fsactors.sim.track_formats import TrackFormatError, load_track, save_track
from fsactors.sim.tracks import acceleration, arc_length, gate_forward, generate, skidpad, transform

DATA = Path(__file__).parent / "data" / "tracks"
CONFIGS = Path(__file__).parent.parent / "configs" / "tracks"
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
