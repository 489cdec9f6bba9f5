"""SIGINT (Ctrl-C) and SIGTERM during a run: stop it cleanly instead of dying in the middle.

While the run starts, a signal aborts the start (``KeyboardInterrupt`` from wherever the main
thread is, a Ray call included; raised again every ``RETRY_S`` while the start goes on, since
one that lands where Python ignores exceptions, such as an at-fork hook, is lost). While it
drives, the first signal only asks it to stop: the driving loop sees :attr:`Interrupt.signal` at
its next step and ends, so the hosts stop, the recording closes and the report is written as on
any other end. A second signal while it still
drives (the loop stuck in a call) aborts it. While the run is being torn down, signals are
ignored: the teardown is bounded and is what removes the run's temp folders.
"""

from __future__ import annotations

import _thread
import signal
import threading
import time
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)
RETRY_S = 1.0  # s between the raises that abort a start


class Interrupt:
    """Catches SIGINT and SIGTERM for one run (main thread only; elsewhere it does nothing).
    ``phase``: ``start`` | ``drive`` | ``stop``; ``signal``: the first signal's name, None if
    none came; ``at``: when (``time.monotonic()``)."""

    def __init__(self) -> None:
        self.phase = "start"
        self.signal: str | None = None
        self.at: float | None = None
        self._previous: dict[int, Any] = {}
        self._retry: threading.Timer | None = None

    def install(self) -> None:
        """Take both signals (again: ``ray.init`` puts a SIGTERM handler of its own)."""
        if threading.current_thread() is not threading.main_thread():
            return
        for s in SIGNALS:
            old = signal.signal(s, self._on_signal)
            self._previous.setdefault(s, old)

    def restore(self) -> None:
        """The handlers from before :meth:`install`."""
        for s, old in self._previous.items():
            signal.signal(s, old)
        self._previous.clear()
        if self._retry is not None:
            self._retry.cancel()

    def _on_signal(self, signum: int, frame: Any) -> None:
        first = self.signal is None
        if first:
            self.signal = signal.Signals(signum).name
            self.at = time.monotonic()
        if self.phase == "start":
            self._retry = threading.Timer(RETRY_S, self._raise_again, (signum,))
            self._retry.daemon = True
            self._retry.start()
            raise KeyboardInterrupt(self.signal)
        if self.phase == "drive" and not first:
            raise KeyboardInterrupt(self.signal)

    def _raise_again(self, signum: int) -> None:
        if self.phase == "start" and self._previous:
            _thread.interrupt_main(signum)  # this handler again, in the main thread

    def __enter__(self) -> "Interrupt":
        self.install()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.restore()
