# Virtual grasp (paper §IV-B), rendered with ForceSpace, over CAN: the host talks to the
# device emulator (the simulated finger behind the protocol of can.dbc) on python-can's
# in-process virtual bus, so this runs on any machine. Five nodes at 1 kHz do not fit one
# real classic CAN bus: use one bus per finger (docs/can-protocol.md). For real hardware, set interface,
# channel and bitrate of your adapter and drop the emulator section.
device:
  kind: can
  description: ../device.yaml
  dbc: ../../index_finger/can.dbc    # the finger module protocol, one node per finger
  interface: virtual
  channel: qprender-hand-demo        # in-process: no bandwidth limit (see docs/can-protocol.md)
  bitrate: 1000000
  timeout: 0.0025                    # s without a valid STATE frame: stale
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

solver:
  name: daqp

scenario:
  name: virtual_grasp
  limits_deg: [30.0, 30.0]

control:
  rate_hz: 1000

safety:
  max_force_N: 25.0
  max_slew_N_per_s: 5000.0
  engage_time: 0.2
