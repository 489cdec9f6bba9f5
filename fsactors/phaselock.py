"""A periodic deadline that locks its phase to a trigger stream (the wall clock's timers).

On the wall clock a timer with a phase of its own waits up to a period for data that has
already arrived: a controller at 100 Hz beside a simulator (or IMU) at 100 Hz adds 0-10 ms of
latency, the CAN gateway's TX period the same again, and the VCU sees a command one or two
periods after the lockstep run's. :class:`PhaseLock` fires when a trigger (new data) comes,
so the period follows the data, and on its deadline when none does:

- a trigger fires at once if at least ``EARLY`` of a period has passed since the last firing,
  else as soon as that much has passed (data arriving in bursts still fires once per period);
- after a triggered firing the deadline is ``LATE`` of a period later: a trigger a little late
  (jitter up to ``LATE - 1`` of a period) still fires, the deadline does not get in first;
- without triggers the deadline keeps the nominal period (absolute deadlines; after a stall
  it skips the missed periods and does not burst).

A stream that arrives just after each deadline is caught within a few periods: its pending
trigger fires ``EARLY`` of a period after the deadline's firing, which moves the phase towards
the data by ``1 - EARLY`` of a period each time.
"""

from __future__ import annotations

EARLY = 0.75  # of a period: the least time between two firings
LATE = 1.25  # of a period: the deadline after a triggered firing


class PhaseLock:
    """One periodic deadline of ``period_s`` (s) on any monotonic clock, first due at ``t0``."""

    __slots__ = ("period_s", "deadline", "earliest", "pending", "triggered_fires", "timer_fires")

    def __init__(self, period_s: float, t0: float):
        if not period_s > 0.0:
            raise ValueError(f"period must be > 0 s, got {period_s!r}")
        self.period_s = period_s
        self.triggered_fires = 0
        self.timer_fires = 0
        self.reset(t0)

    def reset(self, t0: float) -> None:
        """Due at ``t0``, no trigger pending (a node that becomes active)."""
        self.deadline = t0
        self.earliest = t0
        self.pending = False

    def trigger(self) -> None:
        """New data came: fire as soon as :meth:`due` allows."""
        self.pending = True

    def due(self, now: float) -> bool:
        """Whether to fire at ``now``."""
        return now + 1e-9 >= self.deadline or (self.pending and now + 1e-9 >= self.earliest)

    def next_wake(self) -> float:
        """When it is due next if nothing else comes (for a loop's wait)."""
        return min(self.deadline, self.earliest) if self.pending else self.deadline

    def fired(self, now: float) -> bool:
        """It fired at ``now``: schedule the next firing. True if a trigger made it fire."""
        triggered = self.pending and now + 1e-9 >= self.earliest
        self.pending = False
        self.earliest = now + EARLY * self.period_s
        if triggered:
            self.triggered_fires += 1
            self.deadline = now + LATE * self.period_s
        else:
            self.timer_fires += 1
            self.deadline += self.period_s
            if self.deadline <= now + 1e-9:
                self.deadline = now + self.period_s
        return triggered
