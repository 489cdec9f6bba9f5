# The car file of the hardware-in-the-loop car (`fsactors hil`): the simulator in its own
# process on this host, on the transports a car has. `fsactors hil --mission M` first (it prints
# these), then `fsactors start --mission M --hardware car --car hil`. The values are
# `fsactors hil`'s defaults; change both together.
name: hil
can:                       # the VCU, RES and PCAN-GPS: python-can udp_multicast on this host
  interface: udp_multicast
  channel: 239.74.163.30   # fsactors hil --can-channel
  udp_port: 43130          # fsactors hil --can-port
gnss:
  port: /tmp/fsactors-hil/gnss   # the link to the simulated receiver's pty (--gnss-link)
  baud: 115200
  antenna_xy_m: [0.0, 0.0] # the simulated antenna sits at base_link
camera:                    # the MJPEG stream of side-by-side pairs (--camera-port)
  source: http://127.0.0.1:8764/stream.mjpg
  calibration: zed2i_360p  # what the stream renders (--camera)
detector:                  # this host also renders the stream: the detector's smaller input
  input_w: 320             # keeps the vision pipeline at the stream's rate on two cores
  input_h: 192
imu:                       # the simulated PCAN-GPS is mounted level, axes on the body's
  mounting_rpy_deg: [0.0, 0.0, 0.0]
  calib_s: 2.0
magnetometer:              # the simulated field has no iron effects and no declination
  hard_iron_ut: [0.0, 0.0, 0.0]
  soft_iron: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  declination_deg: 0.0
