extends: _base.yaml
mission: trackdrive
nodes:
  sim: {params: {mission: trackdrive}}
  # cones mapped to 8 m (the default); the far looks, out to 14 m, go into a second map
  # (output far_boundaries) that only shows how far the track goes on, so the discovery line's end
  # speed may rise. Mapping them (max_range 14) made the discovery lap faster too but spoilt the
  # map: associations and positions of far, range-biased looks (~2.5 m short at 14 m) kinked the
  # global line and made the car weave. The far looks bring the discovery lap much closer to
  # the run-up oracle than mapping to 8 m alone (bench/driving.py; ratios: bench/README.md)
  mapper: {params: {path_mode: trackdrive, far_range_m: 14.0}}
  awareness: {params: {path_mode: trackdrive}}
  planner: {params: {path_mode: trackdrive, v_max: 12.0}}
  master: {params: {mission: trackdrive}}
max_sim_time_s: 900
