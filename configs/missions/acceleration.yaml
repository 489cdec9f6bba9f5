extends: _base.yaml
mission: acceleration
nodes:
  sim: {params: {mission: acceleration}}
  mapper: {params: {mission: acceleration, layout_path: configs/tracks/acceleration.csv}}
  awareness: {params: {mission: acceleration}, inputs: {params: mapper/layout}}
  planner: {params: {mission: acceleration}, inputs: {params: mapper/layout}}
  master: {params: {mission: acceleration}}
max_sim_time_s: 60
