name: chain
clock: {mode: lockstep, step_s: 0.01}
nodes:
  src: {kind: source, group: a, params: {rate_hz: 100, noise: true}}
  r1: {kind: relay, group: a, inputs: {in: src/out}}
  r2: {kind: relay, group: b, inputs: {in: r1/out}}
  m: {kind: merge, group: c, inputs: {a: r2/out, b: {from: m/out, feedback: true}}}
  sink: {kind: sink, group: b, inputs: {in: {from: m/out, policy: queue, depth: 8}}}
