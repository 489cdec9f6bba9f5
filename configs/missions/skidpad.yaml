extends: _base.yaml
mission: skidpad
nodes:
  sim: {params: {mission: skidpad}}
  # the layout keeps being refined on the entry lane (the first cones alone leave ~1-2 deg of
  # rotation error): the planner takes each update until the car is 8 m down the lane
  mapper: {params: {mission: skidpad, layout_path: configs/tracks/skidpad.csv, layout_freeze_m: 8.0}}
  awareness: {params: {mission: skidpad}, inputs: {params: mapper/layout}}
  planner: {params: {mission: skidpad}, inputs: {params: mapper/layout}}
  master: {params: {mission: skidpad}}
max_sim_time_s: 120
