"""ADS-DV AI<->VCU CAN codec: typed messages over the project DBC (``ads_dv.dbc``, cantools).

Every message of the interface (AI2VCU 0x510-0x514, VCU2AI 0x520-0x526) has a frozen dataclass
whose fields are the DBC signals in their physical units (N·m, rpm, %, deg, km/h as the field
names say; flags as ``bool``). An :class:`AdsDvCodec` is built for one side of the bus
(``role="AI"`` or ``"VCU"``) and only encodes what that side sends; the AI side never encodes a
reserved ID. Decoding raises :class:`UnknownFrameError` for IDs outside the interface and
:class:`MalformedFrameError` for a wrong DLC or a value outside its signal's range; the caller
counts them.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import cantools

from fsactors.messages import Ami, CanFrame, MissionStatusCode

DBC_PATH = Path(__file__).with_name("ads_dv.dbc")

# IDs the AI must never transmit (ADS-DV Software Interface Specification), inclusive ranges.
RESERVED_ID_RANGES: tuple[tuple[int, int], ...] = (
    (0x000, 0x000), (0x080, 0x084), (0x120, 0x124), (0x181, 0x184), (0x284, 0x284),
    (0x301, 0x301), (0x410, 0x41F), (0x450, 0x470), (0x4E2, 0x4E2), (0x4FD, 0x4FF),
    (0x550, 0x550), (0x581, 0x584), (0x600, 0x640), (0x650, 0x660), (0x700, 0x705),
)


class CodecError(ValueError):
    """Base of the codec's errors."""


class UnknownFrameError(CodecError):
    """The frame ID is not part of the AI<->VCU interface."""


class MalformedFrameError(CodecError):
    """Known ID but wrong DLC, or a signal value outside its declared range or enumeration."""


class EncodeError(CodecError):
    """A value cannot be encoded (NaN, out of range)."""


class ForbiddenIdError(EncodeError):
    """This side may not transmit the ID (reserved, or sent by the other side)."""


def is_reserved(frame_id: int) -> bool:
    """True if ``frame_id`` is in the ADS-DV reserved ranges (never sent by the AI)."""
    return any(lo <= frame_id <= hi for lo, hi in RESERVED_ID_RANGES)


class Direction(enum.IntEnum):
    """AI2VCU_Status.DIRECTION_REQUEST."""

    NEUTRAL = 0
    FORWARD = 1
    REVERSE = 2


class EbsStatus(enum.IntEnum):
    """VCU2AI_Brake.STATUS_EBS values (0 = not reported yet)."""

    UNKNOWN = 0
    UNAVAILABLE = 1
    ARMED = 2
    TRIGGERED = 3


def _sig(name: str, default: Any = 0.0) -> Any:
    """A dataclass field mapped to the DBC signal ``name``."""
    return field(default=default, metadata={"signal": name})


# --- AI -> VCU ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ai2VcuStatus:
    NAME: ClassVar[str] = "AI2VCU_Status"
    handshake: bool = _sig("HANDSHAKE", False)
    estop_request: bool = _sig("ESTOP_REQUEST", False)
    mission_status: MissionStatusCode = _sig("MISSION_STATUS", MissionStatusCode.NOT_SELECTED)
    direction_request: Direction = _sig("DIRECTION_REQUEST", Direction.NEUTRAL)
    lap_counter: int = _sig("LAP_COUNTER", 0)
    cones_count_actual: int = _sig("CONES_COUNT_ACTUAL", 0)
    cones_count_all: int = _sig("CONES_COUNT_ALL", 0)
    veh_speed_actual_kmh: int = _sig("VEH_SPEED_ACTUAL", 0)
    veh_speed_demand_kmh: int = _sig("VEH_SPEED_DEMAND", 0)


@dataclass(frozen=True)
class Ai2VcuDriveF:
    NAME: ClassVar[str] = "AI2VCU_Drive_F"
    axle_trq_request_nm: float = _sig("FRONT_AXLE_TRQ_REQUEST")
    motor_speed_max_rpm: float = _sig("FRONT_MOTOR_SPEED_MAX")


@dataclass(frozen=True)
class Ai2VcuDriveR:
    NAME: ClassVar[str] = "AI2VCU_Drive_R"
    axle_trq_request_nm: float = _sig("REAR_AXLE_TRQ_REQUEST")
    motor_speed_max_rpm: float = _sig("REAR_MOTOR_SPEED_MAX")


@dataclass(frozen=True)
class Ai2VcuSteer:
    NAME: ClassVar[str] = "AI2VCU_Steer"
    steer_request_deg: float = _sig("STEER_REQUEST")  # bicycle-model angle, + left


@dataclass(frozen=True)
class Ai2VcuBrake:
    NAME: ClassVar[str] = "AI2VCU_Brake"
    hyd_press_f_req_pct: float = _sig("HYD_PRESS_F_REQ_pct")
    hyd_press_r_req_pct: float = _sig("HYD_PRESS_R_REQ_pct")


# --- VCU -> AI ---------------------------------------------------------------------------------

# VCU2AI_Status fault flags, in bit order, with their SHUTDOWN_CAUSE codes.
FAULT_FLAGS: tuple[tuple[str, int], ...] = (
    ("AI_ESTOP_REQUEST", 1), ("HVIL_OPEN_FAULT", 2), ("HVIL_SHORT_FAULT", 3), ("EBS_FAULT", 4),
    ("OFFBOARD_CHARGER_FAULT", 5), ("AI_COMMS_LOST", 6), ("AUTONOMOUS_BRAKING_FAULT", 7),
    ("MISSION_STATUS_FAULT", 8), ("CHARGE_PROCEDURE_FAULT", 9), ("BMS_FAULT", 10),
    ("BRAKE_PLAUSIBILITY_FAULT", 11),
)


@dataclass(frozen=True)
class Vcu2AiStatus:
    NAME: ClassVar[str] = "VCU2AI_Status"
    handshake: bool = _sig("HANDSHAKE", False)
    op_state: int = _sig("OP_STATE", 0)  # 2026 vehicles only
    shutdown_request: bool = _sig("SHUTDOWN_REQUEST", False)
    as_switch_status: bool = _sig("AS_SWITCH_STATUS", False)
    ts_switch_status: bool = _sig("TS_SWITCH_STATUS", False)
    go_signal: bool = _sig("GO_SIGNAL", False)
    steering_status: int = _sig("STEERING_STATUS", 0)
    as_state: int = _sig("AS_STATE", 1)  # AsState numbering; 0 = AS_INIT (2026)
    ami_state: Ami = _sig("AMI_STATE", Ami.NOT_SELECTED)
    fault_status: bool = _sig("FAULT_STATUS", False)
    warning_status: bool = _sig("WARNING_STATUS", False)
    ts_state: int = _sig("TS_STATE", 0)  # 2026 vehicles only
    warn_batt_temp_high: bool = _sig("WARN_BATT_TEMP_HIGH", False)
    warn_batt_soc_low: bool = _sig("WARN_BATT_SOC_LOW", False)
    ebs_state: int = _sig("EBS_STATE", 0)  # 2026 vehicles only
    ai_estop_request: bool = _sig("AI_ESTOP_REQUEST", False)
    hvil_open_fault: bool = _sig("HVIL_OPEN_FAULT", False)
    hvil_short_fault: bool = _sig("HVIL_SHORT_FAULT", False)
    ebs_fault: bool = _sig("EBS_FAULT", False)
    offboard_charger_fault: bool = _sig("OFFBOARD_CHARGER_FAULT", False)
    ai_comms_lost: bool = _sig("AI_COMMS_LOST", False)
    autonomous_braking_fault: bool = _sig("AUTONOMOUS_BRAKING_FAULT", False)
    mission_status_fault: bool = _sig("MISSION_STATUS_FAULT", False)
    charge_procedure_fault: bool = _sig("CHARGE_PROCEDURE_FAULT", False)
    bms_fault: bool = _sig("BMS_FAULT", False)
    brake_plausibility_fault: bool = _sig("BRAKE_PLAUSIBILITY_FAULT", False)
    shutdown_cause: int = _sig("SHUTDOWN_CAUSE", 0)

    def faults(self) -> frozenset[str]:
        """Names (DBC spelling) of the fault flags that are set."""
        return frozenset(name for name, _ in FAULT_FLAGS if getattr(self, name.lower()))


@dataclass(frozen=True)
class Vcu2AiDriveF:
    NAME: ClassVar[str] = "VCU2AI_Drive_F"
    axle_trq_nm: float = _sig("FRONT_AXLE_TRQ")
    axle_trq_request_nm: float = _sig("FRONT_AXLE_TRQ_REQUEST")
    axle_trq_max_nm: float = _sig("FRONT_AXLE_TRQ_MAX")


@dataclass(frozen=True)
class Vcu2AiDriveR:
    NAME: ClassVar[str] = "VCU2AI_Drive_R"
    axle_trq_nm: float = _sig("REAR_AXLE_TRQ")
    axle_trq_request_nm: float = _sig("REAR_AXLE_TRQ_REQUEST")
    axle_trq_max_nm: float = _sig("REAR_AXLE_TRQ_MAX")


@dataclass(frozen=True)
class Vcu2AiSteer:
    NAME: ClassVar[str] = "VCU2AI_Steer"
    angle_deg: float = _sig("ANGLE")  # measured, bicycle model, + left
    angle_max_deg: float = _sig("ANGLE_MAX")
    angle_request_deg: float = _sig("ANGLE_REQUEST")


@dataclass(frozen=True)
class Vcu2AiBrake:
    NAME: ClassVar[str] = "VCU2AI_Brake"
    hyd_press_f_pct: float = _sig("HYD_PRESS_F_pct")
    hyd_press_f_req_pct: float = _sig("HYD_PRESS_F_REQ_pct")
    hyd_press_r_pct: float = _sig("HYD_PRESS_R_pct")
    hyd_press_r_req_pct: float = _sig("HYD_PRESS_R_REQ_pct")
    status_brk: int = _sig("STATUS_BRK", 0)
    status_ebs: EbsStatus = _sig("STATUS_EBS", EbsStatus.UNKNOWN)


@dataclass(frozen=True)
class Vcu2AiSpeeds:
    NAME: ClassVar[str] = "VCU2AI_Speeds"
    fl_rpm: float = _sig("FL_WHEEL_SPEED")  # wheel rpm
    fr_rpm: float = _sig("FR_WHEEL_SPEED")
    rl_rpm: float = _sig("RL_WHEEL_SPEED")
    rr_rpm: float = _sig("RR_WHEEL_SPEED")


@dataclass(frozen=True)
class Vcu2AiWheelCounts:
    NAME: ClassVar[str] = "VCU2AI_Wheel_counts"
    fl_pulses: int = _sig("FL_PULSE_COUNT", 0)  # raw encoder pulses, roll over at 65536
    fr_pulses: int = _sig("FR_PULSE_COUNT", 0)
    rl_pulses: int = _sig("RL_PULSE_COUNT", 0)
    rr_pulses: int = _sig("RR_PULSE_COUNT", 0)


AI2VCU_TYPES = (Ai2VcuStatus, Ai2VcuDriveF, Ai2VcuDriveR, Ai2VcuSteer, Ai2VcuBrake)
VCU2AI_TYPES = (
    Vcu2AiStatus, Vcu2AiDriveF, Vcu2AiDriveR, Vcu2AiSteer, Vcu2AiBrake, Vcu2AiSpeeds,
    Vcu2AiWheelCounts,
)
AdsDvMessage = (
    Ai2VcuStatus | Ai2VcuDriveF | Ai2VcuDriveR | Ai2VcuSteer | Ai2VcuBrake | Vcu2AiStatus
    | Vcu2AiDriveF | Vcu2AiDriveR | Vcu2AiSteer | Vcu2AiBrake | Vcu2AiSpeeds | Vcu2AiWheelCounts
)


@dataclass(frozen=True)
class _Layout:
    """How one message class maps to its signals: (field, signal, python type) per field."""

    cls: type
    fields: tuple[tuple[str, str, type], ...]


def _layout(cls: type) -> _Layout:
    hints = typing.get_type_hints(cls)
    return _Layout(cls, tuple(
        (f.name, f.metadata["signal"], hints[f.name]) for f in dataclasses.fields(cls)
    ))


_LAYOUTS = {cls.NAME: _layout(cls) for cls in AI2VCU_TYPES + VCU2AI_TYPES}


class _Packer:
    """Precomputed bit packing of one message, built from its cantools definition: for each field
    of the message's dataclass, in field order, (signal, shift, mask, sign bit, conversion, scale,
    offset, encode range). Only for what it reproduces exactly: every signal little-endian
    (Intel) and integer-valued, no multiplexing, a declared range whose raw values fit the
    signal's bits, and the dataclass naming every signal; values outside the range (an error,
    or a value-table entry) are left to cantools. cantools stays the
    reference; tests/test_adsdv_fastpath.py compares the two byte for byte."""

    IDENTITY, LINEAR, METHOD = 0, 1, 2

    def __init__(self, m: cantools.db.Message, layout: _Layout):
        self.name, self.frame_id, self.length = m.name, m.frame_id, m.length
        self.names = frozenset(sig for _, sig, _ in layout.fields)
        sigs = []
        for _, sig_name, _ in layout.fields:
            sig = m.get_signal_by_name(sig_name)
            conv = sig.conversion
            if conv.choices:  # a value table: numbers still convert as its inner conversion; a
                # value outside [min, max] (allowed if tabled) is left to cantools by pack()
                conv = getattr(conv, "_conversion", None)
            if (conv is None or conv.is_float or conv.choices or sig.minimum is None
                    or sig.maximum is None):
                raise ValueError(f"{m.name}.{sig_name}: not a plain integer signal")
            if isinstance(conv, cantools.database.conversion.IdentityConversion):
                kind = self.IDENTITY
            elif isinstance(conv, cantools.database.conversion.LinearConversion):
                kind = self.LINEAR
            elif isinstance(conv, cantools.database.conversion.LinearIntegerConversion):
                kind = self.METHOD
            else:
                raise ValueError(f"{m.name}.{sig_name}: conversion {conv!r}")
            # cantools' strict range check (Message._assert_signal_values_valid)
            lo = sig.minimum - abs(conv.scale) * 1e-6
            hi = sig.maximum + abs(conv.scale) * 1e-6
            raw = sorted((conv.numeric_scaled_to_raw(lo), conv.numeric_scaled_to_raw(hi)))
            n = sig.length
            rmin, rmax = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if sig.is_signed else (0, (1 << n) - 1)
            if not rmin <= raw[0] <= raw[1] <= rmax:
                raise ValueError(f"{m.name}.{sig_name}: range does not fit {n} bits")
            sigs.append((sig_name, sig.start, (1 << n) - 1, (1 << (n - 1)) if sig.is_signed else 0,
                         kind, conv.numeric_scaled_to_raw, conv.scale, conv.offset, lo, hi))
        if (m.is_multiplexed() or m.is_container or {s.name for s in m.signals} != self.names
                or any(s.byte_order != "little_endian" for s in m.signals)):
            raise ValueError(f"{m.name}: not a plain little-endian message")
        self.sigs = tuple(sigs)

    def pack(self, values: typing.Sequence[float]) -> bytes | None:
        """The frame data for physical ``values`` (field order), as ``Message.encode(strict=True)``
        makes it; None for a value outside its signal's range (the caller then lets cantools
        encode it or say why not)."""
        v = 0
        for x, (_, start, mask, _, kind, method, scale, offset, lo, hi) in zip(values, self.sigs):
            if not lo <= x <= hi:
                return None
            if kind == 0:
                raw = round(x)
            elif kind == 1:
                raw = round((x - offset) / scale)
            else:
                raw = method(x)
            v |= (raw & mask) << start
        return v.to_bytes(self.length, "little")

    def unpack(self, data: bytes) -> list[int | float]:
        """Physical values (field order) of ``data``, as ``Message.decode(data,
        decode_choices=False, scaling=True)`` gives them."""
        v = int.from_bytes(data, "little")
        out = []
        for _, start, mask, sign, kind, _, scale, offset, _, _ in self.sigs:
            raw = (v >> start) & mask
            if raw & sign:
                raw -= mask + 1
            out.append(raw if kind == 0 else raw * scale + offset)
        return out


def _packer(m: cantools.db.Message) -> _Packer | None:
    try:
        return _Packer(m, _LAYOUTS[m.name])
    except ValueError:
        return None


CODEC_CACHE = 1024  # entries of each of a codec's caches (emptied when full)


def _remember(cache: dict, key: Any, value: Any) -> None:
    if len(cache) >= CODEC_CACHE:
        cache.clear()
    cache[key] = value


def load_dbc(path: str | Path = DBC_PATH, *, unsigned_flags: bool = False) -> cantools.db.Database:
    """Load a DBC (latin-1, as the official files need). ``unsigned_flags`` rewrites the signed
    1-bit flags of the 2025/2026 official files (``1@1-``) as unsigned."""
    text = Path(path).read_text(encoding="latin-1")
    if unsigned_flags:
        text = text.replace("|1@1-", "|1@1+")
    return cantools.database.load_string(text, database_format="dbc")


@functools.lru_cache(maxsize=8)
def _cached_dbc(path: str) -> cantools.db.Database:
    return load_dbc(path)


def signal_range(message: str, signal: str, dbc_path: str | Path = DBC_PATH) -> tuple[float, float]:
    """The declared [minimum, maximum] of ``message.signal`` in the DBC (physical units; an
    undeclared bound is infinite). KeyError if the DBC has no such signal."""
    sig = _cached_dbc(str(Path(dbc_path).resolve())).get_message_by_name(message) \
        .get_signal_by_name(signal)
    return (-math.inf if sig.minimum is None else sig.minimum,
            math.inf if sig.maximum is None else sig.maximum)


class AdsDvCodec:
    """Encode the messages one side sends, decode the ones it receives (both directions decode).

    ``role`` is the DBC transmitter node, ``"AI"`` (the gateway) or ``"VCU"`` (the simulated VCU).
    """

    def __init__(self, role: Literal["AI", "VCU"] = "AI", dbc_path: str | Path = DBC_PATH):
        if role not in ("AI", "VCU"):
            raise ValueError(f"role must be 'AI' or 'VCU', got {role!r}")
        self.role = role
        self.db = _cached_dbc(str(Path(dbc_path).resolve()))
        self._by_id = {m.frame_id: m for m in self.db.messages if m.name in _LAYOUTS}
        self._by_name = {m.name: m for m in self._by_id.values()}
        # per ID: the class and (field, signal, type, min, max) with a tolerance for scaling
        self._checks = {}
        for fid, m in self._by_id.items():
            layout = _LAYOUTS[m.name]
            checks = []
            for f, sig_name, tp in layout.fields:
                sig = m.get_signal_by_name(sig_name)
                tol = 1e-6 * sig.scale
                lo = -math.inf if sig.minimum is None else sig.minimum - tol
                hi = math.inf if sig.maximum is None else sig.maximum + tol
                checks.append((f, sig_name, tp, lo, hi))
            self._checks[fid] = (layout.cls, tuple(checks))
        # precomputed packers for the messages they reproduce exactly (all of the project DBC)
        self._packers = {fid: p for fid, m in self._by_id.items() if (p := _packer(m)) is not None}
        self._pack_by_name = {p.name: p for p in self._packers.values()}
        self._sendable = frozenset(fid for fid in self._by_id if self.may_send(fid))
        # what was encoded and decoded lately: a bus repeats most frames unchanged every
        # period (status, limits), and messages are immutable, so the same input gives the
        # same frame data or message again
        self._encoded: dict[AdsDvMessage, tuple[int, bytes]] = {}
        self._decoded: dict[tuple[int, bytes], AdsDvMessage] = {}

    def may_send(self, frame_id: int) -> bool:
        """True if this side may transmit ``frame_id``."""
        m = self._by_id.get(frame_id)
        if m is None or self.role not in m.senders:
            return False
        return not (self.role == "AI" and is_reserved(frame_id))

    def encode_signals(self, name: str, signals: dict[str, float], stamp: float = 0.0) -> CanFrame:
        """Encode raw DBC signal values (physical units) of message ``name`` into a frame."""
        m = self._by_name.get(name)
        if m is None:
            raise ForbiddenIdError(f"{name!r} is not a message of the AI/VCU interface")
        if not self.may_send(m.frame_id):
            raise ForbiddenIdError(f"{self.role} may not transmit {name} (0x{m.frame_id:03X})")
        for k, v in signals.items():
            if not math.isfinite(v):
                raise EncodeError(f"{name}.{k} is not finite: {v!r}")
        p = self._pack_by_name.get(name)
        if p is not None and signals.keys() == p.names:
            values = [signals[sig[0]] for sig in p.sigs]
            if all(type(x) is float or type(x) is int or type(x) is bool for x in values):
                data = p.pack(values)
                if data is not None:
                    return CanFrame(arbitration_id=m.frame_id, data=data, timestamp=stamp)
        try:
            data = m.encode(signals, strict=True)
        except (cantools.database.EncodeError, ValueError, KeyError, OverflowError) as e:
            raise EncodeError(f"cannot encode {name}: {e}") from e
        return CanFrame(arbitration_id=m.frame_id, data=bytes(data), timestamp=stamp)

    def encode(self, msg: AdsDvMessage, stamp: float = 0.0) -> CanFrame:
        """Encode a typed message (physical units) into a frame stamped ``stamp`` (run clock)."""
        try:
            hit = self._encoded.get(msg)
        except TypeError:  # a field of the wrong type: _encode says which
            return self._encode(msg, stamp)
        if hit is None:
            frame = self._encode(msg, stamp)
            _remember(self._encoded, msg, (frame.arbitration_id, frame.data))
            return frame
        return CanFrame(arbitration_id=hit[0], data=hit[1], timestamp=stamp)

    def _encode(self, msg: AdsDvMessage, stamp: float) -> CanFrame:
        layout = _LAYOUTS[type(msg).NAME]
        p = self._pack_by_name.get(layout.cls.NAME)
        if p is not None and p.frame_id in self._sendable:
            try:
                values = [float(getattr(msg, f)) if tp is float else int(getattr(msg, f))
                          for f, _, tp in layout.fields]
            except (TypeError, ValueError, OverflowError) as e:
                raise EncodeError(f"cannot encode {type(msg).NAME}: {e}") from e
            data = p.pack(values)  # out of range or not finite: cantools raises below
            if data is not None:
                return CanFrame(arbitration_id=p.frame_id, data=data, timestamp=stamp)
        try:
            signals = {sig: float(getattr(msg, f)) if tp is float else int(getattr(msg, f))
                       for f, sig, tp in layout.fields}
        except (TypeError, ValueError, OverflowError) as e:
            raise EncodeError(f"cannot encode {type(msg).NAME}: {e}") from e
        return self.encode_signals(type(msg).NAME, signals, stamp)

    def decode(self, frame: CanFrame) -> AdsDvMessage:
        """Decode a frame of the interface into its typed message."""
        if frame.is_error_frame:
            return self._decode(frame)
        key = (frame.arbitration_id, bytes(frame.data))
        msg = self._decoded.get(key)
        if msg is None:
            msg = self._decode(frame)
            _remember(self._decoded, key, msg)
        return msg

    def _decode(self, frame: CanFrame) -> AdsDvMessage:
        m = self._by_id.get(frame.arbitration_id)
        if m is None:
            raise UnknownFrameError(f"ID 0x{frame.arbitration_id:03X} is not an AI/VCU message")
        if frame.is_error_frame or len(frame.data) != m.length:
            raise MalformedFrameError(
                f"{m.name}: DLC {len(frame.data)} (expected {m.length})"
                + (", error frame" if frame.is_error_frame else ""))
        cls, checks = self._checks[m.frame_id]
        p = self._packers.get(m.frame_id)
        if p is not None:
            raw = p.unpack(bytes(frame.data))
        else:
            d = m.decode(bytes(frame.data), decode_choices=False, scaling=True)
            raw = [d[c[1]] for c in checks]
        values: dict[str, Any] = {}
        for (f, sig_name, tp, lo, hi), v in zip(checks, raw):
            if not lo <= v <= hi:
                raise MalformedFrameError(f"{m.name}.{sig_name} = {v} outside [{lo}, {hi}]")
            try:
                values[f] = tp(v) if tp is float or tp is bool else tp(int(v))
            except ValueError as e:
                raise MalformedFrameError(f"{m.name}.{sig_name} = {v}: {e}") from e
        return cls(**values)
