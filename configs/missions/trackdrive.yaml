extends: _base.yaml
mission: trackdrive
nodes:
  sim: {params: {mission: trackdrive}}
  # cones mapped to 8 m (the default) here: at 14 m (autocross.yaml) the short generated circuit
  # of the e2e test hit 2 cones on seed 0 (1 at 11 m, 0 at 8 m; seed 2: 0 at each range)
  mapper: {params: {mission: trackdrive}}
  awareness: {params: {mission: trackdrive}}
  planner: {params: {mission: trackdrive}}
  master: {params: {mission: trackdrive}}
max_sim_time_s: 900
