"""The car file and ``--hardware car``: the car overlay validates with the real drivers only, the
car file's values reach the drivers, a bad car file fails with one line naming the field."""

from __future__ import annotations

import math

import pytest
from typer.testing import CliRunner

from fsactors.actors.base import NodeContext
from fsactors.actors.ekf import EkfNode
from fsactors.cli import app
from fsactors.graph.car_file import load_car
from fsactors.graph.loader import GraphRequest, build_graph, explain
from fsactors.graph.spec import ConfigError
from fsactors.messages import FixType, GnssFix, MagHeading

CAR = """\
name: test-car
can: {interface: kvaser, channel: "0", bitrate: 500000}
gnss: {port: /dev/ttyUSB3, baud: 38400, antenna_xy_m: [0.4, -0.1]}
camera: {source: zed, serial: 12345, resolution: HD1080, fps: 15, depth_mode: ULTRA}
imu: {mounting_rpy_deg: [0.0, 0.0, 90.0], calib_s: 3.0}
magnetometer: {hard_iron_ut: [1.0, 2.0, 3.0], declination_deg: 3.5}
detector: {input_w: 480, input_h: 288}
"""


def validate(*args: str):
    return CliRunner().invoke(app, ["validate", *args])


def test_car_overlay_validates_with_real_drivers_only():
    r = validate("skidpad", "--hardware", "car")
    assert r.exit_code == 0, r.output
    g, _ = build_graph(GraphRequest(mission="skidpad", hardware="car"))
    assert "sim" not in g.order and {"camera", "detector", "tracker", "positioning",
                                     "imu", "gnss", "can_gateway"} <= set(g.order)
    p = g.params
    assert (p["can_gateway"].interface, p["can_gateway"].channel) == ("socketcan", "can0")
    assert (p["gnss"].source, p["gnss"].port) == ("serial", "/dev/ttyACM0")
    assert p["gnss"].configure_receiver and p["gnss"].nav_rate_hz == 10.0
    assert p["ekf"].init_needs_heading
    assert p["camera"].source == "zed" and g.spec.clock.mode == "wall"
    assert g.spec.nodes["ekf"].inputs["imu"].source == "imu/imu"
    assert g.spec.nodes["imu"].inputs["can_rx"].source == "can_gateway/pcan_gps"
    for mission in ("acceleration", "ebs_test", "inspection"):
        assert validate(mission, "--hardware", "car").exit_code == 0, mission
    insp, _ = build_graph(GraphRequest(mission="inspection", hardware="car"))
    assert "camera" not in insp.order  # inspection maps no cones


def test_car_file_values_reach_the_drivers(tmp_path):
    car = tmp_path / "my.yaml"
    car.write_text(CAR)
    assert validate("skidpad", "--hardware", "car", "--car", str(car)).exit_code == 0
    g, _ = build_graph(GraphRequest(mission="skidpad", hardware="car", car=str(car)))
    p = g.params
    assert (p["can_gateway"].interface, p["can_gateway"].channel) == ("kvaser", "0")
    assert (p["gnss"].port, p["gnss"].baud) == ("/dev/ttyUSB3", 38400)
    assert p["ekf"].antenna_xy_m == (0.4, -0.1)
    cam = p["camera"]
    assert (cam.zed_serial, cam.zed_resolution, cam.zed_fps, cam.zed_depth_mode) == (
        12345, "HD1080", 15, "ULTRA")
    assert (p["detector"].input_w, p["detector"].input_h) == (480, 288)
    imu = p["imu"]
    assert imu.mounting_rpy_deg == (0.0, 0.0, 90.0) and imu.calib_s == 3.0
    assert imu.mag_hard_iron_ut == (1.0, 2.0, 3.0) and imu.declination_deg == 3.5
    value, origin = explain(GraphRequest(mission="skidpad", hardware="car", car=str(car)),
                            "gnss.port")
    assert value == "/dev/ttyUSB3" and str(car) in origin


@pytest.mark.parametrize("text, field", [
    ("name: x\ngnss: {baud: 9600}\n", "gnss.port"),
    ("name: x\ncan: {interface: kvasr}\ngnss: {port: /dev/ttyACM0}\n", "can.interface"),
    ("name: x\ngnss: {port: /dev/ttyACM0}\ncamera: {fps: 0}\n", "camera.fps"),
    ("name: x\ngnss: {port: /dev/ttyACM0, speed: 3}\n", "gnss.speed"),
    ("name: x\ngnss: {port: /dev/ttyACM0}\nperception: {source: lidar}\n", "perception.source"),
    ("name: x\ncan: {udp_port: 0}\ngnss: {port: /dev/ttyACM0}\n", "can.udp_port"),
    ("name: x\ngnss: {port: /dev/ttyACM0}\ndetector: {input_w: 300}\n", "detector.input_w"),
])
def test_bad_car_file_is_one_line_naming_the_field(tmp_path, text, field):
    car = tmp_path / "bad.yaml"
    car.write_text(text)
    r = CliRunner().invoke(app, ["validate", "skidpad", "--hardware", "car",
                                                 "--car", str(car)])
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1, r.stderr
    assert f"field '{field}'" in lines[0] and "bad.yaml" in lines[0]


def test_car_option_needs_hardware_car_and_an_existing_file():
    with pytest.raises(ConfigError, match="only with --hardware car"):
        build_graph(GraphRequest(mission="skidpad", car="ads-dv"))
    with pytest.raises(ConfigError, match="car file not found"):
        load_car("no-such-car")
    car, path = load_car()
    assert car.name == "ads-dv" and path.name == "ads-dv.yaml"


def test_ekf_moves_fixes_from_the_antenna_to_base_link():
    node = EkfNode("ekf", {"antenna_xy_m": (1.0, 0.5)})
    node.configure(NodeContext())
    node.on_input("heading", MagHeading(stamp=0.0, yaw=math.pi / 2, sigma=0.01), 0.0)
    node.on_input("gnss", GnssFix(stamp=0.0, east=10.0, north=20.0, fix=FixType.RTK_FIXED,
                                  h_acc_m=0.01), 0.0)
    x = node.ekf.x  # facing north: the antenna 1 m ahead (north), 0.5 m left (west)
    assert x[0] == pytest.approx(10.5, abs=1e-6) and x[1] == pytest.approx(19.0, abs=1e-6)
    assert x[2] == pytest.approx(math.pi / 2)  # the first heading started the filter's yaw
