"""fsactors.graph: mission graphs, YAML files built from a shared base plus overrides, validated
before anything starts.

A graph file::

    extends: base.yaml            # optional; paths relative to this file; lists allowed
    mission: skidpad
    clock: {mode: lockstep, step_s: 0.01}
    groups:                       # actors; nodes with the same group are co-located
      gateway:
        resources: {incar: 1}
        # wall clock: the host's loop and its nodes' time-critical threads (spec.RealtimeSpec)
        realtime: {policy: fifo, priority: 80, cpus: [1]}
    nodes:
      ekf:
        kind: ekf
        group: core
        params: {rate_hz: 100}
        inputs:
          imu: {from: sim/imu, policy: queue, depth: 64}
          gnss: gnss/fix          # shorthand: latest policy
        critical: true
      camera: null                # an override may remove a node

Overrides merge mappings key by key; ``null`` removes a key. Every problem found is reported as
one line naming the file, the node and the field; nothing is started on a graph with errors.

Modules: :mod:`~fsactors.graph.yaml_io` (reading, ``extends``, merging, line marks),
:mod:`~fsactors.graph.spec` (the schema), :mod:`~fsactors.graph.validate` (validation) and
:mod:`~fsactors.graph.loader` (the mission loader: overlays, track, ``--set``, ``explain``).
"""
