# A two-process hardware-in-the-loop bench on one machine: the device emulator (the
# firmware contract on the simulated finger) in its own process and clock, the host in
# another, linked by SLCAN (the serial protocol of USB-CAN adapters) over a pseudo-terminal.
# No network is used. In one terminal:   qprender emulate bench-slcan.yaml
# and in another:                        qprender run bench-slcan.yaml
# The emulator creates `channel` as a link to its pseudo-terminal. The host runs exactly as
# it would on real hardware (paced, host clock, arming handshake, watchdogs). SLCAN costs
# about 0.9 ms per host step here, so the bench runs at 200 Hz.
device:
  kind: can
  description: ../device.yaml
  interface: slcan
  channel: /tmp/qprender-bench-slcan
  bitrate: 1000000
  options: {sleep_after_open: 0, timeout: 0}   # a pseudo-terminal: no adapter reset, no blocking reads
  timeout: 0.015                     # s without a valid STATE frame: stale (3 periods)
  emulator:
    actuator: force_source
    seed: 0
    heartbeat_timeout: 0.05          # s of host silence before the firmware zeroes the force

strategy:
  name: force_space
  stiffness: 0.5          # N·m/rad

constraints:
  - name: actuator_saturation
    limit: 25.0           # N

scenario:
  name: virtual_grasp
  limits_deg: [30.0, 30.0]

control:
  rate_hz: 200

safety:
  max_force_N: 25.0
  engage_time: 0.2
  stale_after: 0.015
  # a VM stalls 14–90 ms now and then: 9 periods (45 ms) in a row, still under the
  # firmware's 50 ms heartbeat timeout, before the host trips on deadline misses
  max_deadline_misses: 9
