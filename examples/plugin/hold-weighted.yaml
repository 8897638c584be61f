# The plugin's strategy, scenario and device kind: the shipped finger, simulated with its
# measurements two control periods late.
# From the repository root, after `pip install ./examples/plugin`:
#   qprender validate examples/plugin/hold-weighted.yaml
#   qprender run examples/plugin/hold-weighted.yaml --no-log
device:
  kind: delayed_sim
  description: ../../devices/index_finger/device.yaml
  delay_periods: 2

strategy:
  name: weighted_force_space
  stiffness: 0.5
  weights: [1.0, 4.0]     # the PIP torque error counts four times the MCP's

constraints:
  - name: actuator_saturation
    limit: 25.0

scenario:
  name: hold_pose
  pose_deg: [25.0, 30.0]
  user_pose_deg: [15.0, 20.0]
  duration: 1.0

safety:
  max_force_N: 25.0
