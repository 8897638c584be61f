# The paper's experiments in simulation (Sarac et al. 2018, §IV-B and §IV-C), on the
# surrogate index finger: `qprender study devices/index_finger/configs/study.yaml`.
# Every value below is the default; see docs/study.md for what each one means.
device: ../device.yaml
seed: 0
subjects: 8               # simulated subjects (paired over every condition)
rate_hz: 1000.0
stiffness: 0.5            # rendering stiffness k [N·m/rad]
force_limit_N: 25.0       # actuator saturation (every condition)
tank_capacity_J: 0.01     # EnergyTank of operational_space_rls_tank
tank_initial_J: 0.0001    # 0.1 mJ to start: an empty tank gives no force, so never absorbs
solver: daqp
force_lag_s: 0.002        # the simulated actuator's force lag (time constant) [s]

population:               # subjects are drawn uniformly from these (docs/simulator.md)
  stiffness: [0.03, 0.05] # passive joint stiffness [N·m/rad], per joint
  damping: [0.002, 0.01]  # [N·m·s/rad], per joint
  L1_mm: [42.0, 48.0]     # proximal phalanx
  L2_mm: [22.0, 28.0]     # middle phalanx

grasp:                    # §IV-B: close the finger on a virtual object, squeeze
  conditions: [force_space, operational_space, operational_space_rls,
               operational_space_rls_tank, actuator_space, naive]
  limits_deg: [30.0, 30.0]
  start_deg: [10.0, 10.0]
  squeeze_deg: [42.0, 50.0]
  closing_time: 2.0
  active_stiffness: 0.2   # the user's active stiffness toward their referent [N·m/rad]
  duration: 3.0

cycle:                    # closed grasp cycle: close onto a wall, hold, open, rest
  conditions: [force_space, operational_space, operational_space_rls,
               operational_space_rls_tank, actuator_space, naive]
  limits_deg: [30.0, 30.0]
  start_deg: [10.0, 10.0]
  squeeze_deg: [42.0, 50.0]
  closing_time: 2.0
  hold_time: 1.0
  opening_time: 2.0
  rest_time: 0.5
  active_stiffness: 0.2

tracking:                 # §IV-C: sinusoidal x_d, relaxed user
  conditions: [force_space, operational_space, operational_space_rls, actuator_space,
               actuator_space_avg, naive]
  period: 4.0
  cycles: 3
  inside:                 # along the poses the device can hold (PIP follows the curve)
    mcp_center_deg: 22.5
    mcp_amplitude_deg: 12.0
  beyond:                 # paper-like: asks for PIP poses the device cannot hold
    center_deg: [25.0, 30.0]
    amplitude_deg: [15.0, 20.0]

sweep:                    # errors and delivered energy against k
  stiffness: [0.1, 0.25, 0.5, 1.0, 2.0]
  conditions: [force_space, operational_space, actuator_space, naive]
  trajectory: inside
  cycles: 1
