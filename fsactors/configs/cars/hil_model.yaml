# The hardware-in-the-loop car of cars/hil.yaml with modelled perception: `fsactors hil
# --perception model` sends the simulator's cone observations over UDP on 127.0.0.1 instead of
# streaming the camera, for a computer that cannot run the camera and detector in real time.
# Then `fsactors start --mission M --hardware car --car hil_model`.
name: hil_model
can:
  interface: udp_multicast
  channel: 239.74.163.30   # fsactors hil --can-channel
  udp_port: 43130          # fsactors hil --can-port
gnss:
  port: /tmp/fsactors-hil/gnss   # fsactors hil --gnss-link
  baud: 115200
  antenna_xy_m: [0.0, 0.0]
perception:
  source: cone_link
  cone_link_port: 43131    # fsactors hil --cone-port
imu:
  mounting_rpy_deg: [0.0, 0.0, 0.0]
  calib_s: 2.0
magnetometer:
  hard_iron_ut: [0.0, 0.0, 0.0]
  soft_iron: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
  declination_deg: 0.0
