# --perception vision: the synthetic stereo camera and the full vision pipeline replace the
# modelled cone perception. Camera, detector, tracker and positioning share one actor (frames
# then cross no process boundary). The camera computes no dense depth: the tracker matches each
# detected box along the epipolar lines of the pair (far cheaper than dense SGBM per frame, and
# more accurate on cones: bench/perception.py).
nodes:
  sim: {params: {perception: false}}
  camera:
    kind: camera
    group: perception
    params: {source: sim, depth: none, rate_hz: 30}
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
    params: {range_calibration: null}  # the modelled perception's calibration is not this camera's
    inputs:
      cones: {from: positioning/cones, policy: queue, depth: 8}
