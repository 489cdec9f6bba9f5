"""The codec's caches of what it encoded and decoded lately: a repeated message gives the same
frame data at its own stamp, a repeated frame the same message, errors are raised every time
and never remembered, and a full cache starts again."""

from __future__ import annotations

import pytest

from fsactors.hw import adsdv_codec
from fsactors.hw.adsdv_codec import (AdsDvCodec, EncodeError, MalformedFrameError,
                                     Vcu2AiSpeeds, Vcu2AiStatus)
from fsactors.messages import CanFrame


def test_a_repeated_message_encodes_to_the_same_data_at_its_own_stamp():
    fresh, cached = AdsDvCodec("VCU"), AdsDvCodec("VCU")
    msg = Vcu2AiStatus(handshake=True, as_state=3, go_signal=True)
    first = cached.encode(msg, 1.0)
    again = cached.encode(Vcu2AiStatus(handshake=True, as_state=3, go_signal=True), 2.5)
    assert again == CanFrame(first.arbitration_id, first.data, timestamp=2.5)
    assert again.data == fresh.encode(msg, 2.5).data
    # an equal-valued message of another type is another frame
    other = cached.encode(Vcu2AiSpeeds(0, 0, 0, 0), 2.5)
    assert other.arbitration_id != first.arbitration_id


def test_a_repeated_frame_decodes_to_an_equal_message():
    codec = AdsDvCodec("AI")
    frame = AdsDvCodec("VCU").encode(Vcu2AiSpeeds(100, 101, 102, 103), 0.0)
    assert codec.decode(frame) == codec.decode(CanFrame(frame.arbitration_id, bytes(frame.data),
                                                        timestamp=9.0)) \
        == Vcu2AiSpeeds(100, 101, 102, 103)
    # the same bytes as a bytearray (python-can's frames) hit the same entry
    assert codec.decode(CanFrame(frame.arbitration_id, bytearray(frame.data))) \
        == Vcu2AiSpeeds(100, 101, 102, 103)


def test_errors_are_raised_every_time_and_not_remembered():
    vcu, ai = AdsDvCodec("VCU"), AdsDvCodec("AI")
    good = vcu.encode(Vcu2AiSpeeds(1, 2, 3, 4), 0.0)
    short = CanFrame(good.arbitration_id, good.data[:-1])
    for _ in range(2):
        with pytest.raises(MalformedFrameError):
            ai.decode(short)
        with pytest.raises(MalformedFrameError):  # an error frame never comes from the cache
            ai.decode(CanFrame(good.arbitration_id, good.data, is_error_frame=True))
        with pytest.raises(EncodeError):
            vcu.encode(Vcu2AiSpeeds(1e9, 0, 0, 0), 0.0)
        with pytest.raises(EncodeError):  # an unhashable field: the encoder says why
            vcu.encode(Vcu2AiSpeeds([1], 0, 0, 0), 0.0)
    assert ai.decode(good) == Vcu2AiSpeeds(1, 2, 3, 4)


def test_a_full_cache_starts_again(monkeypatch):
    monkeypatch.setattr(adsdv_codec, "CODEC_CACHE", 4)
    vcu, ai = AdsDvCodec("VCU"), AdsDvCodec("AI")
    for k in range(10):
        msg = Vcu2AiSpeeds(k, 0, 0, 0)
        assert ai.decode(vcu.encode(msg, 0.0)) == msg
        assert len(vcu._encoded) <= 4 and len(ai._decoded) <= 4
