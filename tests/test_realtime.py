"""Real-time settings of the wall-clock loops (issue 28): the groups' spec and its validation,
the policy applied per thread (and refused without the right: one warning, normal priority),
the spin watcher, the GC pacing, and a wall-clock host whose node spins."""

from __future__ import annotations

import gc
import json
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from fsactors.app.mission_run import RunOptions
from fsactors.graph.loader import build_graph
from fsactors.graph.spec import ConfigError, RealtimeSpec
from fsactors.graph.validate import validate_graph
from fsactors.runtime import realtime as rt_mod
from fsactors.runtime.gcpacer import GcPacer
from fsactors.runtime.realtime import RealtimeThreads, current_policy

ROOT = Path(__file__).resolve().parents[1]
CAN_FIFO = sys.platform == "linux" and os.geteuid() == 0
needs_rt = pytest.mark.skipif(not CAN_FIFO, reason="needs root on Linux for SCHED_FIFO")


@pytest.fixture(autouse=True)
def _switch_interval():
    """A real-time thread shortens the interpreter's switch interval: give it back."""
    was = sys.getswitchinterval()
    yield
    sys.setswitchinterval(was)


def _in_thread(fn):
    """Run ``fn()`` in a new thread (so no test changes the main thread's policy); its result."""
    out: dict = {}

    def body():
        try:
            out["v"] = fn()
        except BaseException as e:  # noqa: BLE001 - re-raised in the test
            out["e"] = e

    t = threading.Thread(target=body)
    t.start()
    t.join(10)
    if "e" in out:
        raise out["e"]
    return out["v"]


# --- the spec ------------------------------------------------------------------------------------


def test_base_and_wall_graphs_give_the_time_critical_groups_fifo():
    g, _ = build_graph(RunOptions(mission="skidpad", clock="wall"))
    got = {n: (s.realtime.policy, s.realtime.priority) for n, s in g.spec.groups.items()
           if s.realtime}
    assert got == {"gateway": ("fifo", 80), "master": ("fifo", 70), "core": ("fifo", 60),
                   "sim": ("fifo", 60), "mapping": ("fifo", 50)}
    assert g.realtime("gateway").lock_memory and g.realtime("gateway").cpus is None
    lock, _ = build_graph(RunOptions(mission="skidpad"))
    assert lock.realtime("sim") is None and lock.realtime("gateway").priority == 80
    vision, _ = build_graph(RunOptions(mission="skidpad", clock="wall", perception="vision"))
    assert vision.realtime("perception") is None  # camera, detector: bulk work, normal priority


@pytest.mark.parametrize("bad, field", [
    ({"policy": "deadline"}, "policy"),
    ({"priority": 0}, "priority"),
    ({"priority": 100}, "priority"),
    ({"cpus": [-1]}, "cpus"),
    ({"cpus": [0, 0]}, "cpus"),
    ({"cpus": []}, "cpus"),
    ({"max_duty": 1.0}, "max_duty"),
    ({"nice": 5}, "nice"),
    ({"fallback_nice": -1}, "fallback_nice"),
    ({"fallback_nice": 20}, "fallback_nice"),
])
def test_a_bad_realtime_setting_is_one_validation_line(bad, field):
    g, data = build_graph(RunOptions(mission="skidpad", clock="wall"))
    data["groups"]["gateway"]["realtime"] = {"policy": "fifo", "priority": 80, **bad}
    with pytest.raises(ConfigError) as e:
        validate_graph(data, g.path)
    assert len(e.value.problems) == 1
    assert f"groups.gateway.realtime.{field}" in e.value.problems[0]


# --- applying it ---------------------------------------------------------------------------------


@needs_rt
def test_enter_makes_the_calling_thread_fifo_and_its_children_normal():
    rt = RealtimeThreads(RealtimeSpec(priority=5, cpus=[0]), "gw")

    def body():
        g = rt.enter("tx")
        child = _in_thread(current_policy)  # started by the real-time thread
        return g, current_policy(), os.sched_getaffinity(0), child

    try:
        g, mine, cpus, child = _in_thread(body)
    finally:
        rt.close()
    assert (g.policy, g.priority, g.cpus, g.refused) == ("fifo", 5, [0], "")
    assert mine == ("fifo", 5) and cpus == {0}
    assert child == ("other", 0)  # SCHED_RESET_ON_FORK
    assert current_policy() == ("other", 0)  # the test's own thread untouched
    rep = rt.report()
    assert rep["threads"]["tx"]["policy"] == "fifo" and rep["warnings"] == []


@needs_rt
def test_the_other_python_threads_of_the_process_get_the_lowest_realtime_priority():
    """They may hold the GIL that a real-time thread waits for: none may be preempted by a
    normal-priority load while holding it."""
    rt = RealtimeThreads(RealtimeSpec(priority=5), "core")
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, name="reader")
    other.start()

    def body():
        rt.enter("loop")
        rt.companions()
        return _in_thread(lambda: (rt.companion("call"), rt.companion("call")))

    try:
        first, again = _in_thread(body)
        got = current_policy(other.native_id)
    finally:
        stop.set()
        other.join()
        rt.close()
        for g in rt.guards:  # this process's threads (the test's own among them) back to normal
            try:
                os.sched_setscheduler(g.tid, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass  # ended
    assert got == ("fifo", rt_mod.COMPANION_PRIORITY)
    assert first.priority == 1 and again is None  # once per thread
    threads = rt.report()["threads"]
    assert threads["loop"]["priority"] == 5 and threads["python:reader"]["priority"] == 1
    assert "python:MainThread" in threads  # every thread of the process, the test's own too
    assert sys.getswitchinterval() <= rt_mod.SWITCH_INTERVAL_S


def test_refused_policy_runs_at_normal_priority_with_one_warning(monkeypatch):
    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(rt_mod.os, "sched_setscheduler", refuse)
    warned: list[str] = []
    rt = RealtimeThreads(RealtimeSpec(priority=80), "gateway", warn=warned.append)
    guards = [_in_thread(lambda: rt.enter(role)) for role in ("loop", "can-tx", "can-tx")]
    assert all(g.policy == "other" and g.refused == "Operation not permitted" for g in guards)
    assert len(warned) == 1 and "SCHED_FIFO priority 80 refused" in warned[0]
    assert "normal priority" in warned[0] and rt._watcher is None  # nothing to watch
    assert set(rt.report()["threads"]) == {"loop", f"can-tx:{guards[1].tid}",
                                           f"can-tx:{guards[2].tid}"}


def test_a_bulk_group_refused_real_time_yields_the_cpu_at_its_fallback_nice():
    """In a child (a nice value cannot be lowered again without the right): every thread of
    the process, those before and one started after, at the group's nice; the policy's one
    warning; a group without a fallback keeps nice 0."""
    code = textwrap.dedent("""
        import json, os, threading
        from fsactors.graph.spec import RealtimeSpec
        from fsactors.runtime import realtime as rt_mod

        def refuse(*a):
            raise PermissionError(1, "Operation not permitted")
        rt_mod.os.sched_setscheduler = refuse
        stop = threading.Event()
        before = threading.Thread(target=stop.wait); before.start()
        warned = []
        plain = rt_mod.RealtimeThreads(RealtimeSpec(priority=60), "core", warn=warned.append)
        plain.enter("loop")
        nice0 = os.getpriority(os.PRIO_PROCESS, before.native_id)
        rt = rt_mod.RealtimeThreads(RealtimeSpec(priority=50, fallback_nice=10), "mapping",
                                    warn=warned.append)
        g = rt.enter("loop")
        after = threading.Thread(target=stop.wait); after.start()
        nices = {os.getpriority(os.PRIO_PROCESS, int(t)) for t in os.listdir("/proc/self/task")}
        stop.set()
        print(json.dumps({"nice0": nice0, "nices": sorted(nices), "policy": g.policy,
                          "warned": warned, "report_nice": rt.report()["nice"]}))
    """)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["nice0"] == os.getpriority(os.PRIO_PROCESS, 0)  # no fallback: left alone
    assert out["nices"] == [10] and out["report_nice"] == 10 and out["policy"] == "other"
    assert len(out["warned"]) == 2 and all("refused" in w for w in out["warned"])


def test_the_wall_mapping_host_yields_without_real_time_and_answers_to_the_path_deadline():
    g, _ = build_graph(RunOptions(mission="skidpad", clock="wall"))
    nice = {n: s.realtime.fallback_nice for n, s in g.spec.groups.items() if s.realtime}
    assert nice == {"gateway": 0, "master": 0, "core": 0, "sim": 0, "mapping": 10}
    hb = {n: s.heartbeat_timeout_s for n, s in g.spec.nodes.items()}
    assert hb["mapper"] == hb["awareness"] == hb["planner"] == 1.0
    assert g.params["controller"].max_path_age == 1.0  # what bounds a slow mapping host
    assert g.spec.nodes["controller"].inputs["path"].deadline_s == 1.0
    assert hb["ekf"] == hb["controller"] == hb["can_gateway"] == 0.03
    lock, _ = build_graph(RunOptions(mission="skidpad"))
    assert lock.spec.nodes["mapper"].heartbeat_timeout_s == 0.03


def test_cpus_not_on_this_machine_are_one_warning():
    warned: list[str] = []
    rt = RealtimeThreads(RealtimeSpec(priority=1, cpus=[1000]), "core", warn=warned.append)
    with pytest.MonkeyPatch.context() as mp:  # the affinity alone
        mp.setattr(rt_mod.os, "sched_setscheduler", lambda *a: None)
        g = _in_thread(lambda: rt.enter("loop"))
    assert g.cpus is None and len(warned) == 1 and "CPUs [1000] not applied" in warned[0]


@pytest.mark.skipif(not CAN_FIFO or not shutil.which("setpriv"), reason="needs root and setpriv")
def test_a_process_without_cap_sys_nice_gets_one_warning_and_no_crash():
    """A real refusal: the child has no CAP_SYS_NICE and RLIMIT_RTPRIO 0."""
    code = textwrap.dedent("""
        import json, resource, threading
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
        from fsactors.graph.spec import RealtimeSpec
        from fsactors.runtime.realtime import RealtimeThreads
        warned = []
        rt = RealtimeThreads(RealtimeSpec(priority=80), "gateway", warn=warned.append)
        rt.lock_memory()
        ts = [threading.Thread(target=rt.enter, args=(r,)) for r in ("loop", "can-tx")]
        [t.start() for t in ts]; [t.join() for t in ts]
        print(json.dumps({"warned": warned, "report": rt.report()}))
    """)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run(["setpriv", "--inh-caps", "-sys_nice", "--bounding-set", "-sys_nice",
                        sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert len(out["warned"]) == 1 and "refused (Operation not permitted)" in out["warned"][0]
    threads = out["report"]["threads"]
    assert {t["policy"] for t in threads.values()} == {"other"}
    assert out["report"]["memory"] == "locked"  # CAP_IPC_LOCK is another right


def test_periods_over_the_budget_are_overruns():
    g = rt_mod.ThreadGuard("loop", 1, budget_s=0.005)
    for busy in (0.001, 0.002, 0.006, 0.001, 0.02):
        g.period(busy)
    rep = g.report()
    assert (rep["periods"], rep["overruns"], rep["busy_max_ms"]) == (5, 2, 20.0)
    assert rep["busy_p50_ms"] == 2.0


@needs_rt
def test_a_spinning_realtime_thread_is_dropped_to_normal_priority():
    warned: list[str] = []
    rt = RealtimeThreads(RealtimeSpec(priority=1, max_duty=0.5, duty_window_s=0.2), "core",
                         warn=warned.append)

    def spin():
        g = rt.enter("loop")
        t0 = time.monotonic()
        while current_policy()[0] == "fifo" and time.monotonic() - t0 < 3.0:
            pass  # bounded: a test must never leave a FIFO spinner behind
        return g, time.monotonic() - t0

    try:
        g, spun = _in_thread(spin)
    finally:
        rt.close()
    assert g.demoted and g.policy == "other" and spun < 1.5
    assert len(warned) == 1 and "core/loop" in warned[0] and "must not spin" in warned[0]


@needs_rt
def test_a_busy_but_sleeping_realtime_thread_keeps_its_priority():
    rt = RealtimeThreads(RealtimeSpec(priority=1, max_duty=0.5, duty_window_s=0.2), "core")

    def work():
        g = rt.enter("loop")
        end = time.monotonic() + 0.6
        while time.monotonic() < end:  # ~20 % of a core: 2 ms of work per 10 ms
            t = time.monotonic()
            while time.monotonic() - t < 0.002:
                pass
            time.sleep(0.008)
        return g

    try:
        g = _in_thread(work)
    finally:
        rt.close()
    assert g.policy == "fifo" and not g.demoted


# --- GC pacing -----------------------------------------------------------------------------------


def _garbage(n: int) -> None:
    for _ in range(n):
        a: list = []
        a.append(a)  # a cycle: only the collector frees it


def test_gc_runs_only_in_the_idle_part_and_pauses_are_measured():
    pacer = GcPacer(min_idle_s=0.002)
    was_enabled = gc.isenabled()
    try:
        pacer.install()
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        _garbage(5 * gc.get_threshold()[0])
        assert pacer.collections == 0  # none during the "period"
        assert not pacer.idle(0.0005)  # too little idle time
        assert pacer.idle(0.008) and pacer.collections == 1 and gc.get_count()[0] < 50
        assert not pacer.idle(0.008)  # nothing due
        _garbage(25 * gc.get_threshold()[0])
        assert pacer.idle(0.0) and pacer.forced == 1  # overflowing: collected anyway
        gc.collect()  # someone else's collection is measured too
        rep = pacer.report()
        assert rep["collections"] == 3 and rep["paced"] == 2 and rep["outside_idle"] == 1
        assert rep["pause_max_ms"] >= rep["pause_p50_ms"] > 0
    finally:
        pacer.uninstall()
        gc.unfreeze()
        if not was_enabled:
            gc.disable()
    assert gc.isenabled() == was_enabled and pacer._callback not in gc.callbacks


# --- a wall-clock host ---------------------------------------------------------------------------


@needs_rt
def test_a_wall_host_whose_node_spins_drops_to_normal_priority_and_goes_on(tmp_path):
    """The host's loop is the group's real-time thread; a node timer that spins in it is caught
    by the watcher, and the loop goes on at normal priority (its timer keeps firing)."""
    from fsactors.runtime.host import NodeHost
    from fsactors.runtime.runs import cleanup_run, make_run

    data = {"clock": {"mode": "wall"},
            "groups": {"g": {"realtime": {"priority": 1, "duty_window_s": 0.2,
                                          "lock_memory": False}}},  # the default max_duty
            "nodes": {"spin": {"kind": "tests.helpers.spin_node:Spin", "group": "g",
                               "params": {"spin_at_s": 0.2, "spin_max_s": 3.0}}}}
    graph = validate_graph(data, tmp_path / "spin.yaml")
    run = make_run(graph)
    host = NodeHost(graph, "g", run)
    host.configure()
    loop = threading.Thread(target=host.run_wall)
    gc_was = gc.isenabled()
    try:
        loop.start()
        node = host.by_name["spin"].node
        end = time.monotonic() + 5.0
        while not node.spun_s and time.monotonic() < end:
            time.sleep(0.05)
        ticks = node.ticks
        time.sleep(0.2)
        assert node.ticks > ticks  # the loop goes on after the spin
    finally:
        host.stopped = True
        loop.join(5)
        rep = host.realtime_report()
        host.shutdown()
        cleanup_run(run)
    assert gc.isenabled() == gc_was  # the pacer gave automatic collection back
    assert 0 < node.spun_s < 1.5  # caught within a few watch periods, not the 3 s of the spin
    thread = rep["realtime"]["threads"]["loop"]
    assert thread["policy"] == "other" and "must not spin" in rep["realtime"]["warnings"][0]
    assert thread["demoted"].startswith("used") and thread["overruns"] >= 1
    assert thread["periods"] > 20 and thread["busy_max_ms"] > 100  # the spin, in one turn
    assert rep["gc"]["outside_idle"] == 0


def test_the_gateway_tx_thread_asks_for_its_settings_and_reports_each_period():
    """CanBusAdapter: the TX thread enters from inside itself, the Notifier's reader is adopted
    by its native id, each period reports its busy time and how late it began."""
    from fsactors.hw.can_gateway import GatewayCore
    from fsactors.hw.canbus import CanBusAdapter

    class Recorder:
        def __init__(self):
            self.calls: list[tuple[str, str, int]] = []
            self.guards: list[rt_mod.ThreadGuard] = []

        def enter(self, role):
            return self.adopt(role, threading.get_native_id(), "enter")

        def adopt(self, role, tid, how="adopt"):
            self.calls.append((how, role, tid))
            self.guards.append(rt_mod.ThreadGuard(role, tid, 0.005))
            return self.guards[-1]

    rec = Recorder()
    adapter = CanBusAdapter(GatewayCore(), "virtual", f"rt_test_{os.getpid()}", realtime=rec)
    adapter.start()
    try:
        end = time.monotonic() + 5.0
        while len(adapter.tx_late) < 10 and time.monotonic() < end:
            time.sleep(0.02)
        tx = adapter._tx_thread.native_id
    finally:
        adapter.close()
    hows = {(how, role) for how, role, _ in rec.calls}
    assert hows == {("enter", "can-tx"), ("adopt", "can-rx")}
    assert next(tid for how, _, tid in rec.calls if how == "enter") == tx != threading.get_native_id()
    guard = next(g for g in rec.guards if g.role == "can-tx")
    assert guard.periods >= 10 and len(adapter.tx_late) >= 10
    assert min(adapter.tx_late) >= 0.0
