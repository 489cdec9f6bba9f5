# The skidpad mission with its planner replaced by MyPlanner, named by module and class: the
# package only has to be importable (installed, or on PYTHONPATH). Everything else (inputs, the
# group, the mission's rules) is the fsactors skidpad graph's.
#   fsactors start --mission skidpad --graph examples/my_planner/graphs/skidpad.yaml
extends: missions/skidpad.yaml  # on the config search path: the package's skidpad
nodes:
  planner:
    kind: "my_planner.node:MyPlanner"
    # MyPlanner takes the car's state and the layout (params) only; null removes an input
    inputs: {boundaries: null, awareness: null, far_boundaries: null}
