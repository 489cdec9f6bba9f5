"""The clocks of a run's computers against the driver's, NTP-style.

On the wall clock every host takes the run time from its own ``time.time()`` minus the run's
zero, so two computers whose system clocks differ stamp the same instant differently (the EKF
fuses a GNSS fix from one computer with the IMU of the other). The clocks are kept together by
chrony (NTP; ~0.1 ms on a wired LAN) or linuxptp (PTP; µs with hardware timestamps); this check
only measures and refuses.

A sample is one round trip to a probe actor pinned on the node: the driver reads its clock
before (t0) and after (t3), the probe in between (t1). With symmetric delays the offset is
``t1 - (t0 + t3) / 2``; its error is at most half the round trip, so of several samples the one
with the shortest round trip is kept.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

SAMPLES = 8
DEFAULT_BOUND_MS = 5.0


@dataclass(frozen=True)
class ClockSample:
    """One round trip: local send ``t0``, remote reading ``t1``, local receive ``t3`` (s)."""

    t0: float
    t1: float
    t3: float

    @property
    def rtt_s(self) -> float:
        return self.t3 - self.t0

    @property
    def offset_s(self) -> float:
        """Remote clock minus local clock (s)."""
        return self.t1 - 0.5 * (self.t0 + self.t3)


def sample(remote_now: Callable[[], float], local_now: Callable[[], float] = time.time
           ) -> ClockSample:
    t0 = local_now()
    t1 = remote_now()
    return ClockSample(t0, t1, local_now())


def best(samples: list[ClockSample]) -> ClockSample:
    """The sample with the shortest round trip (the tightest bound on the offset)."""
    return min(samples, key=lambda s: s.rtt_s)


def node_clock(samples: list[ClockSample]) -> dict[str, float]:
    """``offset_ms`` (remote - local) and ``rtt_ms`` of the best sample, and how many."""
    b = best(samples)
    return {"offset_ms": round(b.offset_s * 1e3, 3), "rtt_ms": round(b.rtt_s * 1e3, 3),
            "samples": len(samples)}


def clock_problems(nodes: dict[str, dict[str, Any]], bound_ms: float) -> list[str]:
    """One line per node whose clock is off by more than ``bound_ms`` or could not be read
    (``clock`` None)."""
    out = []
    for nid, n in nodes.items():
        c, where = n["clock"], f"node {n.get('ip', nid)} ({nid[:8]})"
        if c is None:
            out.append(f"the clock of {where} could not be read ({n.get('error', 'no answer')})")
        elif abs(c["offset_ms"]) > bound_ms:
            out.append(f"clock of {where} is {c['offset_ms']:+.3f} ms off this computer's (bound "
                       f"{bound_ms:g} ms, round trip {c['rtt_ms']:.3f} ms): sync the computers' "
                       "clocks (chrony or linuxptp) before driving")
    return out
