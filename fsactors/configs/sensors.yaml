# Simulated sensors (fsactors.sim.sensors.SensorsConfig). SI units; angles in rad unless _deg.
# Each sensor samples at k/rate_hz and its message appears latency_s later, stamped at the sample.
gnss:                      # u-blox ZED-F9P (simpleRTK2B), RTK at 10 Hz
  rate_hz: 10.0
  latency_s: 0.05
  mode: fixed              # fixed | float | standalone, from t = 0
  mode_changes: []         # e.g. [[30.0, float], [45.0, fixed]]: (t_start, mode)
  sigma_fixed_m: 0.02      # 1-sigma per horizontal axis; reported h_acc_m equals it
  sigma_float_m: 0.2
  sigma_standalone_m: 1.5
  correlation_time_s: 0.0  # 0: white error; > 0: first-order Gauss-Markov
  dropouts: []             # e.g. [[12.0, 2.5]]: (t_start, duration) without a solution
  dropout_output: nofix    # nofix: no-fix reports during a dropout; silent: nothing
  output: serial           # serial: receiver bytes (SerialChunk) for the gnss node; fix: GnssFix
  protocol: ubx            # ubx | nmea | ubx+nmea
  ref_lat_deg: 49.3267     # map-frame origin (give the gnss node the same reference)
  ref_lon_deg: 8.5656
  ref_alt_m: 100.0
  antenna_xy: [0.0, 0.0]   # antenna position in base_link, m
  speed_sigma_mps: 0.05
  num_sv: 24
imu:                       # ZED 2i IMU, 400 Hz; per-sample white noise
  rate_hz: 400.0
  latency_s: 0.0025
  gyro_noise_std: 0.002    # rad/s
  accel_noise_std: 0.05    # m/s^2
  gyro_bias: [0.0, 0.0, 0.001]
  accel_bias: [0.02, -0.02, 0.0]
  gyro_bias_rw: 0.0        # rad/s per sqrt(s); 0 disables the random walk
  accel_bias_rw: 0.0       # m/s^2 per sqrt(s)
mag:                       # ZED 2i magnetometer heading
  rate_hz: 50.0
  latency_s: 0.01
  yaw_noise_std: 0.03      # rad
  yaw_bias: 0.0
wheels:                    # VCU2AI_Speeds (1 rpm resolution) and VCU2AI_Steer (0.1 deg)
  rate_hz: 100.0
  latency_s: 0.01
  rpm_noise_std: 1.0
  rpm_resolution: 1.0
  rpm_max: 1250.0
  steer_noise_std: 0.002
  steer_resolution_rad: 0.0017453292519943296
perception:                # modelled cone perception (paper's stereo depth-error study)
  rate_hz: 30.0
  latency_s: 0.1
  camera_xy: [0.75, 0.0]
  fov_deg: 120.0
  range_min_m: 0.5
  range_max_m: 15.0
  median_abs_error_at_7m_m: 0.5
  error_growth_m: 5.0
  underestimate_prob: 0.8
  blue_extra_short_m: 0.15
  blue_bias_center_m: 3.0
  blue_bias_width_m: 1.5
  bearing_noise_deg: 0.3
  detect_prob_near: 0.98
  detect_range_50_m: 12.0
  detect_falloff_m: 1.5
  p_unknown: 0.03
  p_swap: 0.01
  occlusion: true
  cone_radius_m: 0.114
