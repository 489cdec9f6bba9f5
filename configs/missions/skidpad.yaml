extends: _base.yaml
mission: skidpad
nodes:
  sim: {params: {mission: skidpad}}
  mapper: {params: {mission: skidpad, layout_path: configs/tracks/skidpad.csv}}
  awareness: {params: {mission: skidpad}, inputs: {params: mapper/layout}}
  planner: {params: {mission: skidpad}, inputs: {params: mapper/layout}}
  master: {params: {mission: skidpad}}
max_sim_time_s: 120
