# --perception vision: the synthetic stereo camera and the full vision pipeline replace the
# modelled cone perception. Camera, detector, tracker and positioning share one actor (frames
# then cross no process boundary); SGBM matches at half resolution (~4x faster, measured depth
# error 3 % median on rendered cones, bench/camera.py).
nodes:
  sim: {params: {perception: false}}
  camera:
    kind: camera
    group: perception
    params: {source: sim, depth: sgbm, sgbm_downscale: 2, rate_hz: 30}
    inputs:
      truth: sim/truth
      params: sim/track
  detector:
    kind: detector
    group: perception
    inputs: {frame: camera/frame}
  tracker:
    kind: tracker
    group: perception
    inputs: {detections: detector/detections, frame: camera/frame}
  positioning:
    kind: positioning
    group: perception
    inputs: {tracked: tracker/tracked}
  mapper:
    inputs:
      cones: {from: positioning/cones, policy: queue, depth: 8}
