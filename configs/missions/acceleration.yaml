extends: _base.yaml
mission: acceleration
max_sim_time_s: 60
nodes:
  sim: {params: {mission: acceleration}}
  mapper: {params: {mission: acceleration, layout_path: configs/tracks/acceleration.csv}}
  awareness: {params: {mission: acceleration}, inputs: {params: mapper/layout}}
  planner: {params: {mission: acceleration}, inputs: {params: mapper/layout}}
  master: {params: {mission: acceleration}}
  # at 15 m/s the speed-error lookahead (2.5-6 m) oscillates; the lookahead grows with speed here
  controller: {params: {lookahead_mode: speed, t_lookahead: 0.5, l_max: 10.0}}
