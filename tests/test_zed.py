"""The ZED 2i through its SDK (fsactors.hw.zed, the camera node's ``source: zed``, the
``zed_imu`` node, ``imu.source: zed`` in the car file), against a small fake ``pyzed.sl`` put
in sys.modules: it records the calls and values the code makes and answers like the SDK's
documented API. What it cannot show: that a real ZED and SDK behave as documented."""

from __future__ import annotations

import math
import sys
import time
import types

import numpy as np
import pytest

from fsactors.actors.base import NodeContext
from fsactors.hw.camera import CameraDriver, CameraError, CameraUnavailable
from fsactors.hw.pcan_gps import field_for_yaw
from fsactors.hw.stereo import load_camera_config

W, H = 64, 48
EXPOSURE_S = 0.040  # how long before grab() returns the fake's image was taken


def _names(*names: str) -> type:
    return type("Enum", (), {n: n for n in names})


class _Timestamp:
    def __init__(self, s: float):
        self.ns = int(round(s * 1e9))

    def get_nanoseconds(self) -> int:
        return self.ns


class _Mat:
    def __init__(self):
        self.data = None

    def get_data(self):
        return self.data


class _InitParameters:
    def __init__(self):
        self.serial = None

    def set_from_serial_number(self, serial: int) -> None:
        self.serial = serial


def fake_sl(serial=4242, fx=262.0, baseline=0.1198, open_error=None) -> types.ModuleType:
    """A ``pyzed.sl`` stand-in; ``sl.log`` lists what was called."""
    sl = types.ModuleType("pyzed.sl")
    sl.log = []
    sl.RESOLUTION = _names("HD2K", "HD1080", "HD1200", "HD720", "SVGA", "VGA")
    sl.DEPTH_MODE = _names("NONE", "PERFORMANCE", "QUALITY", "ULTRA", "NEURAL")
    sl.UNIT = _names("METER", "MILLIMETER")
    sl.COORDINATE_SYSTEM = _names("IMAGE", "RIGHT_HANDED_Z_UP_X_FWD", "RIGHT_HANDED_Y_UP")
    sl.ERROR_CODE = _names("SUCCESS", "CAMERA_NOT_DETECTED")
    sl.VIEW = _names("LEFT", "RIGHT")
    sl.MEASURE = _names("DEPTH")
    sl.TIME_REFERENCE = _names("IMAGE", "CURRENT")
    sl.InitParameters = _InitParameters
    sl.RuntimeParameters = lambda: "runtime"
    sl.Mat = _Mat
    sl.Timestamp = _Timestamp
    sl.image_times = []  # the image time of every grab
    sl.imu_t = [time.time()]  # the IMU sample time the fake hands out (advance to add one)

    class SensorsData:
        def get_imu_data(self):
            return types.SimpleNamespace(
                timestamp=_Timestamp(sl.imu_t[0]),
                get_angular_velocity=lambda: [0.0, 0.0, math.degrees(1.0)],  # deg/s
                get_linear_acceleration=lambda: [0.1, 0.0, 9.81])

        def get_magnetometer_data(self):
            return types.SimpleNamespace(
                is_available=True, timestamp=_Timestamp(sl.imu_t[0]),
                get_magnetic_field_calibrated=lambda: list(field_for_yaw(0.3, 0.0)))

    sl.SensorsData = SensorsData

    class Camera:
        def open(self, init):
            sl.log.append(("open", init))
            return open_error or sl.ERROR_CODE.SUCCESS

        def close(self):
            sl.log.append(("close",))

        def get_camera_information(self):
            cp = types.SimpleNamespace(
                left_cam=types.SimpleNamespace(fx=fx, fy=fx, cx=31.5, cy=23.5),
                get_camera_baseline=lambda: baseline)
            conf = types.SimpleNamespace(calibration_parameters=cp,
                                         resolution=types.SimpleNamespace(width=W, height=H))
            return types.SimpleNamespace(serial_number=serial, camera_configuration=conf)

        def grab(self, runtime):
            self.t_image = time.time() - EXPOSURE_S
            sl.image_times.append(self.t_image)
            sl.log.append(("grab", runtime))
            return sl.ERROR_CODE.SUCCESS

        def get_timestamp(self, ref):
            sl.log.append(("get_timestamp", ref))
            return _Timestamp(self.t_image)

        def retrieve_image(self, mat, view):
            sl.log.append(("retrieve_image", view))
            mat.data = np.full((H, W, 4), 10 if view == "LEFT" else 20, np.uint8)

        def retrieve_measure(self, mat, measure):
            sl.log.append(("retrieve_measure", measure))
            mat.data = np.full((H, W), 7.5, np.float32)

        def get_sensors_data(self, data, ref):
            sl.log.append(("get_sensors_data", ref))
            return sl.ERROR_CODE.SUCCESS

    sl.Camera = Camera
    return sl


@pytest.fixture
def sl(monkeypatch):
    """The fake SDK as ``pyzed.sl``; every camera this process opened is closed afterwards."""
    from fsactors.hw import zed

    mod = fake_sl()
    pkg = types.ModuleType("pyzed")
    pkg.sl = mod
    monkeypatch.setitem(sys.modules, "pyzed", pkg)
    monkeypatch.setitem(sys.modules, "pyzed.sl", mod)
    yield mod
    for serial in list(zed._CAMERAS):
        zed.close_camera(serial)


def test_without_the_sdk_it_says_why(monkeypatch):
    from fsactors.hw.zed import ZedGrabber, zed_available

    monkeypatch.setitem(sys.modules, "pyzed", None)  # import pyzed raises ImportError
    monkeypatch.setitem(sys.modules, "pyzed.sl", None)
    ok, why = zed_available()
    assert not ok and "pyzed" in why
    with pytest.raises(CameraUnavailable, match="pyzed"):
        ZedGrabber()


def test_opens_with_the_car_files_settings(sl):
    from fsactors.hw.zed import ZedGrabber

    g = ZedGrabber("HD1080", 15, "ULTRA", 12345)
    g.open()
    (_, init), = [c for c in sl.log if c[0] == "open"]
    assert (init.camera_resolution, init.camera_fps, init.depth_mode, init.serial) == (
        "HD1080", 15, "ULTRA", 12345)
    assert init.coordinate_units == "METER"
    assert init.coordinate_system == "RIGHT_HANDED_Z_UP_X_FWD"  # the IMU in base_link's axes
    g.open()  # a second open (the camera thread after configure) opens nothing
    assert len([c for c in sl.log if c[0] == "open"]) == 1
    g.release()
    assert sl.log[-1] == ("close",)


def test_open_failure_is_a_camera_error(monkeypatch):
    from fsactors.hw.zed import ZedGrabber

    mod = fake_sl(open_error="CAMERA_NOT_DETECTED")
    monkeypatch.setitem(sys.modules, "pyzed", types.SimpleNamespace(sl=mod))
    monkeypatch.setitem(sys.modules, "pyzed.sl", mod)
    with pytest.raises(CameraError, match="CAMERA_NOT_DETECTED"):
        ZedGrabber(serial=9).open()


def test_frames_carry_the_sdks_image_time(sl):
    from fsactors.hw.zed import ZedGrabber

    g = ZedGrabber("VGA", 30, "NONE")
    drv = CameraDriver(g, g.calibration())
    assert drv.clock is time.time  # the SDK's clock
    drv.start()
    f = drv.latest(timeout=5.0)
    t_after = time.time()
    drv.stop()
    assert f is not None and f.left.shape == (H, W, 3) and f.left[0, 0, 0] == 10
    assert f.right[0, 0, 0] == 20
    assert ("get_timestamp", "IMAGE") in sl.log
    # the image time the SDK gave (ns), not when grab() returned
    assert min(abs(f.t_capture - t) for t in sl.image_times) < 1e-6
    assert f.t_capture <= t_after - EXPOSURE_S
    assert f.depth_m is None and ("retrieve_measure", "DEPTH") not in sl.log  # NONE: no depth


def test_sdk_depth_when_asked(sl):
    from fsactors.hw.zed import ZedGrabber

    g = ZedGrabber("VGA", 30, "NEURAL")
    g.open()
    left, right, depth, t_image = g.grab()
    assert depth.shape == (H, W) and float(depth[0, 0]) == 7.5
    assert ("retrieve_measure", "DEPTH") in sl.log and t_image <= time.time() - EXPOSURE_S


def _camera_config(tmp_path, fx):
    path = tmp_path / "cam.yaml"
    path.write_text(f"calibration: {{width: {2 * W}, height: {2 * H}, fx: {2 * fx}, fy: "
                    f"{2 * fx}, cx: 63.5, cy: 47.5, baseline_m: 0.12}}\n"
                    "mount: {x: 0.7, y: 0.0, z: 1.1, pitch: 0.1}\n")
    return path


def test_camera_node_uses_the_factory_calibration_and_image_time(sl, tmp_path):
    from fsactors.actors.camera import CameraNode

    # the configured file: twice the resolution, the same optics (scaled, it agrees within 1 %)
    node = CameraNode("cam", {"source": "zed", "depth": "none", "zed_serial": 4242,
                              "zed_resolution": "VGA", "zed_fps": 15,
                              "camera": str(_camera_config(tmp_path, 262.5))})
    node.configure(NodeContext(clock="wall", run_dir=tmp_path))
    (_, init), = [c for c in sl.log if c[0] == "open"]  # opened at configure
    assert (init.camera_resolution, init.camera_fps, init.depth_mode, init.serial) == (
        "VGA", 15, "NONE", 4242)  # depth "none": the SDK computes none
    assert (node.calib.width, node.calib.fx, node.calib.baseline_m) == (W, 262.0, 0.1198)
    written = load_camera_config(tmp_path / "zed_4242.yaml")
    assert written.calibration == node.calib and written.mount.x == 0.7
    node.activate()
    frame = None
    for _ in range(500):
        node.on_timer(now := 12.0)
        out = dict(node.drain())
        if "frame" in out:
            frame = out["frame"]
            break
        time.sleep(0.01)
    node.shutdown()
    assert frame is not None and frame.left.shape == (H, W, 3)
    # the run time of the image: the tick's time less how long ago the SDK says it was taken
    assert now - 1.0 < frame.stamp <= now - EXPOSURE_S
    assert frame.trace == (("cam", frame.stamp),)


def test_camera_node_refuses_a_camera_config_that_is_not_the_cameras(sl, tmp_path):
    from fsactors.actors.camera import CameraNode

    node = CameraNode("cam", {"source": "zed", "depth": "none",
                              "camera": str(_camera_config(tmp_path, 300.0))})
    with pytest.raises(CameraError, match=r"factory calibration .*zed_4242\.yaml.*fx 300 vs 262"):
        node.configure(NodeContext(clock="wall", run_dir=tmp_path))
    assert sl.log[-1] == ("close",)


def test_zed_imu_node_publishes_body_frame_imu_and_heading(sl, tmp_path):
    from fsactors.actors.zed_imu import ZedImuNode
    from fsactors.hw.zed import open_camera

    imu = ZedImuNode("imu", {"zed_serial": 4242, "declination_deg": 0.0})
    imu.configure(NodeContext(clock="wall"))
    imu.reader.poll()  # nobody opened the ZED yet: nothing to read
    assert imu.health()["waits"] == 1
    open_camera(4242, "VGA", 15, "NONE")  # as the camera node does at configure
    t0 = sl.imu_t[0] = time.time() - 0.01
    imu.reader.poll()
    imu.reader.poll()  # the same sample again: taken once
    sl.imu_t[0] = t0 + 0.0025
    imu.reader.poll()
    imu.on_timer(now := 20.0)
    out = imu.drain()
    (batch,) = [m for p, m in out if p == "imu"]
    headings = [m for p, m in out if p == "heading"]
    assert len(batch) == 2 and np.allclose(batch.gyro, [[0, 0, 1.0]] * 2)  # deg/s -> rad/s
    assert np.allclose(batch.accel, [[0.1, 0, 9.81]] * 2)
    shift = batch.stamps[1] - batch.stamps[0]
    assert shift == pytest.approx(0.0025, abs=1e-6)  # the SDK's sample times, kept apart
    assert now - 1.0 < batch.stamps[-1] <= now - 0.0075  # on the run clock
    assert len(headings) == 2 and headings[0].yaw == pytest.approx(0.3, abs=1e-6)
    h = imu.health()
    assert (h["imu_samples"], h["mag_samples"], h["samples"]) == (2, 2, 2)
    imu.shutdown()


def test_car_file_selects_the_zed_imu(tmp_path):
    from fsactors.graph.car_file import load_car
    from fsactors.graph.loader import GraphRequest, build_graph
    from fsactors.graph.spec import ConfigError

    car = tmp_path / "zed-car.yaml"
    car.write_text("name: z\ngnss: {port: /dev/ttyACM0}\ncamera: {source: zed, serial: 77}\n"
                   "imu: {source: zed, mounting_rpy_deg: [0, 0, 180]}\n")
    g, _ = build_graph(GraphRequest(mission="skidpad", hardware="car", car=str(car)))
    node = g.spec.nodes["imu"]
    assert (node.kind, node.group, set(node.inputs)) == ("zed_imu", g.spec.nodes["camera"].group,
                                                         {"wheels"})
    assert g.params["imu"].zed_serial == 77 and g.params["imu"].mounting_rpy_deg == (0, 0, 180)
    assert node.heartbeat_timeout_s == 0.2  # beside the detector in the camera's actor
    assert g.spec.nodes["ekf"].inputs["imu"].source == "imu/imu"
    with pytest.raises(ConfigError, match="has none"):  # inspection: no camera node
        build_graph(GraphRequest(mission="inspection", hardware="car", car=str(car)))
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: z\ngnss: {port: /dev/ttyACM0}\ncamera: {source: '0'}\n"
                   "imu: {source: zed}\n")
    with pytest.raises(ConfigError, match="imu.source zed needs camera.source zed") as e:
        load_car(str(bad))
    assert len(e.value.problems) == 1
    assert load_car("ads-dv")[0].imu.source == "pcan_gps"
