"""A session of the run's own, so that the kernel's autogroup scheduling gives the run a CPU share
of its own (Linux).

With autogroup scheduling on (``/proc/sys/kernel/sched_autogroup_enabled`` 1: on by default
where the kernel is built with it, as on this project's VM), the scheduler shares the CPU first between *sessions* and only
then between the threads inside each: every program a terminal's shell starts shares that
shell's session, so the run (its Ray daemons and hosts) would share one share with whatever else
was started there, and a process without real-time rights can only reorder threads inside its
group (nice), never win CPU from another group. A Ray worker may not leave its session (setsid:
EPERM for a process group leader, and its daemons would stay behind); the command can, before
Ray starts. :func:`own_session` does that.

A process that leads a process group (what an interactive shell makes of a command) may not
``setsid``, and a session of its own would lose the terminal: Ctrl-C goes to the terminal's
foreground process group only. So the command forks: the child makes the new session and runs;
the parent stays in the terminal's foreground, forwards SIGINT and SIGTERM to the child (SIGHUP,
the terminal gone, as SIGTERM: a clean stop), and exits with the child's status. The child asks
the kernel for SIGTERM should the parent die first (``PR_SET_PDEATHSIG``), so a killed parent
does not leave the run behind. (Ctrl-Z stops only the waiting parent: the run goes on.)
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys
from typing import Any

log = logging.getLogger(__name__)

AUTOGROUP_SWITCH = "/proc/sys/kernel/sched_autogroup_enabled"
PR_SET_PDEATHSIG = 1  # linux/prctl.h
FORWARDED = {signal.SIGINT: signal.SIGINT, signal.SIGTERM: signal.SIGTERM,
             signal.SIGHUP: signal.SIGTERM}  # signal to the parent -> what the child gets

_how = "not asked"  # what own_session() did in this process (report.json's session.how)


def _read(path: str) -> str | None:
    try:
        with open(path) as f:
            return f.read().strip()
    except OSError:
        return None


def autogroup_on() -> bool:
    """Whether the kernel schedules by autogroup (session) here."""
    return _read(AUTOGROUP_SWITCH) == "1"


def describe() -> dict[str, Any]:
    """This process's session: its id, whether the process leads it, the kernel's autogroup
    (``/autogroup-N nice K``; None without autogroup scheduling) and how it came to be."""
    group = _read("/proc/self/autogroup") if autogroup_on() else None
    return {"sid": os.getsid(0), "leader": os.getsid(0) == os.getpid(), "autogroup": group,
            "how": _how}


def started_as_command() -> bool:
    """Whether this process is the ``fsactors`` command itself (its console script or
    ``python -m fsactors.cli``), not a program that calls the command's code in its own process
    (a test's CLI runner, a notebook): forking one of those would run the rest of the caller
    twice, the parent's copy waiting on the child's."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is not None and spec.name == "fsactors.cli":
        return True
    return os.path.basename(sys.argv[0] if sys.argv else "") == "fsactors"


def own_session(program: bool | None = None) -> dict[str, Any]:
    """Put this process in a session of its own (see the module docstring); returns
    :func:`describe` of the process that goes on with the run. ``program``: whether this
    process is the program that owns it (None: :func:`started_as_command`); any other caller
    keeps its session. Call it before any thread or Ray starts: the parent never returns (it
    exits with the child's status)."""
    global _how
    if not (started_as_command() if program is None else program):
        _how = "kept: called inside another program (its session is the caller's)"
    elif not autogroup_on():
        _how = "kept: no autogroup scheduling on this kernel"
    elif os.getsid(0) == os.getpid():
        _how = "own: already a session leader"
    else:
        _how = _fork_session()
    got = describe()
    (log.warning if _how.startswith("kept: could not") else log.info)(
        "session: %s (session %d, %s)", _how, got["sid"], got["autogroup"] or "no autogroup")
    return got


def _fork_session() -> str:
    for stream in (sys.stdout, sys.stderr):  # not written twice by parent and child
        stream.flush()
    parent = os.getpid()
    # held until the parent forwards them: a Ctrl-C between the fork and the parent's handlers
    # would otherwise end the parent alone and leave the run without its caller's signals
    signal.pthread_sigmask(signal.SIG_BLOCK, FORWARDED)
    try:
        child = os.fork()
    except OSError as e:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, FORWARDED)
        return f"kept: could not fork ({e.strerror or e}): the run shares its caller's CPU share"
    if child:
        _forward_and_exit(child)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, FORWARDED)  # (a child starts with none pending)
    os.setsid()  # a forked child leads no group: this cannot be refused
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass  # (not Linux: autogroup_on() is False there)
    if os.getppid() != parent:  # the parent died before the request
        os.kill(os.getpid(), signal.SIGTERM)
    return "own: a new session (the caller's signals forwarded)"


def _forward_and_exit(child: int) -> None:
    """The parent's part: pass the signals on until the child ends, then end as it did."""
    def forward(to: int) -> None:
        try:
            os.kill(child, to)
        except ProcessLookupError:  # it has just ended: waitpid returns
            pass

    for sig, to in FORWARDED.items():
        signal.signal(sig, lambda _s, _f, to=to: forward(to))
    signal.pthread_sigmask(signal.SIG_UNBLOCK, FORWARDED)  # those held since the fork: now
    _, status = os.waitpid(child, 0)  # (PEP 475: resumed after each forwarded signal)
    code = os.waitstatus_to_exitcode(status)
    if code < 0:  # ended by a signal: end by the same one, as the shell expects
        if -code in FORWARDED:
            signal.signal(-code, signal.SIG_DFL)
        os.kill(os.getpid(), -code)
        code = 128 - code
    os._exit(code)  # the child owns every cleanup (Ray, temp folders, the report)
