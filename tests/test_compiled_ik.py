"""The compiled inverse kinematics by assembly (closedloop._compiled_ik) against the numpy/Pinocchio route of
closedloop._task: the same damped Gauss-Newton, pose for pose, on the five-bar in its mode, the delta with its
platform's rotations held, and the 2-RRC/1-RRS with a rotation coordinate."""

import logging
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop import _compiled_ik
from rrc_rrs_pin.closedloop._task import Task, TaskKinematics
from rrc_rrs_pin.closedloop._template import load_template
from rrc_rrs_pin.closedloop._workspace import Branch, TaskMapper, grid_axes, task_map

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

SAME_Q = 1e-12
"""|q_compiled - q_numpy| of one pose: the same iteration, rounding only [rad, m]."""


def _five_bar():
    template = load_template(EXAMPLES / "five_bar" / "five_bar.template.toml")
    mech = template.load()
    task = Task("left_tip", ("x", "z"), length=0.3)
    guess = pin.neutral(mech.model)
    branch = Branch("out", template.modes["out"])
    guess[branch.bind(mech)[0]] = branch.bind(mech)[1]
    return mech, task, TaskKinematics(mech, task, compiled=False).solve([0.0, 0.4], guess).q, branch


def _delta():
    mech = load_template(EXAMPLES / "delta" / "delta.template.toml").load()
    task = Task("platform_centre", ("x", "y", "z"), length=0.2, held={"rx": 0.0, "ry": 0.0, "rz": 0.0})
    return mech, task, TaskKinematics(mech, task, compiled=False).solve([0.0, 0.0, -0.3], pin.neutral(mech.model)).q, None


def _rrc_rrs():
    from rrc_rrs_pin.rrc_rrs.kinematics import inverse_kinematics
    from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
    from rrc_rrs_pin.rrc_rrs.parameters import Parameters
    from rrc_rrs_pin.rrc_rrs.working_modes import PAPER_MODE

    logging.getLogger("rrc_rrs_pin.rrc_rrs.model").setLevel(logging.ERROR)  # the paper's known inertia note
    params = Parameters()
    mech = rrc_rrs_mechanism(params)
    home = inverse_kinematics(mech, np.array([0.0, 0.24, 0.0]), PAPER_MODE).q
    knees = {f"leg{i}_knee": float(home[mech.joint_index_q(f"leg{i}_knee")]) for i in (1, 2, 3)}
    return mech, Task("platform", ("x", "z", "rx"), length=params.b4), home, Branch("RRR", knees)


CASES = {"five_bar": _five_bar, "delta": _delta, "rrc_rrs": _rrc_rrs}


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    return request.param, *CASES[request.param]()


def test_the_kernel_takes_every_case(case):
    """Each mechanism runs on the compiled route (else the comparisons below would compare numpy with itself)."""
    _, mech, task, _, _ = case
    assert TaskKinematics(mech, task)._compiled is not None
    assert TaskKinematics(mech, task, compiled=False)._compiled is None


def test_compiled_solves_equal_the_numpy_route_pose_for_pose(case):
    """From home to scattered poses (near ones, far ones that take capped and damped steps, unreachable ones): the
    same poses converge, to the same q within 1e-12, in the same number of steps, with the same [J; T]."""
    name, mech, task, home, _ = case
    compiled, numpy_route = TaskKinematics(mech, task), TaskKinematics(mech, task, compiled=False)
    x0 = numpy_route.coordinates(home)
    rng = np.random.default_rng(7)
    spread = np.array([0.3 if c in ("rx", "ry", "rz") else 0.08 for c in task.coordinates])
    X = np.vstack([x0 + spread * rng.uniform(-1, 1, size=(20, len(x0))), x0 + 4 * spread * rng.uniform(-1, 1, size=(10, len(x0))),
                   x0 + [5.0] * len(x0)])  # fmt: skip
    guesses = np.repeat(home[None], len(X), axis=0)
    for k in range(20, 30):  # the far poses from guesses turned up to 1.5 rad off home in every joint: capped, rejected steps
        guesses[k] = pin.integrate(mech.model, home, 1.5 * rng.uniform(-1, 1, size=mech.model.nv))
    a, b = compiled.solve_many(X, guesses), numpy_route.solve_many(X, guesses)
    assert [p is None for p in a] == [p is None for p in b]
    solved = [(p, r) for p, r in zip(a, b) if p is not None]
    assert len(solved) >= 15 and a[-1] is None, name
    assert any(r.iterations >= 10 for _, r in solved), "no pose took the damped or capped steps"
    for p, r in solved:
        assert p.iterations == r.iterations
        np.testing.assert_allclose(p.q, r.q, rtol=0, atol=SAME_Q)
        np.testing.assert_allclose(p.jacobian, r.jacobian, rtol=0, atol=1e-10)
        assert p.residual <= 1e-11
    # The poses that do not converge too: the same steps, where each stops (a stall, or the damping's limit).
    runs = [kin._gauss_newton(X, guesses, 1e-11, 40) for kin in (compiled, numpy_route)]
    np.testing.assert_array_equal(runs[0][2], runs[1][2])
    # (an unreachable pose's residual where it stalls is a least-squares minimum reached by rank-deficient steps:
    # the routes' rounding shows there at 2e-9 relative)
    np.testing.assert_allclose(runs[0][1], runs[1][1], rtol=1e-7, atol=1e-14)


def test_compiled_maps_equal_the_numpy_route_cell_for_cell(case):
    """The flood over a grid: the same classes, the same assemblies to 1e-9, and kappa to 1e-9 by both routes
    wherever kappa is a well-conditioned function of q. It is not near an inverse singularity: at the delta's
    pose (0, 0, -0.2) the task basis has |H| = 2.8e6, and 3e-11 between the routes' q moves kappa by 1e-6."""
    name, mech, task, home, branch = case
    x0 = TaskKinematics(mech, task, compiled=False).coordinates(home)
    half = np.array([0.5 if c in ("rx", "ry", "rz") else 0.15 for c in task.coordinates])
    axes = grid_axes(np.column_stack([x0 - half, x0 + half]), [7] * len(x0))
    maps = []
    for compiled in (True, False):
        mapper = TaskMapper(mech, task, home, branch)
        mapper.kin = TaskKinematics(mech, task, compiled=compiled)
        maps.append(task_map(mapper, axes, 0.2))
    np.testing.assert_array_equal(maps[0].klass, maps[1].klass)
    np.testing.assert_allclose(maps[0].q, maps[1].q, rtol=0, atol=1e-9)
    kin = TaskKinematics(mech, task, compiled=False)
    reached = np.flatnonzero(maps[1].klass != 1)
    gains = np.array([kin.indices(maps[1].q[k]).inverse_gain for k in reached])
    well = reached[gains < 1e4]
    assert len(well) > 0.9 * len(reached)
    np.testing.assert_allclose(maps[0].conditioning[well], maps[1].conditioning[well], rtol=0, atol=1e-9)
    assert (maps[0].klass != 1).sum() > 20, name


def test_a_pose_the_kernel_cannot_take_is_solved_by_the_numpy_route(monkeypatch):
    """Poses the kernel reports FAILED (its log3 near a half turn, say) come back as the numpy route solves them,
    whatever the kernel left in its arrays."""
    mech, task, home, _ = _five_bar()
    compiled = TaskKinematics(mech, task)
    real = compiled._compiled.solve_many

    def failing(*args, **kwargs):
        Q, norms, steps, jacobians, status, count = real(*args, **kwargs)
        Q[::2], norms[::2], steps[::2], jacobians[::2], status[::2] = np.nan, np.inf, 0, np.nan, _compiled_ik.FAILED
        return Q, norms, steps, jacobians, status, count

    monkeypatch.setattr(compiled._compiled, "solve_many", failing)
    X = TaskKinematics(mech, task, compiled=False).coordinates(home) + np.random.default_rng(2).uniform(-0.05, 0.05, size=(6, 2))
    guesses = np.repeat(home[None], len(X), axis=0)
    expected = TaskKinematics(mech, task, compiled=False).solve_many(X, guesses)
    for p, r in zip(compiled.solve_many(X, guesses), expected):
        assert p.iterations == r.iterations
        np.testing.assert_allclose(p.q, r.q, rtol=0, atol=SAME_Q)


@pytest.mark.parametrize("m, n, rank", [(6, 4, 4), (4, 6, 4), (21, 24, 18), (21, 24, 21), (15, 9, 7), (5, 5, 2)])
def test_the_minimum_norm_step_is_lstsq(m, n, rank):
    """The complete orthogonal decomposition's step equals numpy's lstsq (SVD, cut-off eps max(m, n) s_max) on
    rank-deficient systems of both shapes, consistent or not; the damped step equals the SVD formula."""
    rng = np.random.default_rng(m * 100 + n + rank)
    A = rng.normal(size=(m, rank)) @ rng.normal(size=(rank, n)) * np.exp(rng.uniform(-3, 3, size=n))  # scaled columns
    z = np.zeros
    w = _compiled_ik.IkWork(z(m), z((m, n)), z(m), z((m, n)), z((6, n)), z((m, n)), z(m), z(n, np.int64), z((n, n + 1)), z(n),
                            z((n, n)), z((n, n)), z((n, 1)), z(n), z(n), z(1))  # fmt: skip
    for e in (A @ rng.normal(size=n), rng.normal(size=m)):
        _compiled_ik.ik_kernel("_minimum_norm_step")(A, e, np.finfo(float).eps * max(m, n), w)
        expected = np.linalg.lstsq(A, -e, rcond=None)[0]
        np.testing.assert_allclose(w.step, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
        mu2 = 1e-4 * np.abs(A).max() ** 2
        assert _compiled_ik.ik_kernel("_damped_step")(A, e, mu2, w)
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        np.testing.assert_allclose(w.step, -Vt.T @ (s / (s * s + mu2) * (U.T @ e)), rtol=0, atol=1e-10 * np.abs(w.step).max())


def test_compiled_task_rates_equal_the_numpy_route(case):
    """v and a along a cycloid of the end frame by the kernel equal the stacked pseudo-inverse route's, and a is
    the path's acceleration by central differences of v (an independent check of the drift terms)."""
    from rrc_rrs_pin.closedloop._trajectory import Cycloid, task_motion, task_rates_many

    name, mech, task, home, _ = case
    compiled, numpy_route = TaskKinematics(mech, task), TaskKinematics(mech, task, compiled=False)
    x0 = numpy_route.coordinates(home)
    step = np.array([0.2 if c in ("rx", "ry", "rz") else 0.04 for c in task.coordinates])
    path = Cycloid(x0 - step, x0 + step, 0.5)
    t = np.linspace(0.0, 0.5, 41)
    motion = task_motion(numpy_route, path, t, home)
    _, x_dot, x_ddot = path.sample(t)
    V, A = task_rates_many(compiled, motion.q, x_dot, x_ddot)
    scale = max(1.0, np.abs(motion.a).max())
    np.testing.assert_allclose(V, motion.v, rtol=0, atol=1e-10)
    np.testing.assert_allclose(A, motion.a, rtol=0, atol=1e-9 * scale)
    h = 1e-5
    for k in (10, 20, 30):
        ahead, behind = (task_motion(compiled, path, np.array([t[k] + s]), motion.q[k]) for s in (h, -h))
        np.testing.assert_allclose((ahead.v[0] - behind.v[0]) / (2 * h), A[k], rtol=0, atol=1e-5 * scale)


def test_a_path_is_one_compiled_chain_and_stops_where_numpy_does(case, monkeypatch):
    """solve_path: each pose from the last one's assembly, equal to the numpy route's; a pose the kernel cannot
    take is solved by the numpy route and the chain goes on from it; an unreachable pose is refused with its index."""
    name, mech, task, home, _ = case
    compiled, numpy_route = TaskKinematics(mech, task), TaskKinematics(mech, task, compiled=False)
    x0 = numpy_route.coordinates(home)
    step = np.array([0.2 if c in ("rx", "ry", "rz") else 0.04 for c in task.coordinates])
    X = x0 + np.linspace(-1, 1, 15)[:, None] * step
    expected = numpy_route.solve_path(X, home)
    path = compiled.solve_path(X, home)
    np.testing.assert_array_equal(path.iterations, expected.iterations)
    np.testing.assert_allclose(path.q, expected.q, rtol=0, atol=SAME_Q)
    np.testing.assert_allclose(path.jacobian, expected.jacobian, rtol=0, atol=1e-10)
    real = compiled._compiled.solve_many

    def failing_at_5(X, held, Q, *args, chain=False):  # the kernel gives up at the path's sixth pose
        Q_out, norms, steps, jacobians, status, count = real(X[: min(5, len(X))], held, Q[: min(5, len(X))], *args, chain=chain)
        return Q_out, norms, steps, jacobians, status, count if len(X) > 5 else len(X)

    monkeypatch.setattr(compiled._compiled, "solve_many", failing_at_5)
    np.testing.assert_allclose(compiled.solve_path(X, home).q, expected.q, rtol=0, atol=SAME_Q)
    monkeypatch.undo()
    far = X.copy()
    far[9] = x0 + 50 * step
    for kin in (compiled, numpy_route):
        with pytest.raises(closedloop.ClosureError) as error:
            kin.solve_path(far, home)
        assert error.value.index == 9
