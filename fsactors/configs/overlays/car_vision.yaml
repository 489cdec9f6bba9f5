# --hardware car, missions that map cones: the stereo camera (source and calibration from the car
# file) and the vision pipeline, camera, detector, tracker and positioning in one actor (frames
# cross no process boundary), feeding the mapper. The tracker matches each detected box along
# the epipolar lines of the pair, so the camera computes no dense depth.
nodes:
  camera:
    kind: camera
    group: perception
    critical: true
    heartbeat_timeout_s: 0.2
    params: {depth: none, rate_hz: 30}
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
