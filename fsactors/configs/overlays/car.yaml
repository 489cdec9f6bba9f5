# --hardware car: the real drivers only, on the wall clock. No simulator: the CAN gateway on the
# car's bus (also handing the PCAN-GPS module's frames to the imu node), the GNSS driver on the
# receiver's serial port and the imu node (PCAN-GPS: rotation rate, acceleration, magnetic
# heading); car_vision.yaml adds the camera and the vision pipeline where the mission maps
# cones. Bus, ports, camera, lever arm, IMU mounting and magnetometer calibration come from the
# car file (--car, cars/<name>.yaml), not from here.
clock: {mode: wall}
nodes:
  sim: null
  gnss:
    # the ZED-F9P's output latency: fixes are stamped at their measurement epoch
    # and the receiver it finds is set to NAV-PVT at 10 Hz
    params: {source: serial, latency_s: 0.05, configure_receiver: true, nav_rate_hz: 10.0}
    inputs: {serial: null}
  imu:
    kind: pcan_gps
    group: core
    critical: true
    heartbeat_timeout_s: 0.05
    inputs:
      can_rx: {from: can_gateway/pcan_gps, feedback: true, policy: queue, depth: 16}
      wheels: {from: can_gateway/wheels, feedback: true}
  ekf:
    params: {init_needs_heading: true}  # start at the magnetometer's yaw, not yaw 0 +- pi
    inputs:
      imu: {from: imu/imu, policy: queue, depth: 64}
      heading: {from: imu/heading, policy: queue, depth: 16}
  can_gateway:
    inputs: {can_rx: null}
