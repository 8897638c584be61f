# A population study (docs/study.md, "A thousand subjects"): 1000 hypertonic subjects, the
# paper's ForceSpace against OperationalSpace with the subject's true K_st, along the poses
# the device can hold ('inside'), one cycle. It runs on the batch engine in minutes:
# `qprender study devices/index_finger/configs/study-population.yaml --jobs 2`
device: ../device.yaml
seed: 0
subjects: 1000

population:               # as study-hypertonic.yaml (its sources there)
  stiffness: [0.08, 0.30]
  pip_ratio: [2.0, 4.0]   # ASSUMED (study-hypertonic.yaml says why)
  coupling: [0.3, 0.6]    # ASSUMED
  damping: [0.002, 0.01]
  L1_mm: [42.0, 48.0]
  L2_mm: [22.0, 28.0]

grasp: null
cycle: null
tracking:
  conditions: [force_space, operational_space]
  trajectories: [inside]
  cycles: 1
sweep: null
