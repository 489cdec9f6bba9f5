"""The skidpad, in one process, with the IMU and magnetometer carried as PCAN-GPS CAN frames and
decoded by the ``pcan_gps`` node (not the simulator's ImuBatch), so the real decoder drives."""

from __future__ import annotations

import math

from fsactors.app.mission_run import RunOptions
from fsactors.graph.loader import build_graph
from fsactors.messages import AsState
from fsactors.runtime.inprocess import InProcess
from fsactors.sim.sensors import load_sensors_config


def pcan_graph() -> tuple:
    g, data = build_graph(RunOptions(mission="skidpad", seed=1))
    nodes = data["nodes"]
    nodes["sim"]["params"]["imu_transport"] = "can"
    # the simulated magnetometer's noise (sensors.yaml mag.yaw_noise_std) as the node's sigma
    sigma_deg = math.degrees(load_sensors_config().mag.yaw_noise_std)
    nodes["imu"] = {"kind": "pcan_gps", "group": "core", "params": {"mag_sigma_deg": sigma_deg},
                    "inputs": {"can_rx": {"from": "sim/can_rx", "policy": "queue", "depth": 16},
                               "wheels": {"from": "can_gateway/wheels", "feedback": True}}}
    nodes["ekf"]["inputs"]["imu"] = {"from": "imu/imu", "policy": "queue", "depth": 64}
    nodes["ekf"]["inputs"]["heading"] = {"from": "imu/heading", "policy": "queue", "depth": 16}
    nodes["ekf"]["params"]["init_needs_heading"] = True  # as on the car
    return g, data


def test_skidpad_on_the_pcan_gps_frames():
    g, data = pcan_graph()
    latest: dict = {}
    counts = {"sim/imu": 0, "sim/heading": 0, "imu/imu": 0, "imu/heading": 0}
    first: dict = {}

    def seen(topic, msg):
        latest[topic] = msg
        if topic in counts:
            counts[topic] += 1
        if topic == "ekf/state" and topic not in first:
            first[topic] = msg

    run = InProcess(data, g.path, on_message=seen, seed=1)
    try:
        run.run_for(120.0, until=lambda r: getattr(latest.get("master/as_status"), "state", None)
                    in (AsState.FINISHED, AsState.EMERGENCY))
        health = run.nodes["imu"].health()
        ekf_health = run.nodes["ekf"].health()
        start_yaw = run.nodes["sim"].track.start_pose[2]
    finally:
        run.close()
    assert counts["sim/imu"] == counts["sim/heading"] == 0  # nothing but the frames
    assert counts["imu/imu"] > 1000 and counts["imu/heading"] > 1000
    assert health["bad_frames"] == 0 and health["calibrated"], health
    assert ekf_health["resets"] == 0 and ekf_health["gated"]["heading"] < 10, ekf_health
    assert latest["master/as_status"].state is AsState.FINISHED
    ref = latest["sim/referee"]
    assert ref.finished and not ref.dnf and len(ref.laps) == 4
    assert ref.cones_hit == 0 and ref.off_course == 0
    assert abs(math.remainder(first["ekf/state"].yaw - start_yaw, 2 * math.pi)) < 0.1
