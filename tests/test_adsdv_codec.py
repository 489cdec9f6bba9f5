"""The project DBC and codec against the official ADS-DV DBCs and hand-packed references."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fsactors.hw.adsdv_codec import (
    AI2VCU_TYPES,
    VCU2AI_TYPES,
    AdsDvCodec,
    Ai2VcuBrake,
    Ai2VcuDriveR,
    Ai2VcuStatus,
    Ai2VcuSteer,
    Direction,
    EncodeError,
    ForbiddenIdError,
    MalformedFrameError,
    UnknownFrameError,
    Vcu2AiSpeeds,
    Vcu2AiStatus,
    is_reserved,
    load_dbc,
)
from fsactors.messages import CanFrame, MissionStatusCode

REF = Path("/work/shared/reference/ads-dv")
if not REF.is_dir():
    REF = Path(__file__).resolve().parents[2] / "shared" / "reference" / "ads-dv"
DBC_2021 = REF / "ADSDV_2021_VCU_AI_interface_v2.dbc"
DBC_2026 = REF / "ADS-DV_2026_CAN1.dbc"
pytestmark = pytest.mark.skipif(not DBC_2021.is_file(), reason="official DBCs not available")

AI, VCU = AdsDvCodec("AI"), AdsDvCodec("VCU")
OURS = AI.db
NAMES = [cls.NAME for cls in AI2VCU_TYPES + VCU2AI_TYPES]


def _official_name(official_msg, sig: str) -> str | None:
    """Our signal name as spelt in an official message (the 2026 file adds ``_Nm``)."""
    for cand in (sig, sig + "_Nm"):
        if any(s.name == cand for s in official_msg.signals):
            return cand
    return None


def _sample(name: str, official, rng: np.random.Generator) -> dict[str, float]:
    """A random non-zero physical value for every signal, inside both DBCs' ranges."""
    ours, off = OURS.get_message_by_name(name), official.get_message_by_name(name)
    values = {}
    for s in ours.signals:
        o = _official_name(off, s.name)
        if o is None:
            values[s.name] = 0  # a 2026-only nibble compared against the 2021 file
            continue
        so = off.get_signal_by_name(o)
        # the 2021 file declares GO_SIGNAL [0|0], which cantools reads as "no range"
        lo = max(s.minimum, s.minimum if so.minimum is None else so.minimum) / s.scale
        hi = min(s.maximum, s.maximum if so.maximum is None else so.maximum) / s.scale
        if s.choices:  # enumerations: only defined values
            values[s.name] = int(rng.choice([k for k in s.choices if lo <= k <= hi]))
            continue
        raw = int(rng.integers(math.ceil(lo), math.floor(hi) + 1))
        values[s.name] = (raw or 1) * s.scale if s.length > 1 else 1
    return values


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("official_path", [DBC_2021, DBC_2026], ids=["2021v2", "2026"])
def test_bytes_match_the_official_dbc(name: str, official_path: Path) -> None:
    official = load_dbc(official_path, unsigned_flags=True)
    off = official.get_message_by_name(name)
    ours = OURS.get_message_by_name(name)
    assert (off.frame_id, off.length) == (ours.frame_id, ours.length)
    rng = np.random.default_rng(sum(map(ord, name + official_path.name)))
    for _ in range(20):
        values = _sample(name, official, rng)
        official_values = {}
        for s in off.signals:
            mine = next((k for k in values if _official_name(off, k) == s.name), None)
            official_values[s.name] = values[mine] if mine is not None else 0
        assert ours.encode(values, strict=True) == off.encode(official_values, strict=True)
        # round trip through the typed codec: the frame decodes to the same bytes again
        sender = AI if name.startswith("AI2VCU") else VCU
        typed = VCU.decode(CanFrame(ours.frame_id, ours.encode(values)))
        assert sender.encode(typed).data == ours.encode(values)


def test_2026_signed_flags_need_minus_one_unless_patched() -> None:
    raw = load_dbc(DBC_2026)
    status = bytes.fromhex("0160030a2c010c0f")
    assert raw.decode_message("AI2VCU_Status", status)["HANDSHAKE"] == -1
    with pytest.raises(Exception):
        raw.encode_message("AI2VCU_Status", {**_zero(raw, "AI2VCU_Status"), "HANDSHAKE": 1})
    minus = raw.encode_message("AI2VCU_Status", {**_zero(raw, "AI2VCU_Status"), "HANDSHAKE": -1},
                               strict=False)
    assert minus == AI.encode(Ai2VcuStatus(handshake=True)).data == bytes.fromhex("01" + "00" * 7)
    patched = load_dbc(DBC_2026, unsigned_flags=True)
    assert patched.decode_message("AI2VCU_Status", status)["HANDSHAKE"] == 1


def _zero(db, name: str) -> dict[str, int]:
    return {s.name: 0 for s in db.get_message_by_name(name).signals}


def test_hand_packed_references() -> None:
    assert AI.encode(Ai2VcuSteer(-12.3)).data.hex() == "85ff"
    assert AI.encode(Ai2VcuBrake(37.5, 20.0)).data.hex() == "4b28"
    assert AI.encode(Ai2VcuDriveR(150.0, 1400.0)).data.hex() == "dc057805"
    status = Ai2VcuStatus(True, False, MissionStatusCode.RUNNING, Direction.FORWARD, 3, 10, 300,
                          12, 15)
    frame = AI.encode(status, stamp=1.25)
    assert frame.arbitration_id == 0x510 and frame.timestamp == 1.25
    assert frame.data.hex() == "0160030a2c010c0f"
    official = load_dbc(DBC_2021)
    assert official.decode_message(0x510, frame.data, decode_choices=False) == {
        "HANDSHAKE": 1, "ESTOP_REQUEST": 0, "MISSION_STATUS": 2, "DIRECTION_REQUEST": 1,
        "LAP_COUNTER": 3, "CONES_COUNT_ACTUAL": 10, "CONES_COUNT_ALL": 300,
        "VEH_SPEED_ACTUAL": 12, "VEH_SPEED_DEMAND": 15,
    }
    assert VCU.decode(frame) == status


def test_typed_decode_values() -> None:
    st = VCU.decode(CanFrame(0x513, bytes.fromhex("85ff")))
    assert isinstance(st, Ai2VcuSteer) and st.steer_request_deg == pytest.approx(-12.3)
    vs = AI.decode(VCU.encode(Vcu2AiStatus(as_state=3, ai_comms_lost=True, shutdown_cause=6)))
    assert vs.as_state == 3 and vs.ai_comms_lost and vs.faults() == {"AI_COMMS_LOST"}
    assert vs.shutdown_cause == 6 and not vs.handshake
    sp = AI.decode(VCU.encode(Vcu2AiSpeeds(100, 101, 1250, 0)))
    assert (sp.fl_rpm, sp.fr_rpm, sp.rl_rpm, sp.rr_rpm) == (100, 101, 1250, 0)


@pytest.mark.parametrize("frame, error", [
    (CanFrame(0x181, bytes(8)), UnknownFrameError),  # RES: not an AI/VCU message
    (CanFrame(0x7FF, b""), UnknownFrameError),
    (CanFrame(0x513, b"\x85"), MalformedFrameError),  # short
    (CanFrame(0x513, b"\x85\xff\x00"), MalformedFrameError),  # long
    (CanFrame(0x520, bytes.fromhex("0000070000000000")), MalformedFrameError),  # AS_STATE 7
    (CanFrame(0x520, bytes.fromhex("0000800000000000")), MalformedFrameError),  # AMI 8
    (CanFrame(0x525, bytes.fromhex("ffff000000000000")), MalformedFrameError),  # 65535 rpm
    (CanFrame(0x513, bytes.fromhex("ff7f")), MalformedFrameError),  # +3276.7 deg
    (CanFrame(0x510, bytes.fromhex("00c0000000000000")), MalformedFrameError),  # DIRECTION 3
    (CanFrame(0x514, bytes.fromhex("ff00")), MalformedFrameError),  # 127.5 %
    (CanFrame(0x514, bytes(2), is_error_frame=True), MalformedFrameError),
])
def test_bad_frames_raise_a_specific_error(frame: CanFrame, error: type) -> None:
    with pytest.raises(error):
        AI.decode(frame)


def test_encode_refuses_what_this_side_may_not_send() -> None:
    with pytest.raises(ForbiddenIdError):
        AI.encode(Vcu2AiStatus())
    with pytest.raises(ForbiddenIdError):
        VCU.encode(Ai2VcuSteer(1.0))
    with pytest.raises(ForbiddenIdError):
        AI.encode_signals("VCU_STATUS", {})
    for fid in (0x000, 0x080, 0x084, 0x120, 0x181, 0x301, 0x41F, 0x4FF, 0x600, 0x640, 0x705):
        assert is_reserved(fid) and not AI.may_send(fid)
    for fid in (0x510, 0x511, 0x512, 0x513, 0x514):
        assert not is_reserved(fid) and AI.may_send(fid) and not VCU.may_send(fid)
    assert not is_reserved(0x500) and not is_reserved(0x641) and not AI.may_send(0x520)


@pytest.mark.parametrize("msg", [
    Ai2VcuSteer(float("nan")), Ai2VcuSteer(35.0), Ai2VcuBrake(101.0, 0.0),
    Ai2VcuDriveR(-1.0, 0.0), Ai2VcuDriveR(10.0, 4001.0), Ai2VcuStatus(lap_counter=16),
])
def test_encode_rejects_bad_values(msg) -> None:
    with pytest.raises(EncodeError):
        AI.encode(msg)
