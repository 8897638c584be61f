# A SURROGATE of the paper's underactuated index-finger module (Sarac et al. 2018): same
# topology and sensors, parameters designed and checked for qprender (DESIGN §8). The
# paper's own link lengths are not published; these are not "the Sarac parameters".
name: index-finger-surrogate
description: >-
  One finger (MCP, PIP), one geared linear actuator (stroke l_x) turning a crank on the
  dorsum, and a passive rocker (q_B, read by a potentiometer) pressing both phalanges
  through sliders. A surrogate of the paper's module.

kinematics:
  model: surrogate_finger
  geometry:               # mm and degrees inside the model; SI at the API
    L1: 45.0              # proximal phalanx
    L2: 25.0              # middle phalanx
    A: [0.0, 10.0]        # crank pivot on the dorsum
    crank: 70.0
    rho: [42.77, 22.59]   # rocker hinge radii
    beta_deg: [-172.86, -116.79]
    h: [12.0, 6.0]        # slider heights above the bone axes
    G: [-60.0, 20.0]      # actuator base pivot
    lever: 20.0           # actuator lever on the crank, at lever_angle_deg from it
    lever_angle_deg: 90.0
    stroke_offset: 55.61  # |C − G| at zero stroke
    theta_ref_deg: 15.0   # crank angle at zero stroke
    x_lower_deg: [0.0, 0.0]     # the workspace, clamped where J degenerates
    x_upper_deg: [45.0, 60.0]
    margin_deg: 5.0

actuator:
  kind: geared            # non-backdrivable; the stroke speed follows the PWM duty
  force_limit_N: 30.0
  max_speed_m_s: 0.02
  stroke_m: {min: 0.0, max: 0.02}

sensors:
  stroke_m: {resolution: 1.0e-5, noise_std: 5.0e-6, range: {min: 0.0, max: 0.02}}
  force_N: {resolution: 0.01, noise_std: 0.05, range: {min: -50.0, max: 50.0}}
  potentiometer: {bits: 12, span_deg: 300.0, noise_std_deg: 0.02}   # 0.073° per count
  fsr_N: {resolution: 0.01, noise_std: 0.02, range: {min: -20.0, max: 20.0}}   # a pad pair per ring: signed normal force
