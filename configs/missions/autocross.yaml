extends: _base.yaml
mission: autocross
nodes:
  sim: {params: {mission: autocross}}
  mapper: {params: {mission: autocross}}
  awareness: {params: {mission: autocross}}
  planner: {params: {mission: autocross}}
  master: {params: {mission: autocross}}
max_sim_time_s: 300
