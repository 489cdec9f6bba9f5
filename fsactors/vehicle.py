"""Vehicle parameters (ADS-DV defaults), shared by the simulator, planning, control and the CAN
gateway. Loaded from ``vehicles/<name>.yaml`` (config search path) and checked there against the ranges of
the ADS-DV DBC signals that carry them, so a file the bus cannot express fails at load (one
line naming the file and field), not at the gateway's first actuation."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import yaml
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError

from fsactors.configs import named_config



class VehicleParams(BaseModel):
    """Geometry in metres, angles in radians, masses in kg, torques in N·m."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    wheelbase: float = Field(1.53, gt=0.5, lt=5.0)
    track: float = Field(1.2, gt=0.5, lt=3.0)
    # body footprint (the referee's cone contact), a rectangle centred on the wheelbase midpoint
    length: float = Field(2.0, gt=0.5, lt=10.0)
    width: float = Field(1.4, gt=0.5, lt=3.0)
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


# Vehicle fields that travel in ADS-DV frames (the AI's requests; the simulated VCU's limits):
# (factor from the field's unit to the signals', the (message, signal)s that carry it).
DBC_SIGNALS: dict[str, tuple[float, tuple[tuple[str, str], ...]]] = {
    "axle_torque_max": (1.0, (("AI2VCU_Drive_F", "FRONT_AXLE_TRQ_REQUEST"),
                              ("AI2VCU_Drive_R", "REAR_AXLE_TRQ_REQUEST"),
                              ("VCU2AI_Drive_F", "FRONT_AXLE_TRQ_MAX"),
                              ("VCU2AI_Drive_R", "REAR_AXLE_TRQ_MAX"))),
    "motor_rpm_max": (1.0, (("AI2VCU_Drive_F", "FRONT_MOTOR_SPEED_MAX"),
                            ("AI2VCU_Drive_R", "REAR_MOTOR_SPEED_MAX"))),
    "steer_max": (180.0 / math.pi, (("AI2VCU_Steer", "STEER_REQUEST"),
                                    ("VCU2AI_Steer", "ANGLE_MAX"))),
}


class VehicleFileError(ValueError):
    """A vehicle file that cannot be used: missing, unreadable, or a field out of range."""


def dbc_problems(v: VehicleParams) -> list[str]:
    """Each field of ``v`` outside the DBC range of a signal that carries it, as one line."""
    from fsactors.hw.adsdv_codec import signal_range  # cantools only where files are checked

    problems = []
    for name, (factor, signals) in DBC_SIGNALS.items():
        value = getattr(v, name) * factor
        for message, signal in signals:
            lo, hi = signal_range(message, signal)
            if not lo <= value <= hi:
                shown = f"{getattr(v, name)}" + (f" ({value:.4g} in the DBC's unit)"
                                                 if factor != 1.0 else "")
                problems.append(f"field {name!r} = {shown} is outside [{lo:g}, {hi:g}], the "
                                f"range of {message}.{signal} in the ADS-DV DBC")
                break
    return problems


def load_vehicle(name_or_path: str | Path = "ads-dv") -> VehicleParams:
    """Load vehicle parameters from a YAML file or a name under ``vehicles/`` on the config
    search path (:mod:`fsactors.configs`); a file
    that cannot be used raises :class:`VehicleFileError` naming it and the field."""
    p = named_config("vehicles", name_or_path)
    if not p.is_file():
        raise VehicleFileError(f"vehicle file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise VehicleFileError(f"{p}: not a YAML file: {e}") from None
    if not isinstance(data, dict):
        raise VehicleFileError(f"{p}: top level must be a mapping")
    try:
        v = VehicleParams(**data)
    except ValidationError as e:
        err = e.errors()[0]
        field = ".".join(str(x) for x in err["loc"])
        raise VehicleFileError(f"{p}: field {field!r}: {err['msg']}") from None
    problems = dbc_problems(v)
    if problems:
        raise VehicleFileError(f"{p}: {problems[0]}")
    return v


def _loadable(ref: str) -> str:
    if ref:
        load_vehicle(ref)
    return ref


# A node parameter naming a vehicle file ("" where the node takes the ADS-DV defaults): the
# file is loaded and checked when the graph is validated, before anything starts.
VehicleRef = Annotated[str, AfterValidator(_loadable)]
