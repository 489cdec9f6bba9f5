extends: _base.yaml
mission: acceleration
max_sim_time_s: 60
nodes:
  sim: {params: {mission: acceleration}}
  # the path is the lane fitted to the mapped cones (refitted as they come in): a layout file
  # aligned to the first cones leaves a rotation that grows into a lateral error down the lane
  mapper: {params: {path_mode: acceleration}}
  awareness: {params: {path_mode: acceleration}}
  planner: {params: {path_mode: acceleration, v_max: 15.0}}
  master: {params: {mission: acceleration}}
  # at 15 m/s the speed-error lookahead (2.5-6 m) oscillates; the lookahead grows with speed here
  controller: {params: {lookahead_mode: speed, t_lookahead: 0.5, l_max: 10.0}}
