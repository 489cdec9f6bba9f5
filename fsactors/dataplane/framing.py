"""The data plane's frames and the runtime's wire messages.

Wire messages: a list of parts ``[kind, ...]`` with kind ``R`` a host's batch for another host,
records ``D`` data (topic, step, message) and ``E`` end of a node's step (node, step) in the
order they were made; ``B`` a host's batch for the driver, (topic, step, payload)*; ``T`` ticks
(step, t)*; ``K`` steps done (host, pickled [(step, info)], then what the host sends the driver
of them, (topic, step, payload)* as in ``B``); ``M`` a host's MCAP records
(summary, records); ``C`` control (pickled dict). The parts travel as *one* frame
(:func:`pack_parts`: a count, the lengths, then the parts), because libzmq and pyzmq cost a few
microseconds per frame of a multipart message (bench/README.md, data plane).
"""

from __future__ import annotations

import struct

_STEP = struct.Struct("<q")
_TICK = struct.Struct("<qd")
_COUNT = struct.Struct("<I")


def pack_parts(parts: list[bytes], prefix: bytes = b"") -> bytes:
    """``parts`` as one frame: little-endian uint32 count, uint32 lengths, then the parts
    (after ``prefix``, which is not part of the frame)."""
    n = len(parts)
    return b"".join([prefix, struct.pack(f"<I{n}I", n, *map(len, parts)), *parts])


def unpack_parts(frame: bytes, start: int = 0) -> list[bytes]:
    """The parts of the :func:`pack_parts` frame at ``frame[start:]`` (ValueError if it is not
    one)."""
    try:
        (n,) = _COUNT.unpack_from(frame, start)
        lens = struct.unpack_from(f"<{n}I", frame, start + 4)
    except struct.error as e:
        raise ValueError(f"not a data-plane frame ({len(frame) - start} bytes): {e}") from None
    out, i = [], start + 4 + 4 * n
    for k in lens:
        out.append(frame[i:i + k])
        i += k
    if i != len(frame):
        raise ValueError(f"data-plane frame of {len(frame) - start} bytes holds {i - start}")
    return out


def pack_step(step: int) -> bytes:
    return _STEP.pack(step)


def unpack_step(b: bytes) -> int:
    return _STEP.unpack(b)[0]


def pack_tick(step: int, t: float) -> bytes:
    return _TICK.pack(step, t)


def unpack_tick(b: bytes) -> tuple[int, float]:
    return _TICK.unpack(b)
