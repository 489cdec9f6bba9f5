"""Injected faults without Ray: the fault syntax, the node hook, and the simulator's duration
faults (GNSS dropout, malformed CAN burst) on the simulated world and through a host."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from fsactors.actors.base import Node
from fsactors.actors.simulator import SimulatorNode
from fsactors.estimation.ekf import BicycleEkf
from fsactors.graph.validate import validate_graph
from fsactors.graph.yaml_io import load_merged
from fsactors.hw.can_gateway import GatewayCore
from fsactors.messages import SerialChunk, digest
from fsactors.runtime.runs import cleanup_run, make_run
from fsactors.runtime.faults import Fault
from fsactors.runtime.host import NodeHost
from fsactors.runtime.inprocess import InProcess
from fsactors.sim.scenario import resolve_track
from fsactors.sim.sensors import load_sensors_config
from fsactors.sim.vcu import BURST_FRAMES_PER_STEP
from fsactors.sim.world import SimWorld
from fsactors.vehicle import load_vehicle

STEP_S = 0.01


# --- syntax ----------------------------------------------------------------------------------


def test_parse_instant_and_duration_faults():
    assert Fault.parse("ekf:crash@12") == Fault("ekf", "crash", 12.0)
    assert Fault.parse(" controller : nan @ 10.5") == Fault("controller", "nan", 10.5)
    f = Fault.parse("sim:gnss_dropout@10.5+2")
    assert f == Fault("sim", "gnss_dropout", 10.5, 2.0) and f.on_node
    assert Fault.parse("sim:can_burst@10.5+0.5").duration_s == 0.5
    assert not Fault.parse("master:hang@3").on_node


@pytest.mark.parametrize("text, why", [
    ("ekf-crash@12", "expected NODE:KIND@SECONDS"),
    ("ekf:crash", "expected NODE:KIND@SECONDS"),
    ("ekf:crash@soon", "expected NODE:KIND@SECONDS"),
    ("sim:gnss_dropout@10+x", "expected NODE:KIND@SECONDS"),
    (":crash@1", "no node"),
    ("ekf:melt@1", "kind must be one of crash, hang, nan, gnss_dropout, can_burst"),
    ("ekf:crash@1+2", "crash takes no duration"),
    ("sim:gnss_dropout@10.5", "gnss_dropout needs a duration"),
    ("ekf:crash@-1", "time must be >= 0"),
    ("ekf:crash@nan", "time must be >= 0"),
    ("sim:can_burst@1+0", "duration must be > 0"),
])
def test_parse_rejects_bad_text_in_one_line(text, why):
    with pytest.raises(ValueError, match=why) as e:
        Fault.parse(text)
    assert "\n" not in str(e.value) and repr(text) in str(e.value)


def test_node_refuses_faults_it_does_not_support():
    with pytest.raises(ValueError, match=r"'n' .* not support fault 'gnss_dropout' \(supported: none"):
        Node("n").on_fault("gnss_dropout", 1.0, 2.0)
    assert SimulatorNode.fault_kinds == ("gnss_dropout", "can_burst")


# --- the simulated world ---------------------------------------------------------------------


def _world(seed: int = 1, **faults: tuple[float, float]) -> SimWorld:
    sensors = load_sensors_config()
    sensors = sensors.model_copy(update={  # no cone perception: these tests need none
        "perception": sensors.perception.model_copy(update={"enabled": False})})
    world = SimWorld(resolve_track("default", "skidpad", seed), "skidpad", load_vehicle("ads-dv"),
                     sensors, np.random.default_rng(seed))
    for kind, (start, duration) in faults.items():
        world.inject(kind, start, duration)
    return world


def _steps(world: SimWorld, seconds: float):
    for k in range(1, round(seconds / STEP_S) + 1):
        yield k * STEP_S, world.step(k * STEP_S)


def test_gnss_dropout_sends_no_bytes_in_the_window_and_nothing_else_changes():
    plain, faulty = _world(), _world(gnss_dropout=(1.0, 2.0))
    gnss = {"plain": [], "faulty": []}
    for (_, a), (_, b) in zip(_steps(plain, 4.0), _steps(faulty, 4.0)):
        gnss["plain"] += [m for m in a.messages if isinstance(m, SerialChunk)]
        gnss["faulty"] += [m for m in b.messages if isinstance(m, SerialChunk)]
        others = [digest(m) for m in b.messages if not isinstance(m, SerialChunk)]
        assert others == [digest(m) for m in a.messages if not isinstance(m, SerialChunk)]
    stamps = [round(m.stamp, 3) for m in gnss["faulty"]]
    assert not [t for t in stamps if 1.0 <= t < 3.0]  # 10 Hz: samples 1.0 .. 2.9 not sent
    assert 0.9 in stamps and 3.0 in stamps
    assert faulty.fault_counters() == {"gnss_silenced": 20}
    # outside the window the receiver sends exactly what it sends without the fault
    assert gnss["faulty"] == [m for m in gnss["plain"] if not 1.0 <= round(m.stamp, 3) < 3.0]
    assert plain.fault_counters() == {}


def test_can_burst_frames_beside_the_vcu_frames_are_rejected_and_counted():
    plain, faulty = _world(), _world(can_burst=(0.5, 0.3))
    core = GatewayCore()
    per_step = {}
    for (t, a), (_, b) in zip(_steps(plain, 1.0), _steps(faulty, 1.0)):
        per_step[round(t, 2)] = len(b.frames) - len(a.frames)
        assert [f for f in b.frames if f in a.frames] == a.frames  # the real ones, in order
        for f in b.frames:
            core.on_frame(f, t)
        core.tick(t)
    burst = [t for t, n in per_step.items() if n]
    assert burst == [round(0.5 + i * STEP_S, 2) for i in range(30)]  # [0.5, 0.8)
    assert set(per_step[t] for t in burst) == {BURST_FRAMES_PER_STEP}
    counts = faulty.fault_counters()
    assert counts == {"burst_malformed": 150, "burst_unknown": 150}
    h = core.health()
    assert h["bad_frames"] == counts["burst_malformed"]
    assert h["unknown_frames"] == counts["burst_unknown"]
    assert h["as_state"] == "OFF" and h["vcu_age_s"] is not None and h["vcu_age_s"] < 0.02


def test_can_burst_is_deterministic_per_seed():
    def frames(seed):
        w = _world(seed, can_burst=(0.0, 0.05))
        return [f for _, out in _steps(w, 0.05) for f in out.frames]

    assert frames(3) == frames(3)
    assert frames(3) != frames(4)


def test_world_refuses_unknown_faults():
    with pytest.raises(ValueError, match="does not support fault 'crash'"):
        _world().inject("crash", 1.0, 1.0)


# --- through a host --------------------------------------------------------------------------

SIM_ONLY = """
clock: {mode: lockstep, step_s: 0.01}
nodes:
  sim: {kind: simulator, group: s, params: {perception: false}}
  src: {kind: source, group: s}
"""


def _graph(tmp_path):
    p = tmp_path / "g.yaml"
    p.write_text(textwrap.dedent(SIM_ONLY))
    data, origin = load_merged(p)
    return validate_graph(data, p.resolve(), origin), data, p


def test_host_hands_duration_faults_to_the_node(tmp_path):
    _, data, path = _graph(tmp_path)
    run = InProcess(data, path, faults=(Fault.parse("sim:can_burst@0.05+0.03"),
                                        Fault.parse("sim:gnss_dropout@0.1+0.2")))
    try:
        run.run_for(0.5)
        health = run.host.stats()["sim"]["health"]
    finally:
        run.close()
    assert health["burst_malformed"] == health["burst_unknown"] == 15  # 3 steps x 5
    assert health["gnss_silenced"] == 2


def test_host_refuses_a_fault_the_node_does_not_support(tmp_path):
    g, _, _ = _graph(tmp_path)
    run = make_run(g, faults=(Fault.parse("src:gnss_dropout@1+2"),))
    try:
        with pytest.raises(ValueError, match="node 'src' .* does not support fault 'gnss_dropout'"):
            NodeHost(g, "s", run).configure()
    finally:
        cleanup_run(run)


def test_ekf_health_counts_a_gnss_gap_as_a_dropout():
    ekf = BicycleEkf(dropout_after_s=0.5)
    stamps = [k / 10 for k in range(60) if not 10 <= k < 30]  # 10 Hz, silent in [1.0, 3.0)
    for t in stamps:
        ekf.update_wheels(t, 0.0, 0.0)
        ekf.update_gnss(t, 0.0, 0.0, 0.02)
    h = ekf.health()
    assert h["gnss_dropouts"] == 1 and h["max_gnss_gap_s"] == pytest.approx(2.1)
    assert h["dropout"] is False
