"""The lockstep gate of one host: which END markers have arrived, which hosts are dead or came
back, and so whether a node may run step ``k`` (every remote producer of its forward edges has
ended ``k``, of its feedback edges ``k - 1``)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Callable

from fsactors.runtime.run_info import HB_PREFIX

NEVER = -10**9  # the step of a producer that has ended none


class LockstepGate:
    """``group_of(node)``: the group a node runs in (the graph's)."""

    def __init__(self, group_of: Callable[[str], str]):
        self._group_of = group_of
        self.ended: dict[str, int] = {}  # producer -> the last step it ended
        self.dead_groups: set[str] = set()
        self.joined_step: dict[str, int] = {}  # group -> first step of its current incarnation
        self.first_step = 0  # this host's first step (after a restart)

    def group_of_dep(self, dep: str) -> str:
        """The group of a producer: a node, or ``HB_PREFIX + group`` for a host's heartbeats."""
        return dep[len(HB_PREFIX):] if dep.startswith(HB_PREFIX) else self._group_of(dep)

    def end(self, producer: str, step: int) -> None:
        """``producer`` has ended ``step`` (END markers of one producer come in order, but a
        late one never moves it back)."""
        if step > self.ended.get(producer, NEVER):
            self.ended[producer] = step

    def satisfied(self, dep: str, step: int) -> bool:
        """Whether nothing more of ``step`` can come from ``dep``: it ended it, its host is
        dead, or it (or this host) was not running then."""
        g = self.group_of_dep(dep)
        if g in self.dead_groups:
            return True
        if step < self.joined_step.get(g, 0) or step < self.first_step:
            return True
        return self.ended.get(dep, NEVER) >= step

    def ready(self, fwd: Iterable[str], fb: Iterable[str], step: int) -> bool:
        """Whether a node with remote producers ``fwd`` (forward) and ``fb`` (feedback) may run
        ``step``."""
        return all(self.satisfied(u, step) for u in fwd) and all(
            self.satisfied(u, step - 1) for u in fb)

    def dead(self, group: str) -> None:
        self.dead_groups.add(group)

    def alive(self, group: str, step: int, nodes: Iterable[str]) -> None:
        """``group`` came back (restarted) at ``step``, hosting ``nodes``: what its previous
        incarnation ended no longer counts."""
        self.dead_groups.discard(group)
        self.joined_step[group] = step
        for n in nodes:
            self.ended.pop(n, None)
        self.ended.pop(HB_PREFIX + group, None)
