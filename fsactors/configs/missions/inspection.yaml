# Inspection: car on stands, steering sweep and drivetrain spin; no perception or planning.
extends: _base.yaml
mission: inspection
max_sim_time_s: 60
nodes:
  sim: {params: {mission: inspection, perception: false}}
  mapper: null
  awareness: null
  planner: null
  controller: {params: {path_mode: inspection}, inputs: {path: null}}
  master: {params: {mission: inspection}, inputs: {awareness: null}}
