"""Vehicle parameters (ADS-DV defaults), shared by the simulator, planning, control and the CAN
gateway. Loaded from ``configs/vehicles/<name>.yaml``."""

from __future__ import annotations

import math
from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, Field

VEHICLES_DIR = Path(__file__).resolve().parent.parent / "configs" / "vehicles"


class VehicleParams(BaseModel):
    """Geometry in metres, angles in radians, masses in kg, torques in N·m."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    wheelbase: float = Field(1.53, gt=0.5, lt=5.0)
    track: float = Field(1.2, gt=0.5, lt=3.0)
    cg_to_rear: float = Field(0.765, gt=0.0, lt=5.0)  # rear axle (base_link) to centre of mass
    wheel_radius: float = Field(0.2575, gt=0.1, lt=0.5)
    mass: float = Field(320.0, gt=50.0, lt=2000.0)
    steer_max: float = Field(math.radians(21.0), gt=0.0, lt=math.radians(45.0))
    steer_rate_max: float = Field(math.radians(60.0), gt=0.0, lt=math.radians(720.0))  # rad/s
    motor_ratio: float = Field(3.5, gt=0.0)  # motor rpm / wheel rpm
    motor_rpm_max: float = Field(4000.0, gt=0.0)
    axle_torque_max: float = Field(195.0, gt=0.0)  # per axle, N·m
    driven_axles: tuple[str, ...] = ("rear",)
    brake_decel_max: float = Field(8.0, gt=0.0)  # m/s² at 100 % hydraulic pressure
    ebs_decel: float = Field(9.0, gt=0.0)  # m/s², EBS mean deceleration
    drag_coeff: float = Field(0.6, ge=0.0)  # 0.5·rho·Cd·A, N/(m/s)²
    rolling_coeff: float = Field(0.015, ge=0.0)  # rolling-resistance coefficient
    lat_accel_max: float = Field(9.81, gt=0.0)  # m/s², grip limit used by planning
    accel_max: float = Field(4.0, gt=0.0)  # m/s², longitudinal acceleration used by planning
    decel_max: float = Field(6.0, gt=0.0)  # m/s², braking used by planning

    @property
    def v_max_drivetrain(self) -> float:
        """Top speed (m/s) from the motor-speed limit."""
        return self.motor_rpm_max / self.motor_ratio * 2 * math.pi / 60 * self.wheel_radius


def load_vehicle(name_or_path: str | Path = "ads-dv") -> VehicleParams:
    """Load vehicle parameters from a YAML file or a name under ``configs/vehicles``."""
    p = Path(name_or_path)
    if not p.suffix:
        p = VEHICLES_DIR / f"{name_or_path}.yaml"
    if not p.is_file():
        raise FileNotFoundError(f"vehicle file not found: {p}")
    data = yaml.safe_load(p.read_text()) or {}
    return VehicleParams(**data)
