"""The compiled route of the reduced dynamics (closedloop._compiled) against Pinocchio and against the Python route.

Independent routes: Pinocchio's own closure kinematics (``closure_residual``,
``closure_jacobian``, ``closure_drift`` on pin.computeJointJacobians and
frame accelerations), ``pin.crba`` and ``pin.rnea`` for the projected
dynamics, and the Python route of ``simulate_reduced`` and ``rollout``
(Pinocchio calls stage by stage) for whole runs.
"""

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop import _compiled

from .models import partial
from .test_closedloop_reduced import case, tracking_law  # noqa: F401  (the module-scoped fixture of the five mechanisms)

TERMS_TOLERANCE = 1e-12  # relative: H^T M H and H^T rnea against crba and rnea; measured 1e-16 to 1e-15
CLOSURE_TOLERANCE = 1e-12  # [m, rad]: the kernel's assembly, basis and bias on Pinocchio's closures; measured 1e-13
ROUTE_TOLERANCE = 1e-10  # [rad, N m]: compiled against Python runs over 1 s; measured 1e-15 to 3e-12 (tau)


def _one_point(coords, x, x_dot):
    tree = _compiled.tree_of(coords.mech)
    scratch = _compiled.one_run(_compiled.new_scratch(tree, coords), 0)
    status = _compiled.kernel("_point")(tree, scratch, x, x_dot, coords.rank, coords.tol, _compiled.NEWTON_STEPS)
    point = scratch.point
    return tree, scratch, point.q.copy(), point.v.copy(), point.H.copy(), point.a0.copy(), status


def test_every_test_mechanism_has_the_compiled_route(case):
    name, mech, _, coords = case
    assert _compiled.unsupported_reason(mech) is None, name


def test_kernel_point_meets_pinocchios_closures(case, rng):
    """The kernel's q closes every loop, J H = 0 and S H = I, J a0 + Jdot v = 0, with Pinocchio's closure kinematics."""
    name, mech, q_ref, coords = case
    x = mech.actuator_angles(q_ref) + 0.01 * rng.normal(size=coords.size)
    x_dot = rng.normal(size=coords.size)
    *_, q, v, H, a0, status = _one_point(coords, x, x_dot)
    assert status == _compiled.OK
    data = mech.create_data()
    assert np.abs(closedloop.closure_residual(mech, data, q)).max() <= CLOSURE_TOLERANCE
    J = closedloop.closure_jacobian(mech, data, q)
    assert np.abs(J @ H).max() <= CLOSURE_TOLERANCE * max(1.0, np.abs(H).max())
    assert np.array_equal(H[mech.actuated_v], np.eye(coords.size))
    assert np.abs(v - H @ x_dot).max() <= 1e-15 * max(1.0, np.abs(v).max())
    assert np.abs(J @ a0 + closedloop.closure_drift(mech, data, q, v)).max() <= 1e-10


def test_kernel_terms_are_crba_and_rnea_projected(case, rng):
    """H^T M H and H^T rnea(q, v, a0) from the kernel's bodies equal pin.crba's and pin.rnea's, projected on its H."""
    name, mech, q_ref, coords = case
    x = mech.actuator_angles(q_ref) + 0.01 * rng.normal(size=coords.size)
    tree, scratch, q, v, H, a0, status = _one_point(coords, x, rng.normal(size=coords.size))
    assert status == _compiled.OK
    _compiled.kernel("_bias_pass")(tree.joints, tree.bodies, scratch.kin, a0, H, scratch.body, scratch.step.b)
    data = mech.create_data()
    M = pin.crba(mech.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    Mx, b = H.T @ M @ H, H.T @ pin.rnea(mech.model, data, q, v, a0)
    print(f"{name}: |dMx| {np.abs(scratch.step.Mx - Mx).max():.2g}, |db| {np.abs(scratch.step.b - b).max():.2g}")
    assert np.abs(scratch.step.Mx - Mx).max() <= TERMS_TOLERANCE * np.abs(Mx).max()
    assert np.abs(scratch.step.b - b).max() <= TERMS_TOLERANCE * max(1.0, np.abs(b).max())


@pytest.mark.parametrize("integrator", ["rk4", "semi_implicit_euler", "dopri5"])
def test_compiled_and_python_runs_agree(case, integrator):
    """One second under a tracking law: the compiled run equals the Python route's (x, q, tau, drift)."""
    name, mech, q_ref, coords = case
    theta0 = mech.actuator_angles(q_ref)
    law, _ = tracking_law(coords, theta0, 1.0)
    options = dict(dt=1e-3, duration=1.0, integrator=integrator)
    fast = closedloop.simulate_reduced(coords, theta0, np.zeros(coords.size), law, compiled=True, **options)
    slow = closedloop.simulate_reduced(coords, theta0, np.zeros(coords.size), law, compiled=False, **options)
    print(f"{name} {integrator}: |dx| {np.abs(fast.x - slow.x).max():.2g}, |dtau| {np.abs(fast.tau - slow.tau).max():.2g}")
    for field in ("x", "x_dot", "q", "v", "tau"):
        a, b = getattr(fast, field), getattr(slow, field)
        assert a.shape == b.shape and np.abs(a - b).max() <= ROUTE_TOLERANCE * max(1.0, np.abs(b).max()), field
    assert fast.closure_drift <= 1e-11 and abs(fast.closure_drift - slow.closure_drift) <= 1e-12


def test_compiled_rollout_equals_python_rollout_and_single_runs(case, rng):
    """B runs with their own gains and starts: compiled = Python route, and each run = its single compiled run."""
    name, mech, q_ref, coords = case
    theta0 = mech.actuator_angles(q_ref)
    law, _ = tracking_law(coords, theta0, 0.2)
    B, n = 4, coords.size
    X0 = theta0 + 0.01 * rng.normal(size=(B, n))
    kp, kd = float(law.kp[0]) * rng.uniform(0.5, 1.5, B), float(law.kd[0]) * rng.uniform(0.5, 1.5, B)
    batch_law = closedloop.FeedForwardPD(mech, law.t0, law.step, *(t[..., 0] for t in law.tables), kp, kd)
    options = dict(dt=1e-3, duration=0.2, integrator="rk4")
    fast = closedloop.rollout(coords, X0, np.zeros((B, n)), batch_law, compiled=True, **options)
    slow = closedloop.rollout(coords, X0, np.zeros((B, n)), batch_law, compiled=False, **options)
    assert fast.completed.all() and slow.completed.all()
    for field in ("x", "x_dot", "theta", "theta_dot", "tau"):
        assert np.abs(getattr(fast, field) - getattr(slow, field)).max() <= ROUTE_TOLERANCE, field
    for b in (0, B - 1):
        single = closedloop.FeedForwardPD(mech, law.t0, law.step, *(t[..., 0] for t in law.tables), kp[b], kd[b])
        run = closedloop.simulate_reduced(coords, X0[b], np.zeros(n), single, compiled=True, **options)
        assert np.abs(run.x - fast.x[b]).max() <= 1e-12 and np.abs(run.tau - fast.tau[b]).max() <= 1e-12


def test_a_run_the_kernel_stops_is_rerun_by_python(tmp_path):
    """A passive swing into the five-bar's direct singularity: the kernel stops, Python raises its own SimulationError."""
    from .test_closedloop_mechanisms import CASES

    builder, yaml, theta, guess = CASES["five_bar"]
    mech = closedloop.load_mechanism(*builder().write(tmp_path, yaml=yaml), visuals=False)
    q_guess = pin.neutral(mech.model)
    for joint, value in guess.items():
        q_guess[mech.joint_index_q(joint)] = value
    q = closedloop.assemble(mech, theta, q_guess).q
    coords = closedloop.ActuatedCoordinates(mech, q)
    n = coords.size
    limp = closedloop.FeedForwardPD(mech, 0.0, 1.0, np.zeros((2, n)), np.zeros((2, n)), np.zeros((2, n)), 0.0, 0.0)
    theta = np.array(theta)
    runs = _compiled.run_batch(coords, limp, theta[None], np.zeros((1, n)), _compiled_tableau(), 1e-3, 3000)
    assert runs.status[0] != _compiled.OK  # the chord Newton cannot follow the fold: the kernel stops
    python = None
    try:
        closedloop.simulate_reduced(coords, theta, np.zeros(n), limp, dt=1e-3, duration=3.0, compiled=False)
    except closedloop.SimulationError as error:
        python = error
    assert python is not None
    with pytest.raises(closedloop.SimulationError) as auto:
        closedloop.simulate_reduced(coords, theta, np.zeros(n), limp, dt=1e-3, duration=3.0)
    assert str(auto.value) == str(python)
    assert "reaches a direct singularity" in str(python) and isinstance(python.cause, closedloop.SingularConfigurationError)
    assert np.array_equal(auto.value.partial.x, python.partial.x)


def _compiled_tableau():
    from rrc_rrs_pin.closedloop._integrators import RK4

    return RK4


def test_compiled_true_refuses_what_the_kernel_cannot_take(case, tmp_path):
    """compiled=True with a plain function law, or on a partial closure, is one ParameterError line naming why."""
    name, mech, q_ref, coords = case
    theta0 = mech.actuator_angles(q_ref)

    def law(t, q, v):
        return np.zeros(coords.size)

    with pytest.raises(closedloop.ParameterError, match="the law is function, not FeedForwardPD"):
        closedloop.simulate_reduced(coords, theta0, np.zeros(coords.size), law, dt=1e-3, duration=0.01, compiled=True)
    # ... and without compiled=True it simply takes the Python route
    run = closedloop.simulate_reduced(coords, theta0, np.zeros(coords.size), law, dt=1e-3, duration=0.01)
    assert run.x.shape == (11, coords.size)


def test_a_partial_closure_has_no_compiled_route(tmp_path):
    """The distance-rod delta (partial closures) runs by Python under compiled=None, and compiled=True says why not."""
    mech = closedloop.load_mechanism(*partial.distance_delta(tmp_path), visuals=False)
    reason = _compiled.unsupported_reason(mech)
    assert reason is not None and "partial" in reason


@pytest.mark.parametrize("integrator", ["rk4", "semi_implicit_euler"])
def test_the_paper_mechanism_prismatic_joints_and_weld_run_compiled_as_in_python(integrator):
    """The 2-RRC/1-RRS on ActuatedCoordinates: prismatic (cylinder) joints, a 3d and a 6d closure, which the five
    test mechanisms do not all have. Its compiled run equals the Python route's over 0.3 s."""
    from rrc_rrs_pin.rrc_rrs import kinematics
    from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
    from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory

    mech = rrc_rrs_mechanism()
    assert _compiled.unsupported_reason(mech) is None
    assert {mech.model.joints[j].shortname() for j in range(1, mech.model.njoints)} >= {"JointModelPX"}
    assert {c.rows for c in mech.closures} == {3, 6}
    q, _ = kinematics.trajectory_state(mech, CycloidTrajectory(), 3.0)
    coords = closedloop.ActuatedCoordinates(mech, q)
    theta0 = mech.actuator_angles(q)
    t = np.linspace(0.0, 0.3, 601)
    phase = np.outer(t, np.pi * np.arange(1, 4))
    w = np.pi * np.arange(1, 4)
    x, x_dot, x_ddot = theta0 + 0.01 * (1 - np.cos(phase)), 0.01 * w * np.sin(phase), 0.01 * w**2 * np.cos(phase)
    law = closedloop.FeedForwardPD.tracking(coords, t, x, x_dot, x_ddot, 200.0, 20.0)
    options = dict(dt=1e-3, duration=0.3, integrator=integrator)
    fast = closedloop.simulate_reduced(coords, theta0, np.zeros(3), law, compiled=True, **options)
    slow = closedloop.simulate_reduced(coords, theta0, np.zeros(3), law, compiled=False, **options)
    for field in ("x", "q", "v", "tau"):
        a, b = getattr(fast, field), getattr(slow, field)
        assert np.abs(a - b).max() <= ROUTE_TOLERANCE * max(1.0, np.abs(b).max()), field
    assert np.abs(fast.x - x[::2]).max() < 1e-3  # and it tracks the reference


def _partition_work(m, n, r):
    k = n - r
    z = np.zeros
    part = _compiled.PartitionWork(z((m, n)), z((r, r)), z(r, np.int64), z((r, k)), z((n, k)), z((k, k)), z((k, k)), z(r),
                                   z((k, 1)), z((m, n)), z(1))  # fmt: skip
    return part, np.arange(m), np.arange(n)


def _matrix_of_rank(rng, m, n, r, dependent_rows=0):
    """An (m, n) matrix of rank r whose last ``dependent_rows`` rows are combinations of the others."""
    A = rng.normal(size=(m - dependent_rows, r)) @ rng.normal(size=(r, n))
    return np.vstack([A, rng.normal(size=(dependent_rows, m - dependent_rows)) @ A]) if dependent_rows else A


@pytest.mark.parametrize("m, n, r, dependent", [(15, 21, 15, 0), (6, 8, 6, 0), (6, 7, 6, 0), (3, 2, 2, 1), (5, 7, 4, 1)])
def test_partition_solves_as_the_pseudo_inverse(rng, m, n, r, dependent):
    """The partition's LU gives J_p^+ b (minimum norm) and J_p's null space, also after J_p moves under a fixed
    partition (the LU's row swaps then differ from the identity), against numpy's pinv and SVD."""
    swaps = 0
    J = _matrix_of_rank(rng, m, n, r, dependent)
    part, rows, cols = _partition_work(m, n, r)
    _compiled.kernel("_partition")(J, r, rows, cols, part.E)
    for moved in range(6):
        Jp = J if moved == 0 else J + 0.3 * _matrix_of_rank(rng, m, n, r, dependent) * (dependent == 0)
        assert _compiled.kernel("_factor_partition")(Jp, r, rows, cols, part) > 0.0
        swaps += int(np.any(part.piv != np.arange(r)))
        if n > r:
            assert np.abs(Jp @ part.N).max() <= 1e-12 * np.abs(Jp).max() and np.linalg.matrix_rank(part.N) == n - r
        for _ in range(3):
            b = Jp @ rng.normal(size=n)
            out, any_solution = np.zeros(n), np.zeros(n)
            _compiled.kernel("_solve_partition")(part, r, rows, cols, b, out, True)
            _compiled.kernel("_solve_partition")(part, r, rows, cols, b, any_solution, False)
            assert np.abs(out - np.linalg.pinv(Jp) @ b).max() <= 1e-11 * max(1.0, np.abs(out).max())
            assert np.abs(Jp @ any_solution - b).max() <= 1e-11 * max(1.0, np.abs(b).max())
    if dependent == 0 and r > 2:
        assert swaps > 0  # the moved matrices did exercise the LU's row swaps


def _certify(Jp, reference, r):
    m, n = Jp.shape
    part, rows, cols = _partition_work(m, n, r)
    _compiled.kernel("_partition")(reference, r, rows, cols, part.E)
    part.Jref[:] = reference
    part.bounds[0] = np.linalg.svd(reference, compute_uv=False)[r - 1]
    _compiled.kernel("_factor_partition")(Jp, r, rows, cols, part)
    return _compiled.kernel("_rank_certified")(Jp, r, rows, cols, part)


def _svd_rank(Jp):
    s = np.linalg.svd(Jp, compute_uv=False)
    return int(np.sum(s > _compiled.RANK_TOLERANCE * max(s[0], 1.0)))


def test_rank_certificate_never_vouches_for_a_changed_rank(rng):
    """Walking J_p's smallest kept singular value down to 1e-14: wherever the certificate holds, the SVD's rank
    is still r, and it stops holding before the rank drops (its conditioning bound stays below the true one)."""
    m, n, r = 6, 8, 6
    U, _ = np.linalg.qr(rng.normal(size=(m, m)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    singular = np.linspace(2.0, 0.5, m)
    reference = U @ np.diag(singular) @ V[:, :m].T
    held = []
    for smallest in np.geomspace(0.5, 1e-14, 40):
        s = singular.copy()
        s[-1] = smallest
        Jp = U @ np.diag(s) @ V[:, :m].T
        certified, conditioning = _certify(Jp, reference, r)
        if certified:
            assert _svd_rank(Jp) == r and conditioning <= smallest / s[0] * (1 + 1e-12)
        held.append(certified)
    assert held[0] and not held[-1]


def test_rank_certificate_sees_a_dependent_row_become_independent(rng):
    """Rows outside the partition's block (a planar mechanism's out-of-plane row): exactly dependent, certified;
    pulled off the others' span by 1e-6, the SVD counts one more rank and the certificate refuses."""
    m, n, r = 5, 7, 4
    Jp = _matrix_of_rank(rng, m, n, r, dependent_rows=1)
    assert _certify(Jp, Jp, r)[0] and _svd_rank(Jp) == r
    tilted = Jp.copy()
    tilted[-1] += 1e-6 * rng.normal(size=n)
    assert _svd_rank(tilted) == r + 1
    assert not _certify(tilted, Jp, r)[0]
