# Five copies of the index-finger SURROGATE side by side: n = 10 joints, m = 5 actuators,
# block-diagonal J. A surrogate, not a published hand.
name: hand-surrogate
description: >-
  Five surrogate finger modules (see devices/index_finger), one actuator each.

kinematics:
  model: hand
  fingers: 5
  finger:
    model: surrogate_finger     # default geometry of devices/index_finger

actuator:
  kind: geared
  force_limit_N: 30.0
  max_speed_m_s: 0.02
  stroke_m: {min: 0.0, max: 0.02}

sensors:
  stroke_m: {resolution: 1.0e-5, noise_std: 5.0e-6, range: {min: 0.0, max: 0.02}}
  force_N: {resolution: 0.01, noise_std: 0.05, range: {min: -50.0, max: 50.0}}
  potentiometer: {bits: 12, span_deg: 300.0, noise_std_deg: 0.02}
  fsr_N: {resolution: 0.01, noise_std: 0.02, range: {min: -20.0, max: 20.0}}   # a pad pair per ring: signed normal force
