"""The codec's precomputed packers against cantools, the reference they are built from: byte for
byte on random values over every message (integers, fractions that round either way, the range
limits and just past them), decoded values identical on random payloads, and the same errors
where cantools refuses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsactors.hw.adsdv_codec import (
    _LAYOUTS,
    AI2VCU_TYPES,
    VCU2AI_TYPES,
    AdsDvCodec,
    CodecError,
    EncodeError,
    Vcu2AiSteer,
    _packer,
)
from fsactors.messages import CanFrame

CODECS = {"AI": AdsDvCodec("AI"), "VCU": AdsDvCodec("VCU")}
DB = CODECS["AI"].db
TYPES = AI2VCU_TYPES + VCU2AI_TYPES
NAMES = [cls.NAME for cls in TYPES]


def _sender(name: str) -> AdsDvCodec:
    return CODECS["AI" if name.startswith("AI2VCU") else "VCU"]


def _values(sig, rng: np.random.Generator, n: int) -> list:
    """Physical values for ``sig``: random raw steps, off-grid fractions, the limits, ± the
    cantools tolerance around them, and a little beyond (rejected)."""
    lo, hi, sc = sig.minimum, sig.maximum, sig.scale
    tol = abs(sc) * 1e-6
    out: list = [lo, hi, lo - 0.5 * tol, hi + 0.5 * tol, lo - 2 * tol, hi + 2 * tol, 0, 0.0, -0.0]
    raw = rng.integers(round(lo / sc), round(hi / sc) + 1, n)
    out += [int(r) * sc for r in raw]
    out += [float(x) for x in rng.uniform(lo - sc, hi + sc, n)]
    out += [(int(r) + 0.5) * sc for r in raw[: n // 4]]  # ties: banker's rounding either way
    out += [int(r) for r in rng.integers(int(lo) - 2, int(hi) + 3, n // 4)]
    out += [bool(b) for b in rng.integers(0, 2, 4)]
    return out


@pytest.mark.parametrize("name", NAMES)
def test_every_project_message_has_a_packer(name):
    assert _packer(DB.get_message_by_name(name)) is not None
    assert name in _sender(name)._pack_by_name


@pytest.mark.parametrize("name", NAMES)
def test_packed_bytes_equal_cantools(name):
    m = DB.get_message_by_name(name)
    codec = _sender(name)
    rng = np.random.default_rng(sum(map(ord, name)))
    per_sig = {s.name: _values(s, rng, 200) for s in m.signals}
    n = max(map(len, per_sig.values()))
    checked = rejected = fast = 0
    for k in range(3 * n):
        signals = {s: (v[k] if k < len(v) else v[int(rng.integers(len(v)))])
                   for s, v in per_sig.items()}
        try:
            ref = m.encode(signals, strict=True)
        except Exception as e:  # noqa: BLE001 - whatever cantools raises, the codec must refuse
            with pytest.raises(EncodeError) as info:
                codec.encode_signals(name, signals)
            assert str(e) in str(info.value)
            rejected += 1
            continue
        frame = codec.encode_signals(name, signals, stamp=1.5)
        assert frame.data == ref, signals
        assert frame.arbitration_id == m.frame_id and frame.timestamp == 1.5
        packer = codec._pack_by_name[name]
        direct = packer.pack([signals[s[0]] for s in packer.sigs])
        assert direct in (None, ref)  # None: out of range but in a value table, cantools encodes
        fast += direct is not None
        checked += 1
    assert checked > 150 and rejected > 0 and fast > 0.5 * checked


@pytest.mark.parametrize("name", NAMES)
def test_unpacked_values_equal_cantools(name):
    m = DB.get_message_by_name(name)
    p = _packer(m)
    rng = np.random.default_rng(7 + sum(map(ord, name)))
    payloads = [bytes(rng.integers(0, 256, m.length, dtype=np.uint8)) for _ in range(500)]
    payloads += [b"\x00" * m.length, b"\xff" * m.length, b"\x80" * m.length, b"\x7f" * m.length]
    for data in payloads:
        ref = m.decode(data, decode_choices=False, scaling=True)
        got = p.unpack(data)
        want = [ref[s[0]] for s in p.sigs]
        assert [(type(g), g) for g in got] == [(type(w), w) for w in want], data.hex()


@pytest.mark.parametrize("cls", TYPES, ids=NAMES)
def test_typed_decode_matches_cantools_path(cls):
    """decode() through the packer and through cantools (packers removed) agree, errors too."""
    name = cls.NAME
    m = DB.get_message_by_name(name)
    fast = AdsDvCodec("VCU")
    slow = AdsDvCodec("VCU")
    slow._packers, slow._pack_by_name = {}, {}
    rng = np.random.default_rng(11 + sum(map(ord, name)))
    for _ in range(400):
        frame = CanFrame(m.frame_id, bytes(rng.integers(0, 256, m.length, dtype=np.uint8)))
        outcome = []
        for codec in (fast, slow):
            try:
                outcome.append(("ok", codec.decode(frame)))
            except CodecError as e:
                outcome.append((type(e), str(e)))
        assert outcome[0] == outcome[1]


@pytest.mark.parametrize("cls", TYPES, ids=NAMES)
def test_typed_encode_matches_cantools_path(cls):
    """encode() of typed messages with random field values: packer and cantools agree (bytes, or
    the same error), and the frame decodes back."""
    name = cls.NAME
    fast = _sender(name)
    slow = AdsDvCodec(fast.role)
    slow._packers, slow._pack_by_name = {}, {}
    m = DB.get_message_by_name(name)
    rng = np.random.default_rng(5 + sum(map(ord, name)))
    fields = _LAYOUTS[name].fields
    per = {f: _values(m.get_signal_by_name(sig), rng, 60) for f, sig, _ in fields}
    for k in range(300):
        kw = {}
        for f, _, tp in fields:
            v = per[f][k % len(per[f])] if k < 150 else per[f][int(rng.integers(len(per[f])))]
            kw[f] = v if tp is float else int(v)
        if k % 50 == 7:
            kw[fields[0][0]] = math.nan if fields[0][2] is float else kw[fields[0][0]]
        msg = cls(**kw)
        outcome = []
        for codec in (fast, slow):
            try:
                outcome.append(codec.encode(msg, 0.25).data)
            except CodecError as e:
                outcome.append((type(e), str(e)))
        assert outcome[0] == outcome[1], kw
        if isinstance(outcome[0], bytes):
            back = []
            for codec in (fast, slow):
                try:
                    back.append(codec.decode(CanFrame(m.frame_id, outcome[0])))
                except CodecError as e:  # e.g. an enumeration value without a member
                    back.append((type(e), str(e)))
            assert back[0] == back[1]


def test_non_numeric_or_incomplete_signals_still_go_through_cantools():
    vcu = CODECS["VCU"]
    ok = {"ANGLE": 1.0, "ANGLE_MAX": 21.0, "ANGLE_REQUEST": -2.5}
    assert vcu.encode_signals("VCU2AI_Steer", ok).data == DB.get_message_by_name(
        "VCU2AI_Steer").encode(ok, strict=True)
    with pytest.raises(EncodeError):
        vcu.encode_signals("VCU2AI_Steer", {"ANGLE": 1.0, "ANGLE_MAX": 21.0})
    with pytest.raises(EncodeError):
        vcu.encode_signals("VCU2AI_Steer", {**ok, "EXTRA": 0.0})
    with pytest.raises(EncodeError):
        vcu.encode(Vcu2AiSteer(angle_deg=31.0))
    with pytest.raises(EncodeError):
        vcu.encode(Vcu2AiSteer(angle_deg=math.inf))
