# A small study that runs in about a minute on 2 cores (used by the tests): 2 subjects,
# shortened grasp and closed cycle, one 2 s tracking cycle, two sweep points. Same conditions as study.yaml.
device: ../device.yaml
seed: 0
subjects: 2
grasp:
  closing_time: 1.0
  duration: 1.5
cycle:
  closing_time: 1.0
  hold_time: 0.3
  opening_time: 1.0
  rest_time: 0.2
tracking:
  period: 2.0
  cycles: 1
sweep:
  stiffness: [0.25, 1.0]
