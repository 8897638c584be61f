"""The simulated closed loop over a batch of trials: B simulated devices and their
controllers stepped together, one call per piece of the period for the whole batch.

- [`qprender.batch.sim`][qprender.batch.sim]: B simulators as one (their compiled period
  and sensors);
- [`qprender.batch.control`][qprender.batch.control]: the controller's kinematics, the
  scenarios' targets and the safety filter's armed path;
- [`qprender.batch.render`][qprender.batch.render]: the built-in strategies' QPs with a
  saturation and an energy tank, solved exactly.

The study's batch engine ([`qprender.app.study.batched`][qprender.app.study.batched]) runs
them; every piece is held against the per-trial object it batches (tests/test_batch.py).
"""
