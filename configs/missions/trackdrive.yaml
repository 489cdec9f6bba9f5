extends: _base.yaml
mission: trackdrive
nodes:
  sim: {params: {mission: trackdrive}}
  # cones mapped out to 14 m (not 8): the discovery line reaches further and the car brakes
  # less for its end; far looks are range-biased, the near ones refine them and far-only ghosts
  # are pruned (autocross seed 0: 95.3 s at 8 m, 76.1 s at 11 m, 73.3 s at 14 m, 0 cones each)
  mapper: {params: {mission: trackdrive, max_range: 14.0}}
  awareness: {params: {mission: trackdrive}}
  planner: {params: {mission: trackdrive}}
  master: {params: {mission: trackdrive}}
max_sim_time_s: 900
