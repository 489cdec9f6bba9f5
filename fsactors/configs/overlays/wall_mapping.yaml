# --clock wall, a mission that maps cones: the mapper, map awareness and the planner in a host of
# their own. In one loop with the EKF and the controller, a long turn of theirs (a new map, a
# new path) held the next IMU batch up, and the command reached the VCU a step or two after
# the lockstep run's. Their real-time priority is below the estimation -> control loop's, so
# that loop takes the CPU from them whenever a sample comes, and above any normal load (the
# path must not lag behind the car). Without the right to real time the host yields instead:
# its threads at nice 10, below the control path's hosts at nice 0.
groups:
  mapping:
    realtime: {policy: fifo, priority: 50, fallback_nice: 10}
# Their heartbeats come from the host's loop between node turns, so a turn that the CPU keeps
# waiting (a new map at normal priority beside a load: hundreds of ms) silences all three. What
# the car risks from a slow or hung mapping host is a stale path, and that is the controller's
# own limit (path deadline_s and max_path_age 1 s: it then brakes); a heartbeat limit below it
# would stop a car that drives on a fresh enough path.
nodes:
  mapper: {group: mapping, heartbeat_timeout_s: 1.0}
  awareness: {group: mapping, heartbeat_timeout_s: 1.0}
  planner: {group: mapping, heartbeat_timeout_s: 1.0}
