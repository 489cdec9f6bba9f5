"""Duration faults end to end on the session's Ray cluster, in lockstep simulation (issue 10,
"Faults"): a GNSS dropout and a burst of malformed CAN frames while driving degrade the AS, they
do not stop the car."""

from __future__ import annotations

import pytest

from fsactors.app.mission_run import RunOptions, run_mission
from tests.helpers.ahead import RAY_RUN_CORES, Runs, join_ray, takes, wanted

pytestmark = [pytest.mark.usefixtures("ray_cluster"), pytest.mark.slow]

MOVING_AT_S = 10.5  # the car leaves the line at ~9.2 s (Go 6 s after Ready, then 3 s R2D hold)


def run(tmp_path, fault: str, mission: str = "skidpad") -> dict:
    return run_mission(RunOptions(out=tmp_path, mission=mission, record=False, faults=(fault,)))


@pytest.fixture(scope="module")
def runs(request, ray_cluster, tmp_path_factory):
    """Both runs side by side."""
    d = tmp_path_factory.mktemp("faults")
    r = Runs({"gnss_dropout": (run, (d / "gnss", f"sim:gnss_dropout@{MOVING_AT_S}+2")),
              "can_burst": (run, (d / "can", f"sim:can_burst@{MOVING_AT_S}+0.5", "acceleration"))},
             wanted(request), join_ray, (ray_cluster.get_runtime_context().gcs_address,),
             RAY_RUN_CORES)
    yield r
    r.close()


def assert_completed(r: dict, laps: int = 4) -> None:
    assert r["completed"] is True and r["final_as_state"] == "finished"
    assert len(r["laps"]) == laps and r["cones_hit"] == 0 and r["off_course"] == 0
    assert r["ebs_triggered"] is False and r["events"] == []
    assert r["nodes"]["supervisor"]["health"]["failures"] == 0


@takes(lambda: ["gnss_dropout"])
def test_gnss_dropout_while_driving_is_dead_reckoned(runs):
    r = runs.result("gnss_dropout")  # skidpad: dead reckoning in a turn
    assert_completed(r)
    assert r["nodes"]["sim"]["health"]["gnss_silenced"] == 20  # 10 Hz receiver, 2 s
    ekf = r["nodes"]["ekf"]["health"]
    assert ekf["gnss_dropouts"] == 1
    assert ekf["max_gnss_gap_s"] == pytest.approx(2.1, abs=0.01)  # last fix 10.4 s, next 12.5 s
    (fault,) = r["faults"]
    assert (fault["kind"], fault["at_s"], fault["duration_s"]) == ("gnss_dropout", MOVING_AT_S, 2.0)
    assert fault["loc_error_max_m"] < 0.25  # IMU + wheels + heading hold the pose for 2 s


@takes(lambda: ["can_burst"])
def test_can_burst_while_driving_is_rejected_and_counted(runs):
    r = runs.result("can_burst")  # acceleration: the shortest run
    assert_completed(r, laps=1)
    sim, gateway = r["nodes"]["sim"]["health"], r["nodes"]["can_gateway"]["health"]
    assert sim["burst_malformed"] == sim["burst_unknown"] == 250  # 10 per 10 ms step, 50 steps
    assert gateway["bad_frames"] == 250 and gateway["unknown_frames"] == 250
    assert gateway["estop"] is False and gateway["bus_ok"] is True
