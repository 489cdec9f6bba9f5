"""GNSS node: receiver bytes → :class:`GnssFix` in the map frame.

``source="dataplane"``: bytes arrive on the ``serial`` input (the simulator's receiver, in
lockstep); each fix keeps the chunk's stamp and trace. ``source="serial"``: the node opens the
receiver on ``port``/``baud`` with :class:`SerialGnss` (a relative ``port`` is under the run
directory, e.g. the simulator's pty) and emits on its timer; a fix is stamped with its arrival
time on the run clock less the receiver's output ``latency_s`` and starts the trace
``((node name, stamp),)``. ``configure_receiver``: the u-blox receiver is set to NAV-PVT at
``nav_rate_hz`` on every open (the car overlay turns it on).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Literal

from pydantic import Field

from fsactors.actors.base import Input, Node, Params, replace
from fsactors.hw.gnss import GnssParser, SerialGnss, receiver_config
from fsactors.messages import FixType, GnssFix, SerialChunk, merge_traces


class GnssParams(Params):
    source: Literal["dataplane", "serial"] = "dataplane"
    port: str = "/dev/ttyACM0"
    baud: int = Field(115200, ge=4800, le=921600)
    rate_hz: float = Field(50.0, gt=0.0, le=1000.0)  # serial mode: how often fixes are emitted
    ref_lat_deg: float | None = Field(None, ge=-90.0, le=90.0)  # map origin; None: first fix
    ref_lon_deg: float | None = Field(None, ge=-180.0, le=180.0)
    ref_alt_m: float | None = Field(None, ge=-500.0, le=9000.0)
    reconnect_backoff_s: float = Field(0.1, gt=0.0, le=10.0)
    reconnect_backoff_max_s: float = Field(2.0, gt=0.0, le=60.0)
    latency_s: float = Field(0.0, ge=0.0, le=1.0)  # serial mode: measurement epoch → output, s
    # serial mode: configure the u-blox receiver on every open (NAV-PVT at nav_rate_hz)
    configure_receiver: bool = False
    nav_rate_hz: float = Field(10.0, ge=0.1, le=25.0)


class GnssNode(Node):
    kind = "gnss"
    Params = GnssParams
    inputs = {"serial": Input(SerialChunk, required=False, doc="receiver bytes (dataplane)")}
    outputs = {"fix": GnssFix}

    @classmethod
    def period_s(cls, params: GnssParams) -> float | None:  # type: ignore[override]
        """The timer runs only when reading a serial port."""
        return 1.0 / params.rate_hz if params.source == "serial" else None

    def on_configure(self) -> None:
        p = self.params
        self.parser = GnssParser(p.ref_lat_deg, p.ref_lon_deg, p.ref_alt_m, sensor=self.name)
        self.reader: SerialGnss | None = None
        self.last_fix: GnssFix | None = None
        self.now = 0.0
        if p.source == "serial":
            port = str(Path(self.ctx.run_dir or "") / p.port)  # an absolute port stays as is
            init = receiver_config(p.nav_rate_hz) if p.configure_receiver else b""
            self.reader = SerialGnss(port, p.baud, self.parser, backoff_s=p.reconnect_backoff_s,
                                     backoff_max_s=p.reconnect_backoff_max_s, init_bytes=init)
            self.reader.start()

    def on_shutdown(self) -> None:
        if self.reader is not None:
            self.reader.stop()

    def on_input(self, port: str, msg: SerialChunk, now: float) -> None:
        self.now = now
        for fix in self.parser.feed(msg.data, msg.stamp):
            self._send(replace(fix, trace=merge_traces(msg)) if msg.trace else fix)

    def on_timer(self, now: float) -> None:
        self.now = now
        if self.reader is None:
            return
        mono = time.monotonic()
        for fix in self.reader.poll():  # arrival time on the monotonic clock → run clock
            stamp = now - (mono - fix.stamp) - self.params.latency_s
            self._send(replace(fix, stamp=stamp, trace=((self.name, stamp),)))

    def _send(self, fix: GnssFix) -> None:
        self.last_fix = fix
        if self.active:
            self.emit("fix", fix)

    def health(self) -> dict[str, Any]:
        f, s = self.last_fix, self.parser.stats
        out: dict[str, Any] = {
            "fix": (f.fix if f else FixType.NONE).name,
            "fix_age_s": round(self.now - f.stamp, 3) if f else None,
            "h_acc_m": f.h_acc_m if f and math.isfinite(f.h_acc_m) else None,
            "fixes": s.fixes,
            "parse_errors": s.parse_errors,
            "invalid_fixes": s.invalid_fixes,  # out-of-range position, bad accuracy
            "skipped_bytes": s.skipped_bytes,
        }
        if self.reader is not None:
            out.update(connected=self.reader.connected, reconnects=self.reader.reconnects,
                       last_io_error=self.reader.last_io_error)
        return out
