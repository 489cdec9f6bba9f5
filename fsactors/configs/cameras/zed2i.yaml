# A ZED 2i-like stereo camera at HD720 (1280x720 per eye), as seen rectified.
# fx = fy = 448 px gives a horizontal FOV of 2*atan(640/448) = 110 deg (vertical 78 deg,
# diagonal 117 deg), close to the ZED 2i's 110 x 70 x 120 deg with the 2.1 mm lens.
# The real camera's factory calibration (SDK, or the SN<serial>.conf file) should replace these.
calibration:
  width: 1280
  height: 720
  fx: 448.0
  fy: 448.0
  cx: 639.5
  cy: 359.5
  baseline_m: 0.12
  # Raw (unrectified) input, e.g. the ZED over UVC: OpenCV distortion k1,k2,p1,p2,k3 per eye and
  # the 3x3 rectifying rotations. Unset: the images are already rectified.
  distortion_left: null
  distortion_right: null
  rect_left: null
  rect_right: null

# OpenCV StereoSGBM at full resolution: 64 disparities cover depths from fx*B/64 = 0.84 m (the
# ground is visible from ~1 m ahead of the camera). SGBM's sub-pixel estimate locks towards whole
# pixels, a depth error that grows with range. downscale: 2 is much faster but coarser, with
# larger errors (bench/camera.py measures both; figures in bench/README.md).
sgbm:
  min_disparity: 0
  num_disparities: 64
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

# Left optical centre in base_link (rear-axle centre; x fwd, y left, z up), metres; pitch in rad
# (+ looks down): 0.0873 rad = 5 deg. A ZED on the main hoop of the ADS-DV, centred on the car.
mount:
  x: 0.6
  y: 0.06
  z: 1.0
  pitch: 0.0873
