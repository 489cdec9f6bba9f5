"""Cone link node: cone observations from a hardware-in-the-loop simulator's modelled
perception over UDP on 127.0.0.1 (:mod:`fsactors.hw.cone_link`), in place of the camera and the
vision pipeline where this computer cannot run them in real time. Each frame is stamped with its
arrival on the run clock less the age the sender gave it, and starts the trace
``((node name, stamp),)``."""

from __future__ import annotations

from typing import Any

from pydantic import Field

from fsactors.actors.base import Node, Params
from fsactors.messages import ConeObservations


class ConeLinkParams(Params):
    port: int = Field(43131, ge=1, le=65535)  # UDP port on 127.0.0.1
    rate_hz: float = Field(100.0, gt=0.0, le=1000.0)  # polls per second


class ConeLinkNode(Node):
    kind = "cone_link"
    Params = ConeLinkParams
    outputs = {"cones": ConeObservations}

    def on_configure(self) -> None:
        from fsactors.hw.cone_link import ConeLinkReceiver

        self.rx = ConeLinkReceiver(self.params.port)

    def on_shutdown(self) -> None:
        self.rx.close()

    def on_timer(self, now: float) -> None:
        for c in self.rx.poll():
            stamp = now - c.age_s
            self.emit("cones", ConeObservations(stamp=stamp, trace=((self.name, stamp),),
                                                xy=c.xy, color=c.color, cov=c.cov))

    def health(self) -> dict[str, Any]:
        return {"received": self.rx.received, "bad": self.rx.bad,
                "last_error": self.rx.last_error}
