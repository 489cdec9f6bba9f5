extends: _base.yaml
mission: skidpad
nodes:
  sim: {params: {mission: skidpad}}
  # the layout keeps being refined on the entry lane (the first cones alone leave a rotation
  # error, and the far ones are seen short): the planner takes each update until the car is
  # 12 m down the 15 m lane (freezing it earlier left the circles short and the car touched
  # outer cones in bench/driving.py's modelled-perception runs; bench/README.md)
  mapper: {params: {path_mode: skidpad, layout_path: tracks/skidpad.csv, layout_freeze_m: 12.0}}
  awareness: {params: {path_mode: skidpad}, inputs: {params: mapper/layout}}
  planner: {params: {path_mode: skidpad, v_max: 10.0}, inputs: {params: mapper/layout}}
  master: {params: {mission: skidpad}}
max_sim_time_s: 120
