# EBS test: the acceleration run, with the RES E-stop pressed once the car reaches 10 m/s.
extends: _base.yaml
mission: ebs_test
max_sim_time_s: 60
nodes:
  sim: {params: {mission: ebs_test, operator: {estop_at_speed_mps: 10.0}}}
  mapper: {params: {mission: acceleration}}
  awareness: {params: {mission: acceleration}}
  planner: {params: {mission: acceleration, v_max: 12.0}}
  master: {params: {mission: ebs_test}}
