extends: _base.yaml
mission: autocross
nodes:
  sim: {params: {mission: autocross}}
  # cones mapped to 8 m; the far looks, out to 14 m, only show how far the track goes on (a
  # second map, output far_boundaries), so the discovery line's end speed may rise. bench/driving.py
  # harness, autocross seeds 0 and 1, modelled perception: mapping to 14 m drove 55.9 / 51.2 s,
  # mapping to 8 m with far looks to 14 m 52.9 / 48.5 s, no cones hit
  mapper: {params: {path_mode: autocross, far_range_m: 14.0}}
  awareness: {params: {path_mode: autocross}}
  planner: {params: {path_mode: autocross, v_max: 10.0}}
  master: {params: {mission: autocross}}
max_sim_time_s: 300
