"""Independent references used by the tests and benchmarks only (no package module imports them).

- ``lagrange``: the paper's own Lagrangian (Eq. 16-28), written from the paper
  with no Pinocchio and no ``rrc_rrs_pin.rrc_rrs.kinematics``;
- ``mjcf``: a hand-written MuJoCo model of the 2-RRC/1-RRS.
"""
