"""The ZED 2i through its SDK (``pyzed.sl``, optional: only on a car with the SDK installed).

One :class:`ZedCamera` per camera in a process, opened by the camera node with the car file's
serial number, resolution, fps and depth mode, and shared with the ZED IMU node
(:func:`open_camera`): the SDK lets one process open a camera once.

- Images come rectified with the SDK's factory calibration; :meth:`ZedCamera.calibration` is
  that calibration (the stereo geometry of the rectified pair, metres).
- Each frame carries the SDK's image timestamp (``get_timestamp(TIME_REFERENCE.IMAGE)``: the
  exposure, Unix epoch ns on the system clock), not the time ``grab()`` returned, which includes
  the depth computation.
- The IMU and magnetometer (``SensorsData``) are read in the SDK's
  ``RIGHT_HANDED_Z_UP_X_FWD`` frame (x forward, y left, z up, like base_link): angular velocity
  (deg/s -> rad/s), linear acceleration (m/s², specific force), magnetic field (µT).

Only a fake ``pyzed.sl`` has exercised this here (tests/test_zed.py checks the calls and
values it makes); the SDK's units and frames are as Stereolabs documents them, untested on a
real ZED.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np

from fsactors.hw.camera import CameraError, CameraUnavailable, Grab
from fsactors.hw.stereo import StereoCalibration, sanitize_depth


ImuReading = tuple[float, np.ndarray, np.ndarray]  # t (s), gyro (rad/s), accel (m/s²)
FieldReading = tuple[float, np.ndarray]  # t (s), magnetic field (µT)


def _sdk() -> Any:
    """``pyzed.sl``; CameraUnavailable if it cannot be loaded."""
    try:
        import pyzed.sl as sl
    except (ImportError, OSError) as e:  # OSError: the SDK's shared libraries fail to load
        raise CameraUnavailable(f"ZED SDK (pyzed) is not available here "
                                f"({type(e).__name__}: {e})") from None
    return sl


def zed_available() -> tuple[bool, str]:
    """Whether the ZED SDK (``pyzed``) can be used here, and why not."""
    try:
        _sdk()
    except CameraUnavailable as e:
        return False, str(e)
    return True, ""


def _seconds(ts: Any) -> float:
    """An ``sl.Timestamp`` in seconds (Unix epoch)."""
    return ts.get_nanoseconds() * 1e-9


class ZedCamera:
    """One opened ZED: ``serial`` (None: the first found), ``resolution`` (sl.RESOLUTION name),
    ``fps``, ``depth_mode`` (sl.DEPTH_MODE name; NONE: no depth computed)."""

    def __init__(self, serial: int | None, resolution: str, fps: int, depth_mode: str):
        sl = self.sl = _sdk()
        self.settings = (serial, resolution, int(fps), depth_mode)
        self.init = sl.InitParameters()
        self.init.camera_resolution = getattr(sl.RESOLUTION, resolution)
        self.init.camera_fps = int(fps)
        self.init.depth_mode = getattr(sl.DEPTH_MODE, depth_mode)
        self.init.coordinate_units = sl.UNIT.METER
        self.init.coordinate_system = sl.COORDINATE_SYSTEM.RIGHT_HANDED_Z_UP_X_FWD
        if serial is not None:
            self.init.set_from_serial_number(int(serial))
        self.depth = depth_mode != "NONE"
        self.cam = sl.Camera()
        self.runtime = sl.RuntimeParameters()
        self.mats = (sl.Mat(), sl.Mat(), sl.Mat())
        self.sensors_data = sl.SensorsData()
        self.is_open = False
        self.lock = threading.Lock()  # the camera thread grabs, the IMU node reads sensors

    def open(self) -> None:
        if self.is_open:
            return
        err = self.cam.open(self.init)
        if err != self.sl.ERROR_CODE.SUCCESS:
            raise CameraError(f"ZED open failed (serial {self.settings[0]}): {err}")
        self.is_open = True

    def close(self) -> None:
        if self.is_open:
            self.cam.close()
            self.is_open = False

    def serial_number(self) -> int:
        return int(self.cam.get_camera_information().serial_number)

    def calibration(self) -> StereoCalibration:
        """The factory calibration of the rectified images at the opened resolution."""
        info = self.cam.get_camera_information()
        conf = getattr(info, "camera_configuration", info)  # SDK 4 nests it, SDK 3 does not
        cp = conf.calibration_parameters
        res = getattr(conf, "resolution", None) or info.camera_resolution
        return StereoCalibration(width=res.width, height=res.height, fx=cp.left_cam.fx,
                                 fy=cp.left_cam.fy, cx=cp.left_cam.cx, cy=cp.left_cam.cy,
                                 baseline_m=abs(cp.get_camera_baseline()))

    def grab(self) -> Grab | None:
        """(left, right, depth or None, image time: s since the epoch) or None if no frame."""
        sl = self.sl
        with self.lock:
            if self.cam.grab(self.runtime) != sl.ERROR_CODE.SUCCESS:
                return None
            t_image = _seconds(self.cam.get_timestamp(sl.TIME_REFERENCE.IMAGE))
            left, right, depth = self.mats
            self.cam.retrieve_image(left, sl.VIEW.LEFT)
            self.cam.retrieve_image(right, sl.VIEW.RIGHT)
            if self.depth:
                self.cam.retrieve_measure(depth, sl.MEASURE.DEPTH)
            return (np.ascontiguousarray(left.get_data()[:, :, :3]),
                    np.ascontiguousarray(right.get_data()[:, :, :3]),
                    sanitize_depth(depth.get_data()) if self.depth else None, t_image)

    def sensors(self) -> tuple[ImuReading | None, FieldReading | None]:
        """The newest IMU sample ``(t, gyro rad/s, accel m/s²)`` and magnetometer reading
        ``(t, field µT)`` (t: s since the epoch), each None when unavailable."""
        sl = self.sl
        with self.lock:
            if not self.is_open or self.cam.get_sensors_data(
                    self.sensors_data, sl.TIME_REFERENCE.CURRENT) != sl.ERROR_CODE.SUCCESS:
                return None, None
            imu = self.sensors_data.get_imu_data()
            mag = self.sensors_data.get_magnetometer_data()
            sample = (_seconds(imu.timestamp),
                      np.radians(np.asarray(imu.get_angular_velocity(), float)),
                      np.asarray(imu.get_linear_acceleration(), float))
            field = None
            if getattr(mag, "is_available", True):
                field = (_seconds(mag.timestamp),
                         np.asarray(mag.get_magnetic_field_calibrated(), float))
        return sample, field


_CAMERAS: dict[int | None, ZedCamera] = {}
_CAMERAS_LOCK = threading.Lock()


def open_camera(serial: int | None, resolution: str, fps: int, depth_mode: str) -> ZedCamera:
    """This process's ZED of ``serial`` (None: the one opened without a serial), opened with
    these settings; CameraError if it is open with other ones."""
    with _CAMERAS_LOCK:
        cam = _CAMERAS.get(serial)
        if cam is None:
            cam = _CAMERAS[serial] = ZedCamera(serial, resolution, fps, depth_mode)
        elif cam.settings != (serial, resolution, int(fps), depth_mode):
            raise CameraError(f"ZED {serial}: already opened with {cam.settings[1:]}, not "
                              f"{(resolution, int(fps), depth_mode)}")
    cam.open()
    return cam


def shared_camera(serial: int | None) -> ZedCamera | None:
    """The ZED of ``serial`` this process opened, if any (the IMU node reads it)."""
    with _CAMERAS_LOCK:
        cam = _CAMERAS.get(serial)
    return cam if cam is not None and cam.is_open else None


def close_camera(serial: int | None) -> None:
    with _CAMERAS_LOCK:
        cam = _CAMERAS.pop(serial, None)
    if cam is not None:
        cam.close()


class ZedGrabber:
    """The camera driver's grabber over :func:`open_camera`: rectified left/right, the SDK's
    depth unless ``depth_mode`` is NONE, stamped with the image time (``clock``: time.time).
    Raises :class:`CameraUnavailable` at construction when ``pyzed`` is not importable."""

    is_file = False
    clock = staticmethod(time.time)  # the SDK's timestamps are on the system clock

    def __init__(self, resolution: str = "HD720", fps: int = 30, depth_mode: str = "NEURAL",
                 serial: int | None = None):
        _sdk()
        self.args = (serial, resolution, int(fps), depth_mode)
        self.camera: ZedCamera | None = None

    def open(self) -> None:
        self.camera = open_camera(*self.args)

    def calibration(self) -> StereoCalibration:
        """The rectified factory calibration the SDK reports (opens the camera)."""
        self.open()
        return self.camera.calibration()

    def grab(self) -> Grab | None:
        return self.camera.grab()

    def release(self) -> None:
        if self.camera is not None:
            close_camera(self.args[0])
            self.camera = None


def calibration_mismatch(configured: StereoCalibration, factory: StereoCalibration,
                         rel_tol: float = 0.01) -> list[str]:
    """How the camera config's calibration (scaled to the factory's image size) differs from
    the SDK's factory calibration beyond ``rel_tol`` (fx, fy, baseline relative; cx, cy
    relative to the image size)."""
    c = configured if (configured.width, configured.height) == (factory.width, factory.height) \
        else configured.scaled(factory.width, factory.height)
    out = []
    for name, scale in (("fx", None), ("fy", None), ("baseline_m", None),
                        ("cx", factory.width), ("cy", factory.height)):
        a, b = getattr(c, name), getattr(factory, name)
        if not math.isclose(a, b, rel_tol=rel_tol) if scale is None \
                else abs(a - b) > rel_tol * scale:
            out.append(f"{name} {a:.4g} vs {b:.4g}")
    return out


class ZedImuReader:
    """Polls the shared ZED's sensors at ``poll_hz`` on a thread (the SDK hands out its newest
    sample only) and keeps each new IMU sample and magnetometer reading once (by timestamp),
    on the system clock (s since the epoch). Before the camera node opened the ZED, and while
    it reconnects, nothing comes (counted in ``waits``)."""

    clock = staticmethod(time.time)

    def __init__(self, serial: int | None, poll_hz: float = 400.0, keep: int = 4096):
        _sdk()
        self.serial, self.period_s = serial, 1.0 / poll_hz
        self.keep = keep
        self._imu: list[ImuReading] = []
        self._mag: list[FieldReading] = []
        self._last = (None, None)  # the last IMU and magnetometer timestamps taken
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.counters = dict(polls=0, waits=0, imu_samples=0, mag_samples=0, dropped=0,
                             errors=0)
        self.last_error = ""

    def poll(self) -> None:
        """One read of the sensors (the thread's step)."""
        cam = shared_camera(self.serial)
        self.counters["polls"] += 1
        if cam is None:
            self.counters["waits"] += 1
            return
        imu, mag = cam.sensors()
        with self._lock:
            if imu is not None and imu[0] != self._last[0]:
                self._imu.append(imu)
                self._last = (imu[0], self._last[1])
                self.counters["imu_samples"] += 1
            if mag is not None and mag[0] != self._last[1]:
                self._mag.append(mag)
                self._last = (self._last[0], mag[0])
                self.counters["mag_samples"] += 1
            for q in (self._imu, self._mag):  # nobody takes them: keep the newest
                if len(q) > self.keep:
                    self.counters["dropped"] += len(q) - self.keep
                    del q[:len(q) - self.keep]

    def take(self) -> tuple[list[ImuReading], list[FieldReading]]:
        """The IMU samples and magnetometer readings since the last call, oldest first."""
        with self._lock:
            out = (self._imu, self._mag)
            self._imu, self._mag = [], []
        return out

    def start(self) -> "ZedImuReader":
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="zed-imu", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                self.poll()
            except Exception as e:  # noqa: BLE001 - an SDK failure is counted, the loop goes on
                self.counters["errors"] += 1
                self.last_error = f"{type(e).__name__}: {e}"

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
