# --hardware car with a car file whose perception is `cone_link` (a hardware-in-the-loop bench
# whose computer cannot run the camera and detector in real time): the cone observations of the
# simulator's modelled perception arrive over UDP on 127.0.0.1 (port from the car file) and feed
# the mapper, in place of car_vision.yaml's camera and vision pipeline.
nodes:
  cone_link:
    kind: cone_link
    group: core
    critical: true
    heartbeat_timeout_s: 0.1
  mapper:
    inputs:
      cones: {from: cone_link/cones, policy: queue, depth: 8}
