extends: _base.yaml
mission: trackdrive
nodes:
  sim: {params: {mission: trackdrive}}
  mapper: {params: {mission: trackdrive}}
  awareness: {params: {mission: trackdrive}}
  planner: {params: {mission: trackdrive}}
  master: {params: {mission: trackdrive}}
max_sim_time_s: 900
