"""The clock check between a run's computers (fsactors.runtime.clock_check, cluster_probe): the
NTP-style estimate against fake clocks, probe actors on the session's Ray node with a clock
made to run off, and a wall-clock run that refuses to drive on such a node."""

from __future__ import annotations

import time

import pytest

from fsactors.runtime.clock_check import ClockSample, best, clock_problems, node_clock, sample


class FakeLink:
    """A local clock, a remote clock ``offset_s`` ahead, and one-way delays (s) per round trip:
    the remote reads its clock after ``out`` and the answer takes ``back``."""

    def __init__(self, offset_s: float, delays: list[tuple[float, float]]):
        self.t, self.offset_s, self.delays = 100.0, offset_s, iter(delays)
        self.back = 0.0

    def local(self) -> float:
        self.t += self.back  # the answer arrives
        self.back = 0.0
        return self.t

    def remote(self) -> float:
        out, self.back = next(self.delays)
        self.t += out
        return self.t + self.offset_s


def test_offset_and_round_trip_of_one_sample():
    s = ClockSample(t0=10.0, t1=12.004, t3=10.006)
    assert s.rtt_s == pytest.approx(0.006) and s.offset_s == pytest.approx(2.001)


def test_the_shortest_round_trip_bounds_the_offset():
    # asymmetric delays bias each sample by (out - back) / 2; the 0.4 ms trip is the best
    delays = [(0.004, 0.0005), (0.0002, 0.0002), (0.0001, 0.003), (0.002, 0.002)]
    link = FakeLink(0.020, delays)
    got = [sample(link.remote, link.local) for _ in delays]
    b = best(got)
    assert b.rtt_s == pytest.approx(0.0004)
    assert b.offset_s == pytest.approx(0.020, abs=b.rtt_s / 2)
    worst = max(got, key=lambda s: abs(s.offset_s - 0.020))
    assert abs(worst.offset_s - 0.020) > 1e-3  # a long, lopsided trip alone would mislead
    c = node_clock(got)
    assert c == {"offset_ms": pytest.approx(20.0, abs=0.2), "rtt_ms": pytest.approx(0.4),
                 "samples": 4}


def test_problems_name_each_node_beyond_the_bound():
    nodes = {"a" * 32: {"ip": "10.0.0.2", "clock": {"offset_ms": -7.5, "rtt_ms": 0.3}},
             "b" * 32: {"ip": "10.0.0.1", "clock": {"offset_ms": 0.2, "rtt_ms": 0.1}}}
    problems = clock_problems(nodes, bound_ms=5.0)
    assert len(problems) == 1
    assert "10.0.0.2" in problems[0] and "-7.500 ms" in problems[0] and "bound 5 ms" in problems[0]
    assert "chrony" in problems[0] and "\n" not in problems[0]
    assert clock_problems(nodes, bound_ms=8.0) == []
    nodes["c" * 32] = {"ip": "10.0.0.3", "clock": None, "error": "GetTimeoutError: timed out"}
    (gone,) = clock_problems(nodes, bound_ms=8.0)
    assert "10.0.0.3" in gone and "could not be read" in gone and "GetTimeoutError" in gone


def _ahead_20ms() -> float:
    """The probes' clock, 20 ms ahead (shipped by value: Ray's workers cannot import tests)."""
    return time.time() + 0.020


def _broken_clock() -> float:
    raise OSError("no clock")


@pytest.fixture
def by_value(ray_cluster):
    import sys

    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield ray_cluster
    cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


@pytest.mark.ray
def test_probe_measures_a_node_whose_clock_runs_off(by_value):
    from fsactors.runtime.cluster_probe import check_run_clocks, measure_clocks

    ok = measure_clocks()
    (node,) = ok.values()  # the session's one node
    assert abs(node["clock"]["offset_ms"]) <= node["clock"]["rtt_ms"] / 2 + 0.5
    off = check_run_clocks(5.0, clock=_ahead_20ms, min_nodes=1)
    (c,) = [n["clock"] for n in off["nodes"].values()]
    assert c["offset_ms"] == pytest.approx(20.0, abs=c["rtt_ms"] / 2 + 0.5)
    assert c["samples"] == 8 and len(off["problems"]) == 1 and off["bound_ms"] == 5.0
    assert check_run_clocks(5.0) is None  # one node: one clock, nothing to check
    broken = check_run_clocks(5.0, clock=_broken_clock, min_nodes=1)
    (n,) = broken["nodes"].values()
    assert n["clock"] is None and "no clock" in n["error"]
    assert len(broken["problems"]) == 1 and "could not be read" in broken["problems"][0]


@pytest.mark.ray
def test_wall_run_refuses_to_drive_when_a_clock_is_off(by_value, tmp_path, monkeypatch):
    from fsactors.app import mission_run
    from fsactors.runtime import cluster_probe

    real = cluster_probe.check_run_clocks
    monkeypatch.setattr(cluster_probe, "check_run_clocks",
                        lambda bound_ms: real(bound_ms, clock=_ahead_20ms, min_nodes=1))
    opts = mission_run.RunOptions(mission="acceleration", clock="wall", out=tmp_path,
                                  record=False)
    with pytest.raises(mission_run.RunError,
                       match=r"clock of node .* \+20\.\d+ ms off .*bound 5 ms"):
        mission_run.run_mission(opts)
    assert not (tmp_path / "report.json").exists()  # it never drove


def test_the_bound_is_the_graphs():
    from pydantic import ValidationError

    from fsactors.graph.spec import ClockSpec

    assert ClockSpec().max_offset_ms == 5.0 and ClockSpec(max_offset_ms=0.5).max_offset_ms == 0.5
    with pytest.raises(ValidationError, match="max_offset_ms"):
        ClockSpec(max_offset_ms=0.0)
