"""The cone source's calibrated range error (fsactors.mapping.range_calibration) and the
skidpad's placement from looks corrected by it (issue 24: the circles were planned 0.35-0.44 m
behind the true ones along the entry, the modelled camera seeing every cone short)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsactors.actors.base import NodeContext
from fsactors.actors.mapper import MapperNode, MapperParams
from fsactors.app.mission_run import RunOptions
from fsactors.graph.loader import build_graph
from fsactors.mapping.alignment import cones_from_looks
from fsactors.mapping.range_calibration import RangeCalibration
from fsactors.messages import ConeColor, VehicleState
from fsactors.sim.perception_model import ConePerceptionModel
from fsactors.sim.sensors import load_sensors_config
from fsactors.sim.tracks import skidpad


def _mapper_params(perception: str = "model") -> dict:
    _, data = build_graph(RunOptions(mission="skidpad", seed=0, perception=perception))
    return dict(data["nodes"]["mapper"].get("params", {}))


@pytest.fixture(scope="module")
def skidpad_params() -> dict:
    return _mapper_params()


def test_the_shipped_calibration_is_the_modelled_perceptions(skidpad_params):
    """The table the mapper is given agrees with what the modelled camera reports: mean and
    spread of the range error per range, blue and yellow cones, from many frames."""
    params = load_sensors_config().perception
    cal = RangeCalibration.of(skidpad_params["range_calibration"], params.camera_xy)
    ranges = np.array([1.5, 2.5, 3.0, 4.0, 5.0, 6.0])
    bearings = np.radians(np.linspace(-45.0, 45.0, len(ranges)))  # apart: no cone hides another
    cam = np.asarray(params.camera_xy)
    cones = cam + np.c_[ranges * np.cos(bearings), ranges * np.sin(bearings)]
    for color in (ConeColor.YELLOW, ConeColor.BLUE):
        model = ConePerceptionModel(params, cones, np.full(len(cones), int(color)),
                                    np.random.default_rng(int(color)))
        err: list[list[float]] = [[] for _ in ranges]
        for k in range(1500):
            obs = model.observe(0.0, 0.0, 0.0, k / 30)
            for p in obs.xy:
                i = int(np.argmin(np.hypot(*(cones - p).T)))
                err[i].append(float(np.hypot(*(p - cam)) - ranges[i]))
        mean = np.array([np.mean(e) for e in err])
        sd = np.array([np.std(e) for e in err])
        table = cal.tables["blue" if color == ConeColor.BLUE else "default"]
        want_mean, want_sd = (np.interp(ranges, table[:, 0], table[:, c]) for c in (1, 2))
        assert (np.abs(mean - want_mean) < 0.02 + 0.1 * want_sd).all(), (color, mean, want_mean)
        np.testing.assert_allclose(sd, want_sd, rtol=0.15, atol=0.02)


def test_correct_moves_each_observation_out_along_its_ray_by_its_colours_table():
    cal = RangeCalibration.of({"default": [[0, 0.0, 0.0], [10, -1.0, 0.5]],
                               "blue": [[0, 0.0, 0.0], [10, -2.0, 0.5]]}, (1.0, 0.0))
    xy = np.array([[5.0, 0.0], [1.0, 3.0], [5.0, 0.0], [5.0, 0.0]])
    color = np.array([ConeColor.YELLOW, ConeColor.ORANGE, ConeColor.BLUE, ConeColor.UNKNOWN])
    out = cal.correct(xy, color)
    # seen at 4 m: the true range r with r - 0.1 r = 4 m is 4.444 m; the mean taken at
    # 4 m + 0.4 m gives 4.44 m
    np.testing.assert_allclose(out[0], [1.0 + 4.44, 0.0])
    np.testing.assert_allclose(out[1], [1.0, 3.0 + 0.33])
    np.testing.assert_allclose(out[2], [1.0 + 4.0 + 0.2 * 4.8, 0.0])
    np.testing.assert_allclose(out[3], out[0])  # an unknown colour: the default table
    np.testing.assert_allclose(cal.variance(np.array([0.0, 4.0]), color[:2]), [0.02**2, 0.2**2])


@pytest.mark.parametrize("tables,match", [
    ({"blue": [[0, 0, 0], [1, 0, 0]]}, "default"),
    ({"default": [[0, 0, 0], [1, 0, 0]], "purple": [[0, 0, 0], [1, 0, 0]]}, "unknown colour"),
    ({"default": [[0, 0, 0]]}, "two or more"),
    ({"default": [[1, 0, 0], [0, 0, 0]]}, "increase"),
    ({"default": [[0, 0], [1, 0]]}, "two or more"),
])
def test_a_bad_calibration_is_one_clear_error(tables, match):
    with pytest.raises(ValueError, match=match):
        RangeCalibration.of(tables)
    with pytest.raises(ValueError, match=f"{match}|range_calibration"):  # at the graph's load
        MapperParams(range_calibration=tables)


def test_a_cone_from_its_looks_weights_them_by_the_range_they_were_taken_from():
    cones = np.array([[0.0, 0.0], [10.0, 0.0]])
    looks = np.array([[0.1, 0.0], [-0.2, 0.0], [0.0, 0.5], [3.0, 0.0], [10.0, 0.3]])
    cams = np.array([[-1.0, 0.0], [-2.0, 0.0], [-9.0, 0.0], [0.0, 0.0], [10.0, -9.0]])
    xy, has = cones_from_looks(cones, looks, cams, np.zeros(5), lambda r, c: r**2, within_m=4.5)
    # the look from 9 m is out, the one 3 m off either cone belongs to none; the ranges are the
    # cone's from each camera (1 m and 2 m: weights 1 and 1/4)
    np.testing.assert_allclose(xy[0], [(0.1 - 0.2 / 4) / 1.25, 0.0])
    assert has.tolist() == [True, False] and np.array_equal(xy[1], cones[1])


def test_the_vision_pipeline_does_not_take_the_modelled_cameras_calibration(skidpad_params):
    assert skidpad_params["range_calibration"]
    assert not _mapper_params("vision").get("range_calibration")


def _placement(params: dict, seed: int) -> np.ndarray:
    """The skidpad's circle centres as the mapper hands them on (frozen) against the true ones
    (m, right then left), the car seeing the rule skidpad through the modelled camera on its
    way down the entry (standing 2 s, then 4 m/s²), placed at its true pose."""
    node = MapperNode("mapper", params)
    node.configure(NodeContext(seed=seed))
    tr = skidpad()
    camera = ConePerceptionModel(load_sensors_config().perception, tr.cones_xy, tr.cones_color,
                                 np.random.default_rng(seed))
    layout, t, x = None, 0.0, -15.0
    while x < -1.0:
        node.on_input("state", VehicleState(stamp=t, x=x, y=0.0, yaw=0.0), t)
        node.on_input("cones", camera.observe(x, 0.0, 0.0, t), t)
        layout = next((dict(m.values) for port, m in reversed(node.drain()) if port == "layout"),
                      layout)
        t += 1 / 30
        x = -15.0 + 2.0 * max(t - 2.0, 0.0) ** 2
    return np.array([layout["right_center"], layout["left_center"]]) - [[0.0, -9.125], [0.0, 9.125]]


def test_the_skidpads_circles_are_placed_from_the_corrected_looks(skidpad_params):
    """Fitted on the map's cones (all seen short, along the entry) the circles land 0.4-0.5 m
    behind the true ones; on the looks corrected by the calibration, within 0.15 m."""
    plain = {k: v for k, v in skidpad_params.items() if k != "range_calibration"}
    for seed in range(3):
        err = np.hypot(*_placement(skidpad_params, seed).T)
        assert err.max() < 0.15, (seed, err)
        before = _placement(plain, seed)
        assert (before[:, 0] < -0.3).all(), (seed, before)
