# --clock wall, a mission that maps cones: the mapper, map awareness and the planner in a host of
# their own. In one loop with the EKF and the controller, a long turn of theirs (a new map, a
# new path) held the next IMU batch up, and the command reached the VCU a step or two after
# the lockstep run's. Their real-time priority is below the estimation -> control loop's, so
# that loop takes the CPU from them whenever a sample comes, and above any normal load (the
# path must not lag behind the car).
groups:
  mapping:
    realtime: {policy: fifo, priority: 50}
nodes:
  mapper: {group: mapping}
  awareness: {group: mapping}
  planner: {group: mapping}
