extends: _base.yaml
mission: trackdrive
nodes:
  sim: {params: {mission: trackdrive}}
  # cones mapped to 8 m (the default); the far looks, out to 14 m, go into a second map
  # (output far_boundaries) that only shows how far the track goes on, so the discovery line's end
  # speed may rise. Mapping them (max_range 14) made the discovery lap faster too but spoilt the
  # map: associations and positions of far, range-biased looks (~2.5 m short at 14 m) kinked the
  # global line and made the car weave. bench/driving.py harness, modelled perception,
  # seeds 1-5: discovery lap 1.30-1.41x the run-up oracle at 8 m, 1.15-1.20x with the far looks
  mapper: {params: {path_mode: trackdrive, far_range_m: 14.0}}
  awareness: {params: {path_mode: trackdrive}}
  planner: {params: {path_mode: trackdrive, v_max: 12.0}}
  master: {params: {mission: trackdrive}}
max_sim_time_s: 900
