"""The trackdrive's global line end to end in one process (the whole mission graph on the
lockstep clock, no Ray): steering limits a hair apart drive the same laps (issue 24).

The case is the e2e test's short trackdrive (``tracks.generate(4, "trackdrive", length_m=(140,
160))`` as an EUFS file, seed 2). With the line from FITPACK's smoothing spline, the simulated
car's steering limits moved by 3e-6 relative turned it from no cone to 27 (the car weaved around
the line for two laps), and a change of the planner's and controller's limits moved its later
laps by 0.09 s.

Each run stops after the discovery lap and GLOBAL_LAPS global laps: the weaving began on the
first global lap, and the ten laps to the finish are the e2e test's (tests/test_e2e_missions.py,
on Ray)."""

from __future__ import annotations

import pytest

from fsactors.messages import AsState
from fsactors.sim import tracks
from fsactors.sim.track_formats import save_track
from tests.helpers.ahead import Runs, takes, wanted

pytestmark = pytest.mark.slow

STEER_MAX, STEER_RATE_MAX = 0.3665191429188092, 1.0471975511965976  # rad, rad/s: the ADS-DV's
NUDGE = 1.0 + 1e-5
GLOBAL_LAPS = 3  # after the discovery lap


def _trackdrive(track: str, sets: tuple[str, ...]) -> dict:
    """The referee's laps and penalties once it has timed the discovery lap and GLOBAL_LAPS
    more, or when the AS is finished or in emergency before that."""
    from fsactors.app.mission_run import RunOptions
    from fsactors.graph.loader import build_graph
    from fsactors.runtime.inprocess import InProcess

    g, data = build_graph(RunOptions(mission="trackdrive", track=track, seed=2, sets=sets))
    latest: dict = {}
    run = InProcess(data, g.path, on_message=lambda topic, msg: latest.__setitem__(topic, msg),
                    seed=2)

    def done(_) -> bool:
        ref = latest.get("sim/referee")
        return (getattr(latest.get("master/as_status"), "state", None)
                in (AsState.FINISHED, AsState.EMERGENCY)
                or (ref is not None and len(ref.laps) > GLOBAL_LAPS))

    try:
        run.run_for(300.0, until=done)
    finally:
        run.close()
    ref = latest["sim/referee"]
    return {"state": latest["master/as_status"].state, "laps": [t for t, _ in ref.laps],
            "cones_hit": ref.cones_hit, "off_course": ref.off_course, "dnf": ref.dnf_reason}


NUDGED = tuple(f"{node}.{name}={value * NUDGE!r}" for node, name, value in (
    ("planner", "steer_max", STEER_MAX), ("planner", "steer_rate_max", STEER_RATE_MAX),
    ("controller", "steer_max", STEER_MAX)))


@pytest.fixture(scope="module")
def runs(request, tmp_path_factory):
    track = tmp_path_factory.mktemp("global_line") / "short.csv"
    save_track(tracks.generate(4, "trackdrive", length_m=(140.0, 160.0)), track, "eufs")
    jobs = {"nominal": (_trackdrive, (str(track), ())),
            "nudged": (_trackdrive, (str(track), NUDGED))}
    r = Runs(jobs, wanted(request))
    yield r
    r.close()


@takes(lambda: ["nominal", "nudged"])
def test_steering_limits_a_hair_apart_drive_the_same_global_laps(runs):
    """Planner and controller steering limits 1e-5 relative apart: both runs drive their laps
    in AS Driving with no cone and never off course, and their global laps agree to 0.05 s."""
    nominal, nudged = runs.result("nominal"), runs.result("nudged")
    for row in (nominal, nudged):
        assert row["state"] is AsState.DRIVING and not row["dnf"], row
        assert len(row["laps"]) == 1 + GLOBAL_LAPS, row
        assert row["cones_hit"] == 0 and row["off_course"] == 0, row
        assert max(row["laps"][1:]) < row["laps"][0]  # global laps beat the discovery lap
    for a, b in zip(nominal["laps"][1:], nudged["laps"][1:]):
        assert abs(a - b) < 0.05, (nominal["laps"], nudged["laps"])
