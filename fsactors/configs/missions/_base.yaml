# The shared graph of every mission: the simulated car with modelled perception, the GNSS driver
# and the estimation -> planning -> control path co-located in one actor, the master and
# supervisor in their own (a crash of the driving stack must not take the AS state with it), and
# the CAN gateway on the in-car computer. Missions override parameters and drop nodes they do
# not need. Every node states its health contract: `critical` (a failure in AS Driving triggers
# the EBS) and `heartbeat_timeout_s` (s of heartbeat silence after which the supervisor
# declares it hung).
vehicle: ads-dv  # the car file (vehicles/ads-dv.yaml): every node's geometry and limits
clock: {mode: lockstep, step_s: 0.01}
default_resources: {onboard: 1}
# On the wall clock (the car, --clock wall) the time-critical threads of these groups run with
# SCHED_FIFO (fsactors/runtime/realtime.py): the gateway's TX and RX threads above all (the VCU
# brakes after 100 ms without its frames), the master's loop (the gateway's 30 ms heartbeat
# watchdog), the estimation -> control loop (the 50 ms command watchdog). Bulk work (camera,
# detector, recorder) stays at normal priority. Without the right: one warning, normal priority.
groups:
  gateway:
    resources: {incar: 1}
    realtime: {policy: fifo, priority: 80}
  master:
    realtime: {policy: fifo, priority: 70}
  core:
    realtime: {policy: fifo, priority: 60}
nodes:
  sim:
    kind: simulator
    group: sim
    critical: false
    heartbeat_timeout_s: 0.1
    params: {mission: skidpad}
    inputs:
      can_tx: {from: can_gateway/can_tx, feedback: true}
  gnss:
    kind: gnss
    group: core
    critical: true
    heartbeat_timeout_s: 0.03
    params: {source: dataplane, ref_lat_deg: 49.3267, ref_lon_deg: 8.5656, ref_alt_m: 100.0}
    inputs:
      serial: {from: sim/gnss_serial, policy: queue, depth: 8}
  ekf:
    kind: ekf
    group: core
    critical: true
    heartbeat_timeout_s: 0.03
    # accel measured, not commanded (the VCU holds torque for 3 s); fuse sensors in stamp order
    # 80 ms late (GNSS dead time 50 ms + a step), state predicted to now
    params: {accel_source: imu, lag_s: 0.08}
    inputs:
      imu: {from: sim/imu, policy: queue, depth: 64}
      # GNSS loss degrades, it does not stop the car: the EKF dead-reckons on IMU, wheels and
      # heading (its health: dropout, gnss_age_s); only a receiver silent for 5 s is critical
      gnss: {from: gnss/fix, policy: queue, depth: 8, deadline_s: 5.0}
      wheels: {from: can_gateway/wheels, feedback: true, deadline_s: 0.1}
      heading: {from: sim/heading, policy: queue, depth: 16}
      command: {from: controller/command, feedback: true}
  mapper:
    kind: mapper
    group: core
    critical: true
    heartbeat_timeout_s: 0.03
    params:
      # the modelled perception's range error (sim/cones; fsactors.sim.perception_model with
      # configs/sensors.yaml), calibrated as a team calibrates its camera: (range m, mean
      # error m, sd m), blue cones seen shorter around 3 m (tests/test_range_calibration.py
      # checks it against the model). Another cone source brings its own (the vision overlays)
      range_calibration:
        default: [[0, 0.0, 0.0], [1, -0.033, 0.039], [2, -0.072, 0.086], [3, -0.121, 0.144],
                  [4, -0.18, 0.214], [5, -0.253, 0.3], [6, -0.341, 0.406], [7, -0.449, 0.534],
                  [8, -0.582, 0.691], [10, -0.94, 1.117], [12, -1.474, 1.752], [15, -2.808, 3.336]]
        blue: [[0, -0.003, 0.0], [1, -0.058, 0.039], [1.5, -0.107, 0.061], [2, -0.169, 0.086],
               [2.5, -0.23, 0.113], [3, -0.271, 0.144], [3.5, -0.283, 0.177], [4, -0.276, 0.214],
               [4.5, -0.27, 0.255], [5, -0.278, 0.3], [6, -0.344, 0.406], [7, -0.45, 0.534],
               [8, -0.582, 0.691], [10, -0.94, 1.117], [12, -1.474, 1.752], [15, -2.808, 3.336]]
    inputs:
      cones: {from: sim/cones, policy: queue, depth: 8}
      state: ekf/state
  awareness:
    kind: awareness
    group: core
    critical: true
    heartbeat_timeout_s: 0.03
    inputs:
      state: ekf/state
      map: mapper/map
      boundaries: mapper/boundaries
  planner:
    kind: planner
    group: core
    critical: true
    heartbeat_timeout_s: 0.03
    inputs:
      state: ekf/state
      boundaries: mapper/boundaries
      awareness: awareness/awareness
      # the track's extent from far looks (discovery lines; sent where the mapper has a
      # far_range_m)
      far_boundaries: mapper/far_boundaries
      # master -> driving stack edges cross a step (10 ms): the estimation -> control path then
      # runs through in one actor without waiting for the master in the middle of a step
      lifecycle: {from: master/activation, feedback: true}
      params: {from: master/planner_params, feedback: true}
  controller:
    kind: controller
    group: core
    critical: true
    heartbeat_timeout_s: 0.03
    inputs:
      state: ekf/state
      path: {from: planner/path, deadline_s: 1.0}
      lifecycle: {from: master/activation, feedback: true}
  supervisor:
    kind: supervisor
    group: master
    critical: true
    heartbeat_timeout_s: 0.03
  master:
    kind: master
    group: master
    critical: true
    heartbeat_timeout_s: 0.03
    inputs:
      vcu: {from: can_gateway/vcu, feedback: true}
      wheels: {from: can_gateway/wheels, feedback: true}
      health: supervisor/health
      awareness: awareness/awareness
      state: ekf/state
  can_gateway:
    kind: can_gateway
    group: gateway
    critical: true
    heartbeat_timeout_s: 0.03
    params: {interface: dataplane, cmd_timeout_s: 0.05, master_timeout_s: 0.03}
    inputs:
      command: controller/command
      mission: master/mission
      emergency: {from: master/emergency, policy: queue, depth: 4}
      as_status: master/as_status
      can_rx: {from: sim/can_rx, policy: queue, depth: 16}
