"""A node whose timer spins (a bug a real-time host must survive): from ``spin_at_s`` on the run
clock it busy-loops until its thread has been dropped to normal priority, or ``spin_max_s``."""

from __future__ import annotations

import os
import time

from pydantic import Field

from fsactors.actors import Node, Params


class SpinParams(Params):
    spin_at_s: float = Field(0.2, ge=0.0)
    spin_max_s: float = Field(1.5, gt=0.0, le=5.0)


class Spin(Node):
    kind = "spin"
    Params = SpinParams
    timer_hz = 100.0

    def on_configure(self) -> None:
        self.ticks = 0
        self.spun_s = 0.0

    def on_timer(self, now: float) -> None:
        self.ticks += 1
        if self.spun_s or now < self.params.spin_at_s:
            return
        t0 = time.monotonic()
        while time.monotonic() - t0 < self.params.spin_max_s \
                and os.sched_getscheduler(0) & 0xFF != os.SCHED_OTHER:
            pass
        self.spun_s = time.monotonic() - t0
