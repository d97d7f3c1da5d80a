"""The closure rows are the exact derivative of the closure residual, on and off the closures.

An integrator's stages visit states 1e-8 to 1e-6 off the closures; there the
rows J and the drift Jdot v must still be dr/dq and d^2 r/dt^2, or the
accelerations are wrong in proportion to the residual (issue 14). Checked
by fourth-order central differences along q(s) = q (+) s v, on every test
mechanism (3D points, a 6D weld, a closure to the world) and the paper's.
"""

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop

from .models.welded_arm import welded_arm
from .test_closedloop_mechanisms import CASES

OFFSETS = (0.0, 1e-8, 1e-6)
"""Closure residual norms of the tested states [m, rad]: on the closures, and as far off as a stage goes."""

STEP = 1e-4
"""Finite-difference step along q (+) s v [s]: truncation h^4 ~ 1e-16, rounding eps/h ~ 1e-12."""

FD_TOLERANCE = 1e-9
"""Relative agreement of J v and Jdot v with the differences. The old rows were off by ~|r| |v|, i.e.
1e-6 relative at the 1e-6 offset, 1e-8 at 1e-8 (measured: see the test's printout on the old code)."""


def _load(name, tmp_path_factory):
    if name == "welded_arm":
        mech, q = welded_arm()
        return mech, q
    builder, yaml, theta, guess = CASES[name]
    urdf, closures = builder().write(tmp_path_factory.mktemp(name), yaml=yaml)
    mech = closedloop.load_mechanism(urdf, closures, visuals=False)
    q_guess = pin.neutral(mech.model)
    for joint, value in guess.items():
        q_guess[mech.joint_index_q(joint)] = value
    return mech, closedloop.assemble(mech, theta, q_guess).q


@pytest.fixture(scope="module", params=[*CASES, "welded_arm", "paper"])
def assembled(request, tmp_path_factory):
    """(name, mechanism, a configuration on its closures)."""
    if request.param == "paper":
        mech = request.getfixturevalue("mech")
        from rrc_rrs_pin.rrc_rrs import kinematics

        return "paper", mech, kinematics.inverse_kinematics(mech, np.array([0.02, 0.24, 0.1])).q
    return (request.param, *_load(request.param, tmp_path_factory))


def _off_closures(mech, q, offset, rng):
    """q moved along a random direction so that its residual norm is ``offset``."""
    if offset == 0.0:
        return q
    data = mech.create_data()
    direction = rng.normal(size=mech.model.nv)
    for _ in range(3):  # r is linear in the step to O(step^2): two corrections land within 1e-6 of offset
        size = np.linalg.norm(closedloop.closure_residual(mech, data, pin.integrate(mech.model, q, direction)))
        direction *= offset / size
    return pin.integrate(mech.model, q, direction)


def _derivative(f, h=STEP):
    """Fourth-order central difference of s -> f(s) at s = 0."""
    return (-f(2 * h) + 8 * f(h) - 8 * f(-h) + f(-2 * h)) / (12 * h)


@pytest.mark.parametrize("offset", OFFSETS)
def test_rows_and_drift_are_the_derivatives_of_the_residual(assembled, offset, rng):
    """J v = d r(q (+) s v)/ds and Jdot v = d (J v)/ds at s = 0, at states 0, 1e-8 and 1e-6 off the closures."""
    name, mech, q0 = assembled
    model, data = mech.model, mech.create_data()
    q = _off_closures(mech, q0, offset, rng)
    residual = np.linalg.norm(closedloop.closure_residual(mech, data, q))
    assert residual == pytest.approx(offset, rel=1e-3, abs=1e-12)  # assemblies reach 1e-12
    worst_J = worst_drift = 0.0
    for _ in range(3):
        v = rng.normal(size=model.nv)  # any velocity: the identity holds off J v = 0 too
        along = lambda s: pin.integrate(model, q, s * v)  # noqa: E731 -- constant v in the joints' tangent: a = 0
        fd_rate = _derivative(lambda s: closedloop.closure_residual(mech, data, along(s)))
        rate = closedloop.closure_jacobian(mech, data, q) @ v
        fd_drift = _derivative(lambda s: closedloop.closure_jacobian(mech, data, along(s)) @ v)
        drift = closedloop.closure_drift(mech, data, q, v)
        worst_J = max(worst_J, np.abs(rate - fd_rate).max() / np.abs(fd_rate).max())
        worst_drift = max(worst_drift, np.abs(drift - fd_drift).max() / np.abs(fd_drift).max())
    print(f"{name} at |r| = {residual:.1e}: J v relative error {worst_J:.1e}, Jdot v {worst_drift:.1e}")
    assert worst_J < FD_TOLERANCE
    assert worst_drift < FD_TOLERANCE


def test_residual_rows_match_pinocchios_jlog3():
    """The weld rows' Jlog3 (closed form and series) equals pin.Jlog3 across the series switch and large angles."""
    from rrc_rrs_pin.closedloop._closures import _jlog3

    rng = np.random.default_rng(3)
    for angle in (1e-9, 1e-4, 0.009, 0.011, 0.5, 2.0, 3.0):
        axis = rng.normal(size=3)
        r = angle * axis / np.linalg.norm(axis)
        assert np.abs(_jlog3(r) - pin.Jlog3(pin.exp3(r))).max() < 1e-13, angle
