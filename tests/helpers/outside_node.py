"""A node written outside the fsactors package, as a team's own: graphs name it
``tests.helpers.outside_node:Scale`` (Ray's host actors import it from the working directory,
the repository root, as the test process does)."""

from __future__ import annotations

from pydantic import Field

from fsactors.actors import Input, Node, Params
from fsactors.messages import ControlCommand, merge_traces


class ScaleParams(Params):
    gain: float = Field(1.0, gt=0.0, le=100.0, description="factor on the steer value")


class Scale(Node):
    """Multiplies each counter it gets (``ControlCommand.steer``) by ``gain``."""

    kind = "scale"
    Params = ScaleParams
    inputs = {"in": Input(ControlCommand)}
    outputs = {"out": ControlCommand}

    def on_configure(self) -> None:
        self.count = 0

    def on_input(self, port: str, msg: ControlCommand, now: float) -> None:
        self.count += 1
        self.emit("out", ControlCommand(stamp=now, trace=merge_traces(msg),
                                        steer=self.params.gain * msg.steer))

    def health(self) -> dict:
        return {"scaled": self.count}
