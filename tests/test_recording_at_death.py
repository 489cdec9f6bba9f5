"""A host that hangs is killed by the driver, which first takes the MCAP records the host had
not sent yet: the recording keeps every step before the hang (the host sends its records only
every ``record_period_s``, 10 steps)."""

from __future__ import annotations

import textwrap

import pytest

from fsactors.graph.validate import validate_graph
from fsactors.graph.yaml_io import load_merged
from fsactors.runtime.driver import Driver
from fsactors.runtime.runs import cleanup_run, make_run
from fsactors.runtime.faults import Fault
from fsactors.recording.recorder import Recorder
from fsactors.recording.replay_io import read_raw

GRAPH = """
clock: {mode: lockstep, step_s: 0.01}
nodes:
  src: {kind: source, group: a, params: {rate_hz: 100}}
  r: {kind: relay, group: b, inputs: {in: src/out}}
"""


@pytest.mark.usefixtures("ray_cluster")
def test_a_hung_hosts_records_are_kept_up_to_the_hang(tmp_path):
    p = tmp_path / "g.yaml"
    p.write_text(textwrap.dedent(GRAPH))
    data, origin = load_merged(p)
    g = validate_graph(data, p.resolve(), origin)
    run = make_run(g, record_mcap=True, faults=(Fault.parse("r:hang@0.35"),))
    rec = Recorder(tmp_path / "run.mcap")
    driver = Driver(g, data, run, hang_timeout_s=1.0, on_records=rec.append,
                    on_drained=rec.on_drained)
    try:
        driver.start()
        driver.run_lockstep(lambda d: False, 0.5)
    finally:
        driver.shutdown()
        cleanup_run(run)
        rec.close()
    assert [(e.group, e.what) for e in driver.stats.events] == [("b", "hung")]
    r_times = [t for topic, t, _ in read_raw(tmp_path / "run.mcap") if topic == "r/out"]
    assert r_times == [round(0.01 * k, 2) for k in range(35)]  # steps 0..34: all before it
