"""Tests of tests.oracles.lagrange, the paper's own dynamics (Eq. 10-28).

Everything here is checked against a route that does not share code with the
module: the closure equations written out again, a numerical forward map
(Newton on Eq. 10-12 with a finite-difference Jacobian), a direct body sum of
Eq. 23 with finite-difference velocities, and the energy balance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.oracles import lagrange
from rrc_rrs_pin.errors import ParameterError, SingularConfigurationError, UnreachablePoseError
from rrc_rrs_pin.rrc_rrs.parameters import PAPER
from rrc_rrs_pin.rrc_rrs.working_modes import PAPER_MODE, WorkingMode

# --- tolerances, each with its reason -------------------------------------
IK_TOL = 1e-12
"""[m] Closed-form IK: Eq. 10-12 hold to round-off on 0.2 m lengths (~1e-16)."""
FK_TOL = 1e-14
"""[m] The test's Newton forward map converges to round-off on Eq. 10-12."""
FD_STEP = 1e-6
"""[rad] Central-difference step on theta: truncation ~1e-12 * q''', round-off ~1e-16 / 1e-6."""
FD_TOL = 1e-7
"""Absolute tolerance on first derivatives (A..F are O(1)) from FD_STEP central differences."""
FD2_STEP = 1e-5
"""[rad] Step for differencing analytic first derivatives: their own round-off is ~1e-15."""
FD2_TOL = 1e-6
"""Tolerance on second derivatives, relative to max(1, |value|): FD2_STEP truncation ~1e-10 * q''''."""
BODY_SUM_STEP = 1e-5
"""Step along a pose direction for the body-velocity finite differences of Eq. 23."""
BODY_SUM_RTOL = 1e-8
"""Relative tolerance of 2T (Eq. 23, FD velocities) against theta_dot^T J-hat theta_dot.

Both sides use the same FD theta_dot, so only the body velocities' error counts:
truncation ~ step^2 ~ 1e-10, round-off ~ eps * 0.2 m / step ~ 1e-11 relative."""
TIME_STEP = 1e-4
"""[s] Step of the 4th-order time differences along the fast motion (3 Hz): error ~ (w h)^4 / 30 ~ 1e-11."""
ENERGY_RTOL = 1e-10
"""Power balance tolerance, relative to the largest |tau . theta_dot| (~100 W): round-off
~ eps * 30 J / 1e-4 s ~ 1e-10 W, truncation ~ (w h)^4 / 30 ~ 1e-12 relative."""
RATE_RTOL = 1e-9
"""Tolerance of analytic theta rates and accelerations against 4th-order time differences of the IK."""
GRAD_TOL = 1e-7
"""[N m] Gradient of V by central differences: round-off ~ eps * 25 J / 1e-6 rad ~ 5e-9."""
LINEAR_TOL = 1e-12
"""Relative tolerance of identities that are exact in exact arithmetic (no differencing involved)."""

B1, B2, B3, B4 = PAPER.b1, PAPER.b2, PAPER.b3, PAPER.b4
L1 = np.array([PAPER.l11, PAPER.l21, PAPER.l31])
L2 = np.array([PAPER.l12, PAPER.l22, PAPER.l32])


# --- independent helpers ---------------------------------------------------
def paper_trajectory(count: int) -> np.ndarray:
    """The screening motion of Eq. 30 (T1 = 20 s), sampled at ``count`` times: (count, 3)."""
    t1 = 20.0
    t = np.linspace(0.0, t1, count)
    s = t / t1 - np.sin(2 * np.pi * t / t1) / (2 * np.pi)
    return np.column_stack([-0.1 * s + 0.05, 0.12 * s + 0.18, np.pi * (s - 0.5) / 9])


def random_poses(rng: np.random.Generator, count: int) -> np.ndarray:
    """Poses around the paper's workspace (x_p +-60 mm, z_p 170..310 mm, gamma +-0.2 rad)."""
    return np.column_stack(
        [rng.uniform(-0.06, 0.06, count), rng.uniform(0.17, 0.31, count), rng.uniform(-0.2, 0.2, count)]
    )


def closure_residual(theta: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Eq. 10-12 as residuals, written out again here: q = (alpha_1..3, x_p, z_p, gamma), (N, 6)."""
    a1, a2, a3, x, z, g = q.T
    t1, t2, t3 = theta.T
    return np.column_stack(
        [
            L1[0] * np.cos(t1) + L2[0] * np.cos(a1) - (x + B3 - B1),
            L1[0] * np.sin(t1) + L2[0] * np.sin(a1) - z,
            L1[1] * np.cos(t2) + L2[1] * np.cos(a2) - (B4 * np.cos(g) - B2),
            L1[1] * np.sin(t2) + L2[1] * np.sin(a2) - (z + B4 * np.sin(g)),
            L1[2] * np.cos(t3) + L2[2] * np.cos(a3) - (B2 - B4 * np.cos(g)),
            L1[2] * np.sin(t3) + L2[2] * np.sin(a3) - (z - B4 * np.sin(g)),
        ]
    )


def forward_map(theta: np.ndarray, q_start: np.ndarray) -> np.ndarray:
    """Solve Eq. 10-12 for q given theta by Newton's method with a finite-difference Jacobian."""
    q = q_start.copy()
    step = 1e-7
    for _ in range(30):
        residual = closure_residual(theta, q)
        jac = np.empty((q.shape[0], 6, 6))
        for a in range(6):
            dq = np.zeros(6)
            dq[a] = step
            jac[:, :, a] = (closure_residual(theta, q + dq) - closure_residual(theta, q - dq)) / (2 * step)
        delta = np.linalg.solve(jac, residual[..., None])[..., 0]
        q -= delta
        if np.max(np.abs(delta)) < 1e-15:
            break
    assert np.max(np.abs(closure_residual(theta, q))) < FK_TOL
    return q


def state(poses: np.ndarray, mode=PAPER_MODE) -> tuple[np.ndarray, np.ndarray]:
    """Return theta (N, 3) and q (N, 6) at the given poses, from the module's IK."""
    theta, alpha = lagrange.leg_angles(PAPER, poses, mode)
    return theta, np.column_stack([alpha, poses])


def perturbed_poses(theta, q, step):
    """Poses at theta +- step e_k, from the numerical forward map: two arrays (3, N, 3), [k, n, :]."""
    plus, minus = [], []
    for k in range(3):
        e = np.zeros(3)
        e[k] = step
        plus.append(forward_map(theta + e, q)[:, 3:])
        minus.append(forward_map(theta - e, q)[:, 3:])
    return np.array(plus), np.array(minus)


def fast_motion(t: np.ndarray, rng_seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A fast smooth screening motion (2-4 Hz harmonics about a centre pose): pose, rate, acceleration."""
    rng = np.random.default_rng(rng_seed)
    centre = np.array([0.0, 0.24, 0.0])
    amplitude = np.array([0.03, 0.035, 0.12])  # [m, m, rad]
    freq = rng.uniform(2.0, 4.0, (2, 3))  # two harmonics per coordinate [Hz]
    phase = rng.uniform(0, 2 * np.pi, (2, 3))
    weight = np.array([0.7, 0.3])[:, None]
    w = 2 * np.pi * freq
    arg = w[None] * t[:, None, None] + phase[None]
    pose = centre + amplitude * (weight * np.sin(arg)).sum(axis=1)
    rate = amplitude * (weight * w * np.cos(arg)).sum(axis=1)
    acc = -amplitude * (weight * w**2 * np.sin(arg)).sum(axis=1)
    return pose, rate, acc


def time_derivative(f, t: np.ndarray, h: float = TIME_STEP) -> np.ndarray:
    """4th-order central difference of f(t) (vectorised over t)."""
    return (-f(t + 2 * h) + 8 * f(t + h) - 8 * f(t - h) + f(t - 2 * h)) / (12 * h)


# --- inverse kinematics ----------------------------------------------------
def test_ik_satisfies_closure_and_alpha_range_along_paper_trajectory():
    """Along Eq. 30 the IK satisfies Eq. 10-12 to 1e-12 m and every alpha_i lies in (pi/2, pi)."""
    poses = paper_trajectory(401)
    theta, q = state(poses)
    assert np.max(np.abs(closure_residual(theta, q))) < IK_TOL
    alpha = q[:, :3]
    assert np.all(alpha > np.pi / 2) and np.all(alpha < np.pi)


def test_ik_every_working_mode_closes_and_picks_its_knee():
    """In all 8 modes Eq. 10-12 hold, each knee is on its mode's side, and LEFT swaps theta and alpha."""
    poses = random_poses(np.random.default_rng(1), 50)
    theta_r, alpha_r = lagrange.leg_angles(PAPER, poses, PAPER_MODE)
    # Leg-plane targets (u, w) of Eq. 10-12, relative to B_i.
    x, z, gamma = poses.T
    u = np.column_stack([x + B3 - B1, B4 * np.cos(gamma) - B2, B2 - B4 * np.cos(gamma)])
    w = np.column_stack([z, z + B4 * np.sin(gamma), z - B4 * np.sin(gamma)])
    for mode in WorkingMode.all():
        theta, alpha = lagrange.leg_angles(PAPER, poses, mode)
        assert np.max(np.abs(closure_residual(theta, np.column_stack([alpha, poses])))) < IK_TOL
        for i, knee in enumerate(mode):
            # (B_iP_i) x (B_iC_i) < 0: the knee C_i is clockwise of the reach line, on its +u side (RIGHT).
            cross = u[:, i] * np.sin(theta[:, i]) - w[:, i] * np.cos(theta[:, i])
            assert np.all(knee.kappa_sign * cross > 0)
            if knee.kappa_sign > 0:  # LEFT
                np.testing.assert_allclose(theta[:, i], alpha_r[:, i], atol=IK_TOL)
                np.testing.assert_allclose(alpha[:, i], theta_r[:, i], atol=IK_TOL)


def test_ik_single_pose_matches_batch_row():
    """A (3,) pose gives (3,) angles equal to the corresponding row of a batch."""
    poses = random_poses(np.random.default_rng(2), 5)
    theta, alpha = lagrange.leg_angles(PAPER, poses)
    theta1, alpha1 = lagrange.leg_angles(PAPER, poses[3])
    assert theta1.shape == (3,) and alpha1.shape == (3,)
    np.testing.assert_array_equal(theta1, theta[3])
    np.testing.assert_array_equal(alpha1, alpha[3])


# --- derivatives of q(theta) -----------------------------------------------
@pytest.mark.parametrize("mode_name", ["RRR", "LRL", "RLL"])
def test_partial_derivatives_match_finite_differences_of_forward_map(mode_name):
    """A_i ... F_i equal central differences of a numerical forward map theta -> q."""
    mode = WorkingMode.from_name(mode_name)
    poses = random_poses(np.random.default_rng(3), 8)
    theta, q = state(poses, mode)
    derivs = lagrange.partial_derivatives(PAPER, poses, mode)
    analytic = np.stack([derivs[key] for key in "ABCDEF"], axis=1)  # (N, 6, 3)
    numeric = np.empty_like(analytic)
    for k in range(3):
        e = np.zeros(3)
        e[k] = FD_STEP
        numeric[:, :, k] = (forward_map(theta + e, q) - forward_map(theta - e, q)) / (2 * FD_STEP)
    assert np.max(np.abs(analytic - numeric)) < FD_TOL
    # Structure of the mechanism: legs 2-3 alone fix z_p and gamma, so theta_1 moves neither.
    for key in "BCEF":
        assert np.max(np.abs(derivs[key][:, 0])) < LINEAR_TOL


@pytest.mark.parametrize("mode_name", ["RRR", "LRL"])
def test_second_partial_derivatives_match_finite_differences(mode_name):
    """d^2 q / d theta_j d theta_k equal central differences of the analytic A..F and are symmetric in (j, k)."""
    mode = WorkingMode.from_name(mode_name)
    poses = random_poses(np.random.default_rng(4), 6)
    theta, q = state(poses, mode)
    second = lagrange.second_partial_derivatives(PAPER, poses, mode)
    plus, minus = perturbed_poses(theta, q, FD2_STEP)
    for key in "ABCDEF":
        analytic = second[key]  # (N, 3, 3)
        numeric = np.stack(
            [
                (lagrange.partial_derivatives(PAPER, plus[k], mode)[key]
                 - lagrange.partial_derivatives(PAPER, minus[k], mode)[key]) / (2 * FD2_STEP)
                for k in range(3)
            ],
            axis=-1,
        )  # fmt: skip
        scale = np.maximum(1.0, np.abs(numeric))
        assert np.max(np.abs(analytic - numeric) / scale) < FD2_TOL, key
        np.testing.assert_allclose(analytic, np.swapaxes(analytic, -1, -2), atol=LINEAR_TOL * scale.max())


def test_theta_rates_invert_the_D_E_F_jacobian():
    """[D; E; F] theta_rates(pose_dot) = pose_dot: the rate map and the implicit derivatives agree."""
    rng = np.random.default_rng(5)
    poses = random_poses(rng, 20)
    pose_dot = rng.normal(size=(20, 3))
    derivs = lagrange.partial_derivatives(PAPER, poses)
    jac = np.stack([derivs["D"], derivs["E"], derivs["F"]], axis=1)  # (N, 3 pose, 3 theta)
    theta_dot = lagrange.theta_rates(PAPER, poses, pose_dot)
    back = np.einsum("nij,nj->ni", jac, theta_dot)
    np.testing.assert_allclose(back, pose_dot, atol=LINEAR_TOL)


def test_theta_rates_and_accelerations_match_time_differences_of_ik():
    """Along a fast motion, theta_rates and theta_accelerations equal time differences of the IK."""
    t = np.random.default_rng(6).uniform(0.0, 1.0, 40)
    pose, rate, acc = fast_motion(t)

    def theta_of(tt):
        return lagrange.leg_angles(PAPER, fast_motion(tt)[0])[0]

    def rate_of(tt):
        p_, r_, _ = fast_motion(tt)
        return lagrange.theta_rates(PAPER, p_, r_)

    theta_dot = lagrange.theta_rates(PAPER, pose, rate)
    theta_ddot = lagrange.theta_accelerations(PAPER, pose, rate, acc)
    num_dot = time_derivative(theta_of, t)
    num_ddot = time_derivative(rate_of, t)
    assert np.max(np.abs(theta_dot - num_dot)) < RATE_RTOL * np.abs(theta_dot).max()
    assert np.max(np.abs(theta_ddot - num_ddot)) < RATE_RTOL * np.abs(theta_ddot).max()


# --- generalized inertia (Eq. 23, 25) --------------------------------------
def body_kinetic_energy(poses: np.ndarray, direction: np.ndarray, mode, h: float):
    """2T of Eq. 23 over all bodies, with velocities from central differences along a pose direction.

    Returns (2T, theta_dot) for a motion pose(s) = pose + s * direction at s = 0.
    """

    def bodies(s):
        pose = poses + s * direction
        theta, alpha = lagrange.leg_angles(PAPER, pose, mode)
        x, z, gamma = pose.T
        zero = np.zeros_like(x)
        t1, t2, t3 = theta.T
        a1, a2, a3 = alpha.T
        l11, l21, l31 = L1
        l12, l22, l32 = L2
        # World centroids (X, Y, Z), Eq. 16-21, and the platform centre P.
        centroids = {
            "11": np.column_stack([l11 / 2 * np.cos(t1) + B1, zero, l11 / 2 * np.sin(t1)]),
            "12": np.column_stack([l11 * np.cos(t1) + l12 / 2 * np.cos(a1) + B1, zero,
                                   l11 * np.sin(t1) + l12 / 2 * np.sin(a1)]),
            "21": np.column_stack([zero, l21 / 2 * np.cos(t2) + B2, l21 / 2 * np.sin(t2)]),
            "22": np.column_stack([zero, l21 * np.cos(t2) + l22 / 2 * np.cos(a2) + B2,
                                   l21 * np.sin(t2) + l22 / 2 * np.sin(a2)]),
            "31": np.column_stack([zero, l31 / 2 * np.cos(t3) - B2, l31 / 2 * np.sin(t3)]),
            "32": np.column_stack([zero, l31 * np.cos(t3) + l32 / 2 * np.cos(a3) - B2,
                                   l31 * np.sin(t3) + l32 / 2 * np.sin(a3)]),
            "0": np.column_stack([x, zero, z]),
        }  # fmt: skip
        # Each body's rotation angle about its joint axis (the platform's is gamma about X).
        angles = {"11": t1, "12": a1, "21": t2, "22": a2, "31": t3, "32": a3, "0": gamma}
        return centroids, angles, theta

    cp, ap, tp = bodies(h)
    cm, am, tm = bodies(-h)
    two_t = np.zeros(poses.shape[0])
    for name in cp:
        v = (cp[name] - cm[name]) / (2 * h)
        omega = (ap[name] - am[name]) / (2 * h)
        if name == "0":
            mass, inertia = PAPER.m0, PAPER.Jx
        else:
            leg, link = int(name[0]), int(name[1])
            mass, inertia = PAPER.link_mass(leg, link), PAPER.link_inertia(leg, link)
        two_t += mass * np.einsum("ni,ni->n", v, v) + inertia * omega**2
    return two_t, (tp - tm) / (2 * h)


@pytest.mark.parametrize("mode_name", ["RRR", "LLR"])
def test_lagrangian_inertia_equals_direct_body_sum_of_eq23(mode_name):
    """theta_dot^T J-hat theta_dot (printed Eq. 25) equals 2T of Eq. 23 summed over all seven bodies."""
    mode = WorkingMode.from_name(mode_name)
    rng = np.random.default_rng(8)
    poses = random_poses(rng, 10)
    inertia = lagrange.lagrangian_inertia(PAPER, poses, mode)
    for _ in range(8):  # 8 random directions per pose: more than the 6 entries of a symmetric 3x3
        direction = rng.normal(size=(10, 3)) * np.array([0.1, 0.1, 0.5])
        two_t, theta_dot = body_kinetic_energy(poses, direction, mode, BODY_SUM_STEP)
        quadratic = np.einsum("ni,nij,nj->n", theta_dot, inertia, theta_dot)
        np.testing.assert_allclose(quadratic, two_t, rtol=BODY_SUM_RTOL)
        kinetic = lagrange.kinetic_energy(PAPER, poses, theta_dot, mode)
        np.testing.assert_allclose(2 * kinetic, quadratic, rtol=LINEAR_TOL)


def test_lagrangian_inertia_is_symmetric_positive_definite():
    """J-hat is symmetric and positive definite on random poses and along Eq. 30."""
    poses = np.vstack([random_poses(np.random.default_rng(9), 200), paper_trajectory(201)])
    inertia = lagrange.lagrangian_inertia(PAPER, poses)
    np.testing.assert_array_equal(inertia, np.swapaxes(inertia, -1, -2))
    assert np.linalg.eigvalsh(inertia).min() > 0.0


def test_inertia_12_and_13_are_negative_along_paper_trajectory():
    """J-hat_12 and J-hat_13 are negative along Eq. 30 (Table 2 lists their absolute values)."""
    inertia = lagrange.lagrangian_inertia(PAPER, paper_trajectory(201))
    assert np.all(inertia[:, 0, 1] < 0) and np.all(inertia[:, 0, 2] < 0)


def test_single_pose_outputs_have_single_shapes():
    """A (3,) pose gives (3,3) J-hat, (3,3,3) dJ-hat, (3,) torques and scalar energies."""
    pose, rate = np.array([0.01, 0.25, 0.05]), np.array([0.1, -0.2, 0.3])
    assert lagrange.lagrangian_inertia(PAPER, pose).shape == (3, 3)
    assert lagrange.lagrangian_inertia_derivatives(PAPER, pose).shape == (3, 3, 3)
    assert lagrange.partial_derivatives(PAPER, pose)["A"].shape == (3,)
    assert lagrange.second_partial_derivatives(PAPER, pose)["A"].shape == (3, 3)
    assert lagrange.gravity_torques(PAPER, pose).shape == (3,)
    assert lagrange.lagrangian_torques(PAPER, pose, rate, rate).shape == (3,)
    assert lagrange.kinetic_energy(PAPER, pose, rate).shape == ()
    assert lagrange.potential_energy(PAPER, pose).shape == ()


# --- velocity terms and energy ---------------------------------------------
def test_inertia_derivatives_and_christoffel_terms_match_finite_differences():
    """Analytic dJ-hat/d theta, and the Christoffel velocity terms, equal those from differences of J-hat."""
    rng = np.random.default_rng(10)
    poses = random_poses(rng, 8)
    theta, q = state(poses)
    plus, minus = perturbed_poses(theta, q, FD_STEP)
    numeric = np.stack(
        [(lagrange.lagrangian_inertia(PAPER, plus[k]) - lagrange.lagrangian_inertia(PAPER, minus[k]))
         / (2 * FD_STEP) for k in range(3)],
        axis=-1,
    )  # fmt: skip
    analytic = lagrange.lagrangian_inertia_derivatives(PAPER, poses)
    assert np.max(np.abs(analytic - numeric)) < FD_TOL

    theta_dot = rng.normal(size=(8, 3))
    christoffel = 0.5 * (numeric + np.einsum("nikj->nijk", numeric) - np.einsum("njki->nijk", numeric))
    expected = np.einsum("nijk,nj,nk->ni", christoffel, theta_dot, theta_dot)
    got = lagrange.velocity_torques(PAPER, poses, theta_dot)
    # Each Gamma_ijk carries at most 1.5 FD_TOL of error, and nine of them enter each c_i.
    assert np.max(np.abs(got - expected)) < 1.5 * 9 * FD_TOL * np.abs(theta_dot).max() ** 2
    # Spot check against one printed coefficient: tau_1's theta_dot_2^2 term of Eq. 26
    # is dJ12/d theta_2 - 1/2 dJ22/d theta_1.
    e2 = np.zeros((8, 3))
    e2[:, 1] = 1.0
    c_22 = lagrange.velocity_torques(PAPER, poses, e2)[:, 0]
    np.testing.assert_allclose(c_22, analytic[:, 0, 1, 1] - 0.5 * analytic[:, 1, 1, 0], atol=LINEAR_TOL)


def test_energy_balance_along_fast_motion():
    """Along a fast smooth motion d(T + V)/dt = tau . theta_dot, with tau = J-hat theta_ddot + c + g."""
    t = np.random.default_rng(11).uniform(0.0, 1.0, 60)

    def energy(tt):
        pose, rate, _ = fast_motion(tt)
        theta_dot = lagrange.theta_rates(PAPER, pose, rate)
        return lagrange.kinetic_energy(PAPER, pose, theta_dot) + lagrange.potential_energy(PAPER, pose)

    pose, rate, acc = fast_motion(t)
    theta_dot = lagrange.theta_rates(PAPER, pose, rate)
    theta_ddot = lagrange.theta_accelerations(PAPER, pose, rate, acc)
    tau = lagrange.lagrangian_torques(PAPER, pose, theta_dot, theta_ddot)
    power = np.einsum("ni,ni->n", tau, theta_dot)
    d_energy = time_derivative(energy, t)
    assert np.max(np.abs(d_energy - power)) < ENERGY_RTOL * np.abs(power).max()
    # The motion really exercises the inertial terms, not only gravity.
    gravity_power = np.einsum("ni,ni->n", lagrange.gravity_torques(PAPER, pose), theta_dot)
    assert np.abs(power - gravity_power).max() > 0.5 * np.abs(gravity_power).max()


# --- gravity ----------------------------------------------------------------
def test_gravity_torques_equal_gradient_of_potential():
    """The g-terms of Eq. 26-28 equal a central-difference gradient of V (Eq. 24) in theta."""
    poses = random_poses(np.random.default_rng(12), 8)
    theta, q = state(poses)
    plus, minus = perturbed_poses(theta, q, FD_STEP)
    numeric = np.stack(
        [(lagrange.potential_energy(PAPER, plus[k]) - lagrange.potential_energy(PAPER, minus[k])) / (2 * FD_STEP)
         for k in range(3)],
        axis=-1,
    )  # fmt: skip
    assert np.max(np.abs(lagrange.gravity_torques(PAPER, poses) - numeric)) < GRAD_TOL


def test_gravity_with_light_links_is_platform_weight_by_virtual_work():
    """With near-massless links, tau_g = m0 g dz_p/d theta = m0 g E_i (virtual work on the platform alone)."""
    light = 1e-9  # [kg] Parameters require positive masses
    params = PAPER.replace(**{f"m{i}{j}": light for i in (1, 2, 3) for j in (1, 2)})
    poses = random_poses(np.random.default_rng(13), 20)
    expected = params.m0 * params.g * lagrange.partial_derivatives(params, poses)["E"]
    links_bound = 6 * light * params.g * 0.4 * 10  # six light links, each |dz/d theta| < 10 * 0.4 m
    np.testing.assert_allclose(lagrange.gravity_torques(params, poses), expected, atol=links_bound)


def test_potential_energy_hand_value_at_symmetric_pose():
    """At x_p = b1 - b3, z_p = 0.2 m, gamma = 0 every leg is equilateral, and V equals m g z summed by hand."""
    pose = np.array([B1 - B3, 0.2, 0.0])  # every target at distance 0.2 m straight above B_i
    # theta_i = 90 deg - 60 deg = 30 deg, alpha_i = 150 deg (equilateral B_i C_i P_i, knee on +u side).
    theta, alpha = lagrange.leg_angles(PAPER, pose)
    np.testing.assert_allclose(theta, np.radians(30.0), atol=IK_TOL)
    np.testing.assert_allclose(alpha, np.radians(150.0), atol=IK_TOL)
    z_lower, z_upper = 0.05, 0.15  # [m] mid-heights of links at 30 deg and from C_i (0.1 m) to P_i (0.2 m)
    m = PAPER
    expected = m.g * ((m.m11 + m.m21 + m.m31) * z_lower + (m.m12 + m.m22 + m.m32) * z_upper + m.m0 * 0.2)
    assert math.isclose(float(lagrange.potential_energy(PAPER, pose)), expected, rel_tol=LINEAR_TOL)


# --- errors -----------------------------------------------------------------
def test_unreachable_pose_names_leg_pose_and_excess():
    """A pose beyond leg 2's reach raises UnreachablePoseError naming leg 2, the pose and the excess."""
    pose = (B1 - B3, 0.38, 0.3)  # leg 1 straight up at 0.38 m (fine); leg 2's target at ~0.4155 m
    u2, w2 = B4 * math.cos(0.3) - B2, 0.38 + B4 * math.sin(0.3)
    with pytest.raises(UnreachablePoseError) as info:
        lagrange.leg_angles(PAPER, pose)
    error = info.value
    assert error.leg == 2
    assert error.pose == pytest.approx(pose)
    assert error.excess == pytest.approx(math.hypot(u2, w2) - 0.4, abs=1e-12)
    message = str(error)
    assert "leg 2" in message and "(0.07, 0.38, 0.3)" in message and "at most 0.4 m" in message
    with pytest.raises(UnreachablePoseError) as info:  # the mirror pose overreaches leg 3
        lagrange.lagrangian_inertia(PAPER, (B1 - B3, 0.38, -0.3))
    assert info.value.leg == 3


def test_batch_error_names_the_bad_sample():
    """In a batch, the error names the first bad sample's index."""
    poses = paper_trajectory(10)
    poses[6, 1] = 0.6
    with pytest.raises(UnreachablePoseError, match=r"sample 6 of 10") as info:
        lagrange.gravity_torques(PAPER, poses)
    assert info.value.index == 6


def test_stretched_and_folded_legs_raise_singular():
    """A leg at full stretch, or folded onto its base joint, raises SingularConfigurationError, never NaN."""
    u = -math.sqrt(0.4**2 - 0.3**2)  # leg 1's target exactly 0.4 m from B1
    with pytest.raises(SingularConfigurationError, match=r"leg 1 is stretched"):
        lagrange.leg_angles(PAPER, (u + B1 - B3, 0.3, 0.0))
    with pytest.raises(SingularConfigurationError, match=r"leg 1 is folded"):
        lagrange.leg_angles(PAPER, (B1 - B3, 0.0, 0.5))


def test_forward_singularity_raises_where_theta_does_not_fix_the_platform():
    """With link C1P1 vertical, the IK works but A..F (and J-hat) raise SingularConfigurationError."""
    theta1 = 0.3  # [rad] then C1P1 straight up, alpha_1 = pi/2
    u, w = PAPER.l11 * math.cos(theta1), PAPER.l11 * math.sin(theta1) + PAPER.l12
    pose = (u + B1 - B3, w, 0.0)
    theta, alpha = lagrange.leg_angles(PAPER, pose)
    assert theta[0] == pytest.approx(theta1, abs=1e-12) and alpha[0] == pytest.approx(np.pi / 2, abs=1e-12)
    for function in (lagrange.partial_derivatives, lagrange.lagrangian_inertia, lagrange.gravity_torques):
        with pytest.raises(SingularConfigurationError, match=r"C1P1 is vertical"):
            function(PAPER, pose)


def test_malformed_inputs_raise_parameter_error():
    """Wrong shapes, mismatched sample counts and non-finite values raise ParameterError."""
    with pytest.raises(ParameterError, match=r"shape"):
        lagrange.leg_angles(PAPER, [0.0, 0.25])
    with pytest.raises(ParameterError, match=r"finite"):
        lagrange.leg_angles(PAPER, [0.0, float("nan"), 0.0])
    with pytest.raises(ParameterError, match=r"samples"):
        lagrange.velocity_torques(PAPER, paper_trajectory(4), np.zeros((3, 3)))
