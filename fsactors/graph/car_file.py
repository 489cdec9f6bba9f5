"""The car file (``configs/cars/<name>.yaml``): what differs from one physical car to the next
(CAN bus, GNSS port, camera, antenna lever arm, IMU mounting, magnetometer calibration), kept out
of the mission graphs. ``--hardware car --car NAME|PATH`` merges :meth:`CarFile.overlay` over the
car overlay (``overlays/car.yaml``), so the graph's drivers get these values.

Frames: base_link (rear-axle centre; x forward, y left, z up), metres; angles in degrees where
the field name says ``_deg``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import can
import yaml
from pydantic import (BaseModel, ConfigDict, Field, ValidationError, field_validator,
                      model_validator)

from fsactors.configs import named_config
from fsactors.graph.spec import ConfigError

DEFAULT_CAR = "ads-dv"
Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CanBusConfig(_Strict):
    """The AI CAN bus: any interface python-can has (``can.VALID_INTERFACES``)."""

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = Field(500_000, gt=0, le=1_000_000)  # bit/s (socketcan: set by `ip link`)
    # udp_multicast (a simulated bus, e.g. `fsactors hil`): the UDP port (None: one derived
    # from the run directory, a bus of the run's own)
    udp_port: int | None = Field(None, ge=1, le=65535)

    @field_validator("interface")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in can.VALID_INTERFACES:
            raise ValueError(f"unknown python-can interface {v!r} (python-can has: "
                             f"{', '.join(sorted(can.VALID_INTERFACES))})")
        return v


class GnssConfig(_Strict):
    """The u-blox receiver on a serial port; the antenna's position in base_link (m)."""

    port: str
    baud: int = Field(115200, ge=4800, le=921600)
    antenna_xy_m: Vec2 = (0.0, 0.0)


class CameraConfig(_Strict):
    """The stereo camera: ``source`` ``zed`` (ZED SDK: serial, resolution, fps, depth mode) or
    an OpenCV source (device index, file, URL) of side-by-side frames; ``calibration`` a camera
    config name (``cameras/<name>.yaml``) or a YAML path."""

    source: str = "zed"
    serial: int | None = Field(None, ge=0)
    resolution: Literal["HD2K", "HD1080", "HD1200", "HD720", "SVGA", "VGA"] = "HD720"
    fps: int = Field(30, ge=1, le=120)
    depth_mode: Literal["NONE", "PERFORMANCE", "QUALITY", "ULTRA", "NEURAL"] = "NEURAL"
    calibration: str = "zed2i"


class ImuConfig(_Strict):
    """The IMU: ``source`` ``pcan_gps`` (the PCAN-GPS module on the AI CAN bus) or ``zed`` (the
    ZED 2i's, through its SDK and the camera node); its mounting: sensor -> body as roll,
    pitch, yaw (deg, extrinsic x, y, z); the standstill time that calibrates gyro bias and tilt
    (s)."""

    source: Literal["pcan_gps", "zed"] = "pcan_gps"
    mounting_rpy_deg: Vec3 = (0.0, 0.0, 0.0)
    calib_s: float = Field(2.0, gt=0.0, le=60.0)


class MagnetometerConfig(_Strict):
    """Hard iron (µT, subtracted), soft iron (3x3, applied after) and the site's declination
    (deg, magnetic north east of true north)."""

    hard_iron_ut: Vec3 = (0.0, 0.0, 0.0)
    soft_iron: tuple[Vec3, Vec3, Vec3] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    declination_deg: float = Field(0.0, ge=-180.0, le=180.0)


class PerceptionConfig(_Strict):
    """Where the cones come from: ``camera`` (the camera and the vision pipeline,
    ``overlays/car_vision.yaml``) or ``cone_link`` (a hardware-in-the-loop simulator's modelled
    perception over UDP on 127.0.0.1 at ``cone_link_port``, ``overlays/car_cone_link.yaml``)."""

    source: Literal["camera", "cone_link"] = "camera"
    cone_link_port: int = Field(43131, ge=1, le=65535)


class DetectorConfig(_Strict):
    """The cone detector's input size (px, multiples of 32): what the car's computer detects
    in a frame's time beside the rest of the AS (a smaller input finds fewer far cones)."""

    input_w: int = Field(640, ge=32, le=4096, multiple_of=32)
    input_h: int = Field(384, ge=32, le=4096, multiple_of=32)


class CarFile(_Strict):
    """One physical car."""

    name: str
    can: CanBusConfig = CanBusConfig()
    gnss: GnssConfig
    camera: CameraConfig = CameraConfig()
    perception: PerceptionConfig = PerceptionConfig()
    detector: DetectorConfig = DetectorConfig()
    imu: ImuConfig = ImuConfig()
    magnetometer: MagnetometerConfig = MagnetometerConfig()

    @model_validator(mode="after")
    def _zed_imu_needs_the_zed(self) -> "CarFile":
        if self.imu.source == "zed" and self.camera.source != "zed":
            raise ValueError(f"imu.source zed needs camera.source zed, not "
                             f"{self.camera.source!r}")
        return self

    def overlay(self, camera_group: str | None = None) -> dict[str, Any]:
        """The graph values this car sets (merged over ``overlays/car.yaml``). The ZED's IMU is
        read through the camera node: its node joins ``camera_group`` (ValueError if the graph
        has no camera)."""
        c, g, cam, imu, mag = self.can, self.gnss, self.camera, self.imu, self.magnetometer
        imu_params = {"mounting_rpy_deg": list(imu.mounting_rpy_deg), "calib_s": imu.calib_s,
                      "mag_hard_iron_ut": list(mag.hard_iron_ut),
                      "mag_soft_iron": [list(r) for r in mag.soft_iron],
                      "declination_deg": mag.declination_deg}
        imu_node: dict[str, Any] = {"params": imu_params}
        if imu.source == "zed":
            if camera_group is None:
                raise ValueError("imu.source zed: the ZED's IMU is read through the camera "
                                 "node, and this mission has none (use pcan_gps)")
            imu_params["zed_serial"] = cam.serial
            # the camera's actor also runs the detector: its heartbeat may wait a frame's work
            imu_node.update(kind="zed_imu", group=camera_group, inputs={"can_rx": None},
                            heartbeat_timeout_s=0.2)
        return {"nodes": {
            "can_gateway": {"params": {"interface": c.interface, "channel": c.channel,
                                       "bitrate": c.bitrate, **({"udp_port": c.udp_port}
                                                                if c.udp_port else {})}},
            "gnss": {"params": {"port": g.port, "baud": g.baud}},
            "ekf": {"params": {"antenna_xy_m": list(g.antenna_xy_m)}},
            "camera": {"params": {"source": cam.source, "camera": cam.calibration,
                                  "zed_serial": cam.serial, "zed_resolution": cam.resolution,
                                  "zed_fps": cam.fps, "zed_depth_mode": cam.depth_mode}},
            "detector": {"params": {"input_w": self.detector.input_w,
                                    "input_h": self.detector.input_h}},
            "cone_link": {"params": {"port": self.perception.cone_link_port}},
            "imu": imu_node,
        }}


def car_path(name_or_path: str | Path) -> Path:
    """``cars/<name>.yaml`` on the config search path, or a path as given."""
    return named_config("cars", name_or_path)


def load_car(name_or_path: str | Path = DEFAULT_CAR) -> tuple[CarFile, Path]:
    """The car file and its path; ConfigError with one line per problem, naming the file and
    the field (``gnss.port: Field required``)."""
    path = car_path(name_or_path)
    if not path.is_file():
        raise ConfigError([f"car file not found: {path} (--car takes a name under cars/ or a "
                           "path)"])
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise ConfigError([f"{path}: not a YAML file ({getattr(e, 'problem', e)})"]) from None
    try:
        return CarFile.model_validate(data if data is not None else {}), path
    except ValidationError as e:
        raise ConfigError([f"{path}: " + (f"field '{'.'.join(map(str, err['loc']))}': "
                                           if err["loc"] else "")
                           + err["msg"].removeprefix("Value error, ")
                           for err in e.errors()]) from None
