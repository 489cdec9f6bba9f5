"""Polling for tests that wait on another thread, process or socket."""

import time


def wait_until(pred, timeout: float = 3.0) -> bool:
    """Poll ``pred()`` every 10 ms for up to ``timeout`` seconds; its last value."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()
