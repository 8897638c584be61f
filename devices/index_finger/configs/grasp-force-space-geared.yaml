# Virtual grasp (paper §IV-B): the user closes the finger on an object at 30°, 30°,
# rendered with ForceSpace on the simulated finger with the geared, non-backdrivable actuator.
device:
  kind: sim
  description: ../device.yaml
  actuator: geared        # PWM duty; the host PI force loop makes it follow
  seed: 0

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
  force_loop: {kp: 0.006, ki: 10.0}   # m/s per N, m/s² per N (DESIGN §8)

safety:
  max_force_N: 25.0
  max_slew_N_per_s: 5000.0
  engage_time: 0.2
