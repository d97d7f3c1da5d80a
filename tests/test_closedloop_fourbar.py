"""The generic layer on a planar four-bar, against its equation of motion derived by hand.

Crank AB (length a, angle theta), coupler BC (b, absolute angle phi), rocker
DC (c, angle psi), ground AD (d) along +X, angles from +X toward +Z, gravity
-Z. The loop a e^(i theta) + b e^(i phi) = d + c e^(i psi), differentiated
once and twice with respect to theta, gives the velocity coefficients
phi' = d phi / d theta, psi' and their derivatives phi'', psi'' from two 2x2
linear systems (below). Each link is a uniform bar (mass m, centroid at
mid-length, inertia m L^2 / 12 about it). With the generalized inertia

    I(theta) = sum_k m_k |r_k'|^2 + J_k w_k'^2,   r_k the centroid, w_k the link angle,

Lagrange's equation in theta alone is

    I theta_ddot + 1/2 I'(theta) theta_dot^2 + dV/dtheta = tau,
    I' = 2 sum_k (m_k r_k' . r_k'' + J_k w_k' w_k''),   dV/dtheta = g sum_k m_k z_k'.

Nothing of Pinocchio or of the library enters this route.
"""

import numpy as np
import pytest

from rrc_rrs_pin import closedloop

from .models.mechanisms import FOUR_BAR, four_bar
from .models.tree import GRAVITY

HAND_TOLERANCE = 1e-8  # relative: two exact routes in double precision; lcaba's measured damping gives ~1e-10


def _hand_model(theta: float):
    """Positions and first/second theta-derivatives of the coupler and rocker angles (hand-derived)."""
    a, b, c, d = FOUR_BAR["crank"], FOUR_BAR["coupler"], FOUR_BAR["rocker"], FOUR_BAR["ground"]
    B = a * np.array([np.cos(theta), np.sin(theta)])
    D = np.array([d, 0.0])
    # C is where the circles (B, b) and (D, c) meet, on the +Z side (the assembly used below).
    BD = D - B
    L = np.linalg.norm(BD)
    along = (b**2 - c**2 + L**2) / (2 * L)
    h = np.sqrt(b**2 - along**2)
    e = BD / L
    C = B + along * e + h * np.array([-e[1], e[0]])
    phi, psi = np.arctan2(*(C - B)[::-1]), np.arctan2(*(C - D)[::-1])
    # First derivative of the loop: -b sin(phi) phi' + c sin(psi) psi' = a sin(theta), b cos(phi) phi' - c cos(psi) psi' = -a cos(theta).
    A = np.array([[-b * np.sin(phi), c * np.sin(psi)], [b * np.cos(phi), -c * np.cos(psi)]])
    dphi, dpsi = np.linalg.solve(A, [a * np.sin(theta), -a * np.cos(theta)])
    # Second derivative: A [phi'', psi''] = [a cos(theta) + b cos(phi) phi'^2 - c cos(psi) psi'^2, a sin(theta) + b sin(phi) phi'^2 - c sin(psi) psi'^2].
    rhs = [
        a * np.cos(theta) + b * np.cos(phi) * dphi**2 - c * np.cos(psi) * dpsi**2,
        a * np.sin(theta) + b * np.sin(phi) * dphi**2 - c * np.sin(psi) * dpsi**2,
    ]
    ddphi, ddpsi = np.linalg.solve(A, rhs)
    return phi, psi, (1.0, dphi, dpsi), (0.0, ddphi, ddpsi)


def _hand_terms(theta: float):
    """(I, I', dV/dtheta) of the four-bar at crank angle theta."""
    a, b, c = FOUR_BAR["crank"], FOUR_BAR["coupler"], FOUR_BAR["rocker"]
    masses = FOUR_BAR["masses"]
    phi, psi, w1, w2 = _hand_model(theta)

    def unit(x):
        return np.array([np.cos(x), np.sin(x)])

    def perp(x):
        return np.array([-np.sin(x), np.cos(x)])

    # Centroids: crank a/2 e(theta); coupler a e(theta) + b/2 e(phi); rocker D + c/2 e(psi).
    r1 = (a / 2 * perp(theta), -a / 2 * unit(theta))
    r2 = (a * perp(theta) + b / 2 * perp(phi) * w1[1], -a * unit(theta) - b / 2 * unit(phi) * w1[1] ** 2 + b / 2 * perp(phi) * w2[1])
    r3 = (c / 2 * perp(psi) * w1[2], -c / 2 * unit(psi) * w1[2] ** 2 + c / 2 * perp(psi) * w2[2])
    lengths = (a, b, c)
    I = dI = dV = 0.0
    for m, L, (r_d, r_dd), w_d, w_dd in zip(masses, lengths, (r1, r2, r3), w1, w2):
        J = m * L**2 / 12
        I += m * r_d @ r_d + J * w_d**2
        dI += 2 * (m * r_d @ r_dd + J * w_d * w_dd)
        dV += GRAVITY * m * r_d[1]
    return I, dI, dV


@pytest.fixture(scope="module")
def mechanism(tmp_path_factory):
    spec = four_bar()
    urdf, closures = spec.write(tmp_path_factory.mktemp("four_bar"))
    return closedloop.load_mechanism(urdf, closures, visuals=False)


def _state(mech, theta: float):
    """Assembled q on the +Z branch: guess coupler and rocker angles from the hand solution."""
    phi, psi, _, _ = _hand_model(theta)
    guess = np.zeros(3)
    guess[mech.joint_index_q("coupler_joint")] = phi - theta
    guess[mech.joint_index_q("rocker_joint")] = psi
    return closedloop.assemble(mech, [theta], guess + 0.05).q  # off by 0.05 rad: Newton does the rest


@pytest.mark.parametrize("theta", [0.3, 1.7, 3.0, 4.4, 5.9])
def test_forward_dynamics_matches_the_hand_equation_of_motion(mechanism, theta):
    """theta_ddot from forward_dynamics equals (tau - I'/2 theta_dot^2 - V') / I at crank angles all round."""
    q = _state(mechanism, theta)
    phi, psi, _, _ = _hand_model(theta)
    assert q[mechanism.joint_index_q("rocker_joint")] == pytest.approx(psi, abs=1e-9)  # the branch of the hand model
    data = mechanism.create_data()
    theta_dot, tau = 2.5, 1.3
    v = closedloop.consistent_velocity(mechanism, data, q, [theta_dot])
    I, dI, dV = _hand_terms(theta)
    expected = (tau - 0.5 * dI * theta_dot**2 - dV) / I
    got = closedloop.forward_dynamics(mechanism, q, v, [tau]).theta_ddot[0]
    assert abs(got - expected) < HAND_TOLERANCE * max(1.0, abs(expected))


@pytest.mark.parametrize("theta", [0.9, 2.6, 5.1])
def test_inverse_dynamics_matches_the_hand_equation_of_motion(mechanism, theta):
    """tau from inverse_dynamics equals I theta_ddot + I'/2 theta_dot^2 + V'."""
    q = _state(mechanism, theta)
    data = mechanism.create_data()
    theta_dot, theta_ddot = -1.5, 7.0
    v = closedloop.consistent_velocity(mechanism, data, q, [theta_dot])
    a = closedloop.consistent_acceleration(mechanism, data, q, v, [theta_ddot])
    I, dI, dV = _hand_terms(theta)
    expected = I * theta_ddot + 0.5 * dI * theta_dot**2 + dV
    tau = closedloop.inverse_dynamics(mechanism, q, v, a).tau[0]
    assert abs(tau - expected) < HAND_TOLERANCE * max(1.0, abs(expected))


def test_static_torque_equals_virtual_work_by_finite_differences_of_v(mechanism):
    """At rest the torque is dV/dtheta; the hand V' agrees with a central difference of the hand V."""
    theta, h = 1.1, 1e-6
    q = _state(mechanism, theta)
    zero = np.zeros(3)
    tau = closedloop.inverse_dynamics(mechanism, q, zero, closedloop.consistent_acceleration(mechanism, mechanism.create_data(), q, zero, [0.0])).tau[0]

    def potential(x):
        a, b, c = FOUR_BAR["crank"], FOUR_BAR["coupler"], FOUR_BAR["rocker"]
        phi, psi, _, _ = _hand_model(x)
        heights = (a / 2 * np.sin(x), a * np.sin(x) + b / 2 * np.sin(phi), c / 2 * np.sin(psi))
        return GRAVITY * sum(m * z for m, z in zip(FOUR_BAR["masses"], heights))

    assert tau == pytest.approx((potential(theta + h) - potential(theta - h)) / (2 * h), rel=1e-7)
    assert tau == pytest.approx(_hand_terms(theta)[2], rel=1e-12)
