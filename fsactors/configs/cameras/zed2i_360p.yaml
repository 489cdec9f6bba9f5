# The ZED 2i-like camera of cameras/zed2i.yaml at half resolution, 640x360 per eye (the same
# 110 deg field of view: fx, fy and the principal point halved): what the hardware-in-the-loop
# stream renders, as the renderer sustains 10 fps and more at this size on a small machine
# (bench/README.md) while 1280x720 does not. The detector's input is 640x384 either way.
calibration:
  width: 640
  height: 360
  fx: 224.0
  fy: 224.0
  cx: 319.5
  cy: 179.5
  baseline_m: 0.12
  distortion_left: null
  distortion_right: null
  rect_left: null
  rect_right: null

# as cameras/zed2i.yaml, scaled: 32 disparities cover depths from fx*B/32 = 0.84 m
sgbm:
  min_disparity: 0
  num_disparities: 32
  block_size: 5
  p1_per_px: 8
  p2_per_px: 32
  disp12_max_diff: 1
  uniqueness_ratio: 10
  speckle_window: 100
  speckle_range: 2
  mode: 3way
  downscale: 1
  min_depth_m: 0.8
  max_depth_m: 40.0

mount:
  x: 0.6
  y: 0.06
  z: 1.0
  pitch: 0.0873
