# --clock wall: the simulated mission in real time on the real transports. The simulator stays
# pure; two wire nodes in its actor put it on them: sim_rx polls the CAN bus (python-can
# udp_multicast, kept on this host: TTL 0 on the loopback interface, port derived from the run
# directory) and hands the AI's frames to the simulator before its step; sim_tx sends the VCU's
# frames and writes the GNSS receiver's bytes into a pty (run directory/gnss.pty) right after
# it. The CAN gateway opens the bus with its own 10 ms TX thread; the GNSS node reads the pty
# with pyserial (reconnecting with backoff until it exists). Applies to every mission.
clock: {mode: wall}
# the simulated VCU's 10 ms cycle and comms-loss timer run in the simulator's loop: real time
# too, as the VCU is its own computer on the car
groups:
  sim:
    realtime: {policy: fifo, priority: 60}
nodes:
  sim:
    inputs:
      can_tx: {from: sim_rx/can_tx, policy: queue, depth: 16, feedback: false}
  sim_rx:
    kind: sim_bridge_rx
    group: sim
    critical: false
    params: {channel: 239.74.163.20, udp_port: 0}
  sim_tx:
    kind: sim_bridge_tx
    group: sim
    critical: false
    params: {channel: 239.74.163.20, udp_port: 0, gnss_link: gnss.pty}
    inputs:
      can_rx: {from: sim/can_rx, policy: queue, depth: 16}
      serial: {from: sim/gnss_serial, policy: queue, depth: 8}
  gnss:
    # the ZED-F9P's output latency (sensors.yaml gnss.latency_s): fixes are stamped at
    # their measurement epoch, not at their arrival
    params: {source: serial, port: gnss.pty, latency_s: 0.05}
    inputs: {serial: null}
  can_gateway:
    params: {interface: udp_multicast, channel: 239.74.163.20, udp_port: 0}
    inputs: {can_rx: null}
