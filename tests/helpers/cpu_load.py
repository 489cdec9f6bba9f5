"""A CPU-bound load beside a test: processes spinning at normal priority (issue 28's load: what
the camera SDK and the detector are to the control path on the car)."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
from collections.abc import Iterator


def _spin() -> None:
    while True:
        pass


@contextlib.contextmanager
def cpu_load(processes: int = 2) -> Iterator[list[int]]:
    """``processes`` spinning processes for the duration of the block; yields their pids."""
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_spin, daemon=True) for _ in range(processes)]
    for p in procs:
        p.start()
    try:
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.join(5)
