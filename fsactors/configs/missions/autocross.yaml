extends: _base.yaml
mission: autocross
nodes:
  sim: {params: {mission: autocross}}
  # cones mapped to 8 m; the far looks, out to 14 m, only show how far the track goes on (a
  # second map, output far_boundaries), so the discovery line's end speed may rise. With
  # bench/driving.py's modelled perception this drove faster laps than mapping to 14 m, with no
  # cone hit (the lap times: bench/README.md)
  mapper: {params: {path_mode: autocross, far_range_m: 14.0}}
  awareness: {params: {path_mode: autocross}}
  planner: {params: {path_mode: autocross, v_max: 10.0}}
  master: {params: {mission: autocross}}
max_sim_time_s: 300
