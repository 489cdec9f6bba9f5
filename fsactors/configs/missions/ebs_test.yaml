# EBS test: the acceleration run, with the RES E-stop pressed once the car reaches 10 m/s.
extends: _base.yaml
mission: ebs_test
max_sim_time_s: 60
nodes:
  sim: {params: {mission: ebs_test, operator: {estop_at_speed_mps: 10.0}}}
  mapper: {params: {path_mode: acceleration}}
  awareness: {params: {path_mode: acceleration}}
  planner: {params: {path_mode: acceleration, v_max: 12.0}}
  master: {params: {mission: ebs_test}}
