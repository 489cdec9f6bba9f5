# The car file of an ADS-DV (fsactors.graph.car_file.CarFile): what differs from car to car.
# `fsactors start --hardware car --car ads-dv` (the default) or --car PATH to a copy of this.
# base_link: rear-axle centre, x forward, y left, z up (m); angles in degrees.
name: ads-dv
can:                       # the AI CAN bus; any python-can interface (can.VALID_INTERFACES)
  interface: socketcan     # e.g. pcan, kvaser, vector, gs_usb, ixxat, slcan
  channel: can0            # socketcan: `ip link set can0 up type can bitrate 500000` first
  bitrate: 500000
gnss:                      # u-blox ZED-F9P (simpleRTK2B) on USB
  port: /dev/ttyACM0
  baud: 115200
  antenna_xy_m: [0.0, 0.0] # antenna in base_link, m (measure it on the car)
camera:                    # ZED 2i through its SDK (rectified, factory calibration)
  source: zed              # or an OpenCV source (device index, file, URL) of side-by-side frames
  serial: null             # the ZED's serial number; null: the first one found
  resolution: HD720
  fps: 30
  depth_mode: NEURAL       # the SDK's depth, when the camera node's depth is "sdk"
  # cameras/<name>.yaml or a path: rectification of an OpenCV source; with the ZED it must
  # agree with the SDK's factory calibration (each run writes it as zed_<serial>.yaml: use it)
  calibration: zed2i
imu:
  source: pcan_gps         # the PCAN-GPS on the AI CAN bus, or zed (the ZED 2i's, via its SDK)
  mounting_rpy_deg: [0.0, 0.0, 0.0]  # sensor -> body: roll, pitch, yaw (extrinsic x, y, z)
  calib_s: 2.0             # standstill at AS Ready that estimates gyro bias and tilt, s
magnetometer:              # calibrate on site (rotate the car through a full circle)
  hard_iron_ut: [0.0, 0.0, 0.0]
  soft_iron: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  declination_deg: 2.5     # central Europe; magnetic north east of true north
