# The same, by the name the package declares in its entry points (pyproject.toml,
# [project.entry-points."fsactors.nodes"]): the package must be installed.
extends: missions/skidpad.yaml  # on the config search path: the package's skidpad
nodes:
  planner:
    kind: my_planner
    # MyPlanner takes the car's state and the layout (params) only; null removes an input
    inputs: {boundaries: null, awareness: null, far_boundaries: null}
