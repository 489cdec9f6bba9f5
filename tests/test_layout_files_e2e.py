"""Layouts as other simulators ship them, end to end in one process (the whole mission graph on
the lockstep clock, no Ray): the AS finishes on its own lap count and the referee times the
same lap on the file's timekeeping line (issue 24: an FSSIM circuit whose lap the referee never
timed, PacSim's acceleration lane whose run it never timed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fsactors.messages import AsState
from tests.helpers.ahead import Runs, takes, wanted

pytestmark = pytest.mark.slow

DATA = Path(__file__).parent / "data" / "tracks"


def _run(mission: str, track: Path, seed: int, max_s: float, noise_seed: int | None = None) -> dict:
    """Run until the AS is finished (or in emergency); the last message of each topic the
    tests read. ``noise_seed``: the run's seed (sensor noise), else the run's default."""
    from fsactors.app.mission_run import RunOptions
    from fsactors.graph.loader import build_graph
    from fsactors.runtime.inprocess import InProcess

    g, data = build_graph(RunOptions(mission=mission, track=str(track), seed=seed))
    latest: dict = {}
    run = InProcess(data, g.path, on_message=lambda topic, msg: latest.__setitem__(topic, msg),
                    **({} if noise_seed is None else {"seed": noise_seed}))
    try:
        run.run_for(max_s, until=lambda r: getattr(latest.get("master/as_status"), "state", None)
                    in (AsState.FINISHED, AsState.EMERGENCY))
    finally:
        run.close()
    return {t: latest[t] for t in ("master/as_status", "sim/referee", "awareness/awareness")
            if t in latest}


FILES = {"autocross": "fssim_circuit.yaml", "acceleration": "pacsim_acceleration.yaml"}


@pytest.fixture(scope="module")
def runs(request):
    """Every run of the module, side by side: each file's mission, and PacSim's skidpad per
    noise seed."""
    jobs = {m: (_run, (m, DATA / f, 1, 90.0)) for m, f in FILES.items()}
    jobs |= {f"skidpad{s}": (_run, ("skidpad", DATA / "pacsim_skidpad.yaml", s, 90.0, s))
             for s in (1, 3)}
    r = Runs(jobs, wanted(request))
    yield r
    r.close()


@takes(lambda mission, name, lap_s: [mission])
@pytest.mark.parametrize("mission,name,lap_s", [
    ("autocross", "fssim_circuit.yaml", (15.0, 40.0)),
    ("acceleration", "pacsim_acceleration.yaml", (6.0, 8.5)),
])
def test_the_as_and_the_referee_count_the_same_lap_on_the_files_line(runs, mission, name, lap_s):
    assert FILES[mission] == name
    latest = runs.result(mission)
    assert latest["master/as_status"].state is AsState.FINISHED
    ref = latest["sim/referee"]
    assert len(ref.laps) == 1 and ref.laps[0][1] and lap_s[0] < ref.laps[0][0] < lap_s[1], ref.laps
    assert ref.finished and not ref.dnf
    assert ref.cones_hit == 0 and ref.off_course == 0 and ref.penalties == ()
    assert latest["awareness/awareness"].laps_completed == 1


@takes(lambda seed: [f"skidpad{seed}"])
@pytest.mark.parametrize("seed", [1, 3])
def test_pacsim_skidpad_is_driven_on_the_circles_fitted_to_its_cones(runs, seed):
    """Issue 24: PacSim's skidpad (start 16.68 m before the centre, rings spaced otherwise, the
    lanes holding either colour) with the project's own layout aligned cone to cone put the
    circles ~1.2 m short along the entry: 18 cones hit. Aligned by the rule's lines: four laps
    at the rule skidpad's pace, no cone."""
    latest = runs.result(f"skidpad{seed}")
    assert latest["master/as_status"].state is AsState.FINISHED
    ref = latest["sim/referee"]
    assert len(ref.laps) == 4 and all(6.0 < t < 6.6 for t, _ in ref.laps), ref.laps
    assert ref.finished and not ref.dnf
    assert ref.cones_hit == 0 and ref.off_course == 0 and ref.penalties == (), ref.penalties
