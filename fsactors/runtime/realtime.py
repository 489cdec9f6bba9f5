"""Real-time scheduling for a host's time-critical threads (Linux), kept from starving the rest.

A group's :class:`~fsactors.graph.spec.RealtimeSpec` says the policy (SCHED_FIFO/RR), priority
and CPUs. :class:`RealtimeThreads` (one per host process) applies them to a thread from inside it
(:meth:`RealtimeThreads.enter`: ``os.sched_setscheduler(0, ...)`` and ``os.sched_setaffinity(0,
...)`` act on the calling thread on Linux) or to another thread of the process by its native id
(:meth:`RealtimeThreads.adopt`), and locks the process's memory (:meth:`lock_memory`:
``mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)``: pages are locked as they are touched, so a
process that maps a large shared-memory store does not fault it all in). Policies are set with
SCHED_RESET_ON_FORK: a thread that a real-time thread starts begins at normal priority.

Where the process may not (no CAP_SYS_NICE, RLIMIT_RTPRIO too low) the thread keeps its normal
priority and the host logs one warning; :meth:`report` says what every thread got. A bulk group's
``fallback_nice`` then raises the nice value of every thread of its process (:meth:`yield_cpu`:
no right needed), so that at normal priority the control path's hosts, at nice 0, get the CPU
before it.

The GIL has no priority inheritance: a normal-priority thread of the same process that holds it
and is preempted by the load stalls every real-time thread behind it for as long as the load
keeps it off the CPU (bench/README.md, realtime.py). So every other thread of the process
that may hold it (:meth:`companions`, :meth:`companion`: Ray's threads, a driver's reader
thread) runs at the lowest real-time priority, ``COMPANION_PRIORITY``, below the time-critical
ones and above any normal load, and the interpreter's switch interval is cut to
``SWITCH_INTERVAL_S`` so a real-time thread waits that long at most for a running holder.

A real-time thread that spins would take a core from everything else (the kernel's RT
throttling leaves others 5 %): a watcher thread at the top FIFO priority reads each real-time
thread's CPU time every ``WATCH_PERIOD_S`` and drops a thread that kept more than ``max_duty``
of a core over ``duty_window_s`` to normal priority, with a warning. The loops report their
busy time per period (:meth:`ThreadGuard.period`); a period over ``budget_s`` counts as an
overrun.
"""

from __future__ import annotations

import collections
import ctypes
import logging
import os
import sys
import threading
import time
from typing import Any, Callable

from fsactors.graph.spec import RealtimeSpec

log = logging.getLogger(__name__)

POLICIES = {"fifo": getattr(os, "SCHED_FIFO", 1), "rr": getattr(os, "SCHED_RR", 2)}
POLICY_NAMES = {getattr(os, "SCHED_OTHER", 0): "other", **{v: k for k, v in POLICIES.items()}}
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4  # sys/mman.h (Linux)
WATCH_PERIOD_S = 0.05  # how often the watcher reads the real-time threads' CPU time
BUSY_SAMPLES = 4096  # periods kept per thread for the busy-time percentiles
COMPANION_PRIORITY = 1  # the other Python threads of a real-time process (the GIL's holders)
RESCAN_S = 1.0  # how often the watcher looks for new threads to make companions
SWITCH_INTERVAL_S = 0.0005  # the GIL's hand-over request delay in a real-time process (Python's default: 5 ms)


def thread_cpu_s(tid: int) -> float | None:
    """CPU time (s) a thread of this process has run, from its schedstat (None: gone)."""
    try:
        with open(f"/proc/self/task/{tid}/schedstat", "rb") as f:
            return int(f.read().split()[0]) * 1e-9
    except (OSError, ValueError, IndexError):
        return None


def current_policy(tid: int = 0) -> tuple[str, int]:
    """(policy name, priority) of a thread (0: the calling one)."""
    pol = os.sched_getscheduler(tid) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
    return POLICY_NAMES.get(pol, str(pol)), os.sched_getparam(tid).sched_priority


class ThreadGuard:
    """One time-critical thread: what it asked for, what it got, its busy time per period."""

    def __init__(self, role: str, tid: int, budget_s: float):
        self.role = role
        self.tid = tid
        self.budget_s = budget_s
        self.policy = "other"
        self.priority = 0
        self.cpus: list[int] | None = None
        self.refused = ""  # why the real-time policy was not applied
        self.demoted = ""  # why the watcher dropped it to normal priority
        self.ended = False  # the thread has exited (the watcher saw it gone)
        self.periods = 0
        self.overruns = 0
        self.busy_s: collections.deque[float] = collections.deque(maxlen=BUSY_SAMPLES)
        self._cpu_seen: collections.deque[tuple[float, float]] = collections.deque()

    @property
    def realtime(self) -> bool:
        return self.policy != "other"

    def period(self, busy_s: float) -> None:
        """The thread's busy time (s) in one period; over the budget: an overrun."""
        self.periods += 1
        self.busy_s.append(busy_s)
        if busy_s > self.budget_s:
            self.overruns += 1

    def report(self) -> dict[str, Any]:
        busy = sorted(self.busy_s)
        pct = (lambda q: round(busy[min(len(busy) - 1, int(q * len(busy)))] * 1e3, 3)) \
            if busy else (lambda q: None)
        return {"tid": self.tid, "policy": self.policy, "priority": self.priority,
                "cpus": self.cpus, "refused": self.refused, "demoted": self.demoted,
                "ended": self.ended,
                "periods": self.periods, "overruns": self.overruns,
                "busy_p50_ms": pct(0.5), "busy_p99_ms": pct(0.99),
                "busy_max_ms": round(busy[-1] * 1e3, 3) if busy else None}


class RealtimeThreads:
    """Applies one group's real-time settings to its time-critical threads (one per process).

    ``warn`` gets each problem once per process (a refused policy, a refused lock, a spinning
    thread); everything is also in :meth:`report`."""

    def __init__(self, spec: RealtimeSpec, where: str,
                 warn: Callable[[str], None] = log.warning):
        self.spec = spec
        self.where = where
        self._warn = warn
        self._warned: set[str] = set()
        self.guards: list[ThreadGuard] = []
        self.memory = "not asked"
        self.nice = 0  # the nice value yield_cpu gave the process's threads (0: left alone)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._watcher: threading.Thread | None = None
        self.warnings: list[str] = []
        self._companions: set[int] = set()
        self._rescan = False  # the watcher adopts new threads as companions (after companions())

    def warn_once(self, key: str, text: str) -> None:
        if key in self._warned:
            return
        self._warned.add(key)
        self.warnings.append(text)
        self._warn(text)

    # --- memory -----------------------------------------------------------------------------------

    def lock_memory(self) -> str:
        """mlockall (current, future, on fault) if the spec asks; returns what happened."""
        if not self.spec.lock_memory:
            self.memory = "off"
            return self.memory
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            rc = libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)
            err = ctypes.get_errno() if rc else 0
        except (OSError, AttributeError) as e:  # no libc mlockall (not Linux)
            rc, err = -1, 0
            self.memory = f"refused: {e}"
        if rc == 0:
            self.memory = "locked"
        else:
            if err:
                self.memory = f"refused: {os.strerror(err)}"
            self.warn_once("memory", f"realtime: {self.where}: memory not locked "
                           f"({self.memory.removeprefix('refused: ')}): pages may be swapped out")
        return self.memory

    # --- threads ----------------------------------------------------------------------------------

    def enter(self, role: str) -> ThreadGuard:
        """Apply the settings to the calling thread; its guard (``period`` per period)."""
        return self.adopt(role, threading.get_native_id())

    def companion(self, role: str = "python", tid: int | None = None) -> ThreadGuard | None:
        """Thread ``tid`` (None: the calling one) runs Python beside the time-critical ones: the
        lowest real-time priority, once (None if it already has it or is guarded)."""
        tid = threading.get_native_id() if tid is None else tid
        with self._lock:
            if tid in self._companions or any(g.tid == tid for g in self.guards):
                return None
            self._companions.add(tid)
        return self.adopt(role, tid, priority=COMPANION_PRIORITY)

    def companions(self) -> None:
        """Every thread of the process but the calling one and the watcher, as
        :meth:`companion`: Python's own (named after the thread) and those of extension
        libraries (Ray's, named by the kernel), which take the GIL to run Python callbacks.
        The watcher does this again every ``RESCAN_S`` for threads started since."""
        me = threading.get_native_id()
        watcher = self._watcher.native_id if self._watcher is not None else None
        names = {t.native_id: t.name for t in threading.enumerate()}
        try:
            tids = [int(t) for t in os.listdir("/proc/self/task")]
        except OSError:  # no procfs: the Python threads only
            tids = [t for t in names if t is not None]
        for tid in tids:
            if tid in (me, watcher):
                continue
            if tid in names:
                role = f"python:{names[tid]}"
            else:
                try:
                    with open(f"/proc/self/task/{tid}/comm") as f:
                        role = f"thread:{f.read().strip()}"
                except OSError:
                    continue  # ended meanwhile
            self.companion(role, tid)
        self._rescan = True

    def adopt(self, role: str, tid: int, priority: int | None = None) -> ThreadGuard:
        """Apply the settings to thread ``tid`` of this process (native id); ``priority``: a
        companion's, without the CPUs."""
        spec = self.spec
        g = ThreadGuard(role, tid, spec.budget_s)
        target = 0 if tid == threading.get_native_id() else tid
        if spec.cpus is not None and priority is None:
            try:  # (the kernel keeps those of the CPUs that are online; none: EINVAL)
                os.sched_setaffinity(target, spec.cpus)
                g.cpus = sorted(os.sched_getaffinity(target))
            except OSError as e:
                self.warn_once("cpus", f"realtime: {self.where}: CPUs {spec.cpus} not applied "
                               f"({e.strerror or e}; this machine has {os.cpu_count()}): "
                               "its threads run on any CPU")
        flags = getattr(os, "SCHED_RESET_ON_FORK", 0)
        try:
            os.sched_setscheduler(target, POLICIES[spec.policy] | flags,
                                  os.sched_param(priority or spec.priority))
            g.policy, g.priority = current_policy(target)
            sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL_S))
            log.info("realtime: %s/%s (thread %d): SCHED_%s %d, CPUs %s", self.where, role, tid,
                     g.policy.upper(), g.priority, g.cpus or "any")
        except (OSError, AttributeError) as e:  # PermissionError: no CAP_SYS_NICE / RLIMIT_RTPRIO
            g.refused = getattr(e, "strerror", None) or str(e)
            self.warn_once("policy", (
                f"realtime: {self.where}: SCHED_{spec.policy.upper()} priority {spec.priority} "
                f"refused ({g.refused}): its time-critical threads run at normal priority "
                "(grant CAP_SYS_NICE, or an RLIMIT_RTPRIO of at least that priority)"))
        with self._lock:
            self.guards.append(g)
        if g.realtime:
            self._start_watcher()
        elif spec.fallback_nice:
            self.yield_cpu(spec.fallback_nice)
        return g

    def yield_cpu(self, nice: int) -> None:
        """Raise every thread of the process to nice value ``nice`` (Linux: per thread; threads
        started later inherit their creator's), once; a thread already nicer keeps its value."""
        if self.nice >= nice:
            return
        try:
            tids = [int(t) for t in os.listdir("/proc/self/task")]
        except OSError:  # no procfs: the calling thread only
            tids = [threading.get_native_id()]
        for tid in tids:
            try:
                if os.getpriority(os.PRIO_PROCESS, tid) < nice:
                    os.setpriority(os.PRIO_PROCESS, tid, nice)
            except OSError:
                continue  # ended meanwhile
        self.nice = nice
        log.info("realtime: %s: every thread at nice %d (no real-time policy)", self.where, nice)

    # --- the spin watcher -------------------------------------------------------------------------

    def _start_watcher(self) -> None:
        with self._lock:
            if self._watcher is not None:
                return
            self._watcher = threading.Thread(target=self._watch, name="realtime-watch",
                                             daemon=True)
        self._watcher.start()

    def _watch(self) -> None:
        try:  # above every real-time thread it watches, so a spinning one cannot starve it
            os.sched_setscheduler(0, POLICIES["fifo"] | getattr(os, "SCHED_RESET_ON_FORK", 0),
                                  os.sched_param(os.sched_get_priority_max(POLICIES["fifo"])))
        except (OSError, AttributeError):
            pass  # the threads it watches could not be real-time either
        last_scan = time.monotonic()
        while not self._stop.wait(WATCH_PERIOD_S):
            now = time.monotonic()
            self.check(now)
            if self._rescan and now - last_scan >= RESCAN_S:
                last_scan = now
                self.companions()

    def check(self, now: float) -> None:
        """Drop each real-time thread that used more than ``max_duty`` of a core over the last
        ``duty_window_s`` to normal priority (the watcher calls this every WATCH_PERIOD_S)."""
        spec = self.spec
        with self._lock:
            guards = [g for g in self.guards if g.realtime and not g.ended]
        for g in guards:
            cpu = thread_cpu_s(g.tid)
            if cpu is None:
                g.ended = True
                continue
            seen = g._cpu_seen
            seen.append((now, cpu))
            while len(seen) > 2 and now - seen[1][0] >= spec.duty_window_s:
                seen.popleft()
            t0, c0 = seen[0]
            if now - t0 < spec.duty_window_s - 1e-6:
                continue
            duty = (cpu - c0) / (now - t0)
            if duty > spec.max_duty:
                self.demote(g, f"used {duty:.0%} of a core over {now - t0:.2f} s "
                               f"(limit {spec.max_duty:.0%})")

    def demote(self, g: ThreadGuard, why: str) -> None:
        """Set thread ``g`` to normal priority (SCHED_OTHER) and say why, once per thread."""
        try:
            os.sched_setscheduler(0 if g.tid == threading.get_native_id() else g.tid,
                                  getattr(os, "SCHED_OTHER", 0), os.sched_param(0))
        except OSError as e:
            why += f"; could not drop it: {e}"
        g.policy, g.priority, g.demoted = "other", 0, why
        self.warn_once(f"demote:{g.role}:{g.tid}",
                       f"realtime: {self.where}/{g.role}: {why}: dropped to normal priority "
                       "(a real-time thread must not spin)")

    def close(self) -> None:
        """Stop the watcher (the threads keep what they have)."""
        self._stop.set()
        if self._watcher is not None and self._watcher is not threading.current_thread():
            self._watcher.join(timeout=1.0)

    def report(self) -> dict[str, Any]:
        """What this process got: the settings asked, memory, and every thread's outcome."""
        with self._lock:
            guards = list(self.guards)
        return {"asked": self.spec.model_dump(), "pid": os.getpid(), "memory": self.memory,
                "nice": self.nice,
                "threads": {f"{g.role}" if sum(h.role == g.role for h in guards) == 1
                            else f"{g.role}:{g.tid}": g.report() for g in guards},
                "warnings": list(self.warnings)}
