"""MJCF in: each imported mechanism against MuJoCo itself, on the same file.

MuJoCo's own quantities are the independent route: ``mj_fullM`` against
``pin.crba``, ``qfrc_bias`` against rnea, the equality rows of ``efc_pos``
against the closure residual, and forward dynamics against an exact KKT
solve on MuJoCo's own point Jacobians (``mj_jac``, ``mj_jacDot``) at the
equalities' anchors, read from MuJoCo's compiled ``eq_data``.
"""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop import ParameterError

from .models import mjcf_models

MUJOCO_TOLERANCE = 1e-10
"""Agreement of M [kg m^2] and the bias forces [N m] with MuJoCo's (issue 17's acceptance)."""

KKT_TOLERANCE = 1e-8
"""Agreement of the accelerations with the exact KKT solve on MuJoCo's Jacobians, relative to |a| (acceptance) [-]."""

RESIDUAL_TOLERANCE = 1e-12
"""Agreement of the closure residual with MuJoCo's equality rows [m, rad]."""

START = {
    "four_bar": ([0.4], {"coupler_joint": 0.5}),
    "delta": ([0.1, -0.05, 0.2], {}),
    "weld_leg": ([0.2, -0.4, 0.1, -0.1], {}),
}


@pytest.fixture(scope="module", params=list(mjcf_models.MODELS))
def imported(request, tmp_path_factory):
    """(name, mechanism, MjModel) of each MJCF test model."""
    path = mjcf_models.write(request.param, tmp_path_factory.mktemp("mjcf"))
    mech = closedloop.load_mechanism(path)
    return request.param, mech, mech.mujoco_coordinates.model


def _mj_state(mech, m, q, v):
    coords = mech.mujoco_coordinates
    d = mujoco.MjData(m)
    d.qpos[:] = coords.qpos(q)
    d.qvel[:] = coords.velocity_map(q) @ v
    mujoco.mj_forward(m, d)
    return d


def _pinocchio_ordered_full_M(mech, m, q, v):
    """MuJoCo's mj_fullM of the file at Pinocchio's (q, v), in Pinocchio's velocity order."""
    d = _mj_state(mech, m, q, v)
    M_mj = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M_mj)
    T = mech.mujoco_coordinates.velocity_map(q)
    return T.T @ M_mj @ T, d, T


def _random_state(mech, rng):
    q = pin.integrate(mech.model, pin.neutral(mech.model), rng.normal(scale=0.5, size=mech.model.nv))
    return q, rng.normal(size=mech.model.nv)


def test_mass_matrix_and_bias_match_mujoco(imported, rng):
    """pin.crba = mj_fullM and rnea(q, v, 0) = qfrc_bias to 1e-10 at random states (two top-level bodies kept)."""
    name, mech, m = imported
    assert mech.model.nv == m.nv and mech.model.nq == m.nq
    data = mech.create_data()
    worst_M = worst_h = 0.0
    for _ in range(5):
        q, v = _random_state(mech, rng)
        M_mj, d, T = _pinocchio_ordered_full_M(mech, m, q, v)
        M = pin.crba(mech.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        worst_M = max(worst_M, np.abs(M - M_mj).max())
        worst_h = max(worst_h, np.abs(pin.rnea(mech.model, data, q, v, np.zeros(m.nv)) - T.T @ d.qfrc_bias).max())
    print(f"{name}: |M - M_mj| {worst_M:.1e}, |h - bias_mj| {worst_h:.1e}")
    assert worst_M < MUJOCO_TOLERANCE and worst_h < MUJOCO_TOLERANCE


def _equality_rows(m, d):
    """MuJoCo's equality residuals per equality id: efc_pos of its rows."""
    rows = {}
    for i in range(d.nefc):
        if d.efc_type[i] == mujoco.mjtConstraint.mjCNSTR_EQUALITY:
            rows.setdefault(int(d.efc_id[i]), []).append(float(d.efc_pos[i]))
    return {k: np.array(v) for k, v in rows.items()}


def test_closure_residual_matches_mujocos_equality_rows(imported, rng):
    """At qpos0 and at random states, p1 - p2 equals MuJoCo's connect/weld position rows; a weld's rotation agrees too.

    A weld's orientation row in MuJoCo is the vector part of q2^-1 q1 q_rel,
    sin(angle/2) times the axis in body2's axes; the closure's is
    log3(R1 R2^T) = angle times the axis in world axes.
    """
    name, mech, m = imported
    data = mech.create_data()
    states = [(mech.mujoco_coordinates.q(m.qpos0), np.zeros(m.nv))] + [_random_state(mech, rng) for _ in range(3)]
    for k, (q, v) in enumerate(states):
        d = _mj_state(mech, m, q, v)
        rows = _equality_rows(m, d)
        r = closedloop.closure_residual(mech, data, q)
        start = 0
        for e, closure in enumerate(mech.closures):
            mine, theirs = r[start : start + closure.rows], rows[e]
            start += closure.rows
            assert np.abs(mine[:3] - theirs[:3]).max() < RESIDUAL_TOLERANCE, (name, k, closure.name)
            if closure.rows == 6:
                R2 = d.xmat[m.eq_obj2id[e]].reshape(3, 3)
                half_sine = np.linalg.norm(theirs[3:])
                angle = np.linalg.norm(mine[3:])
                assert abs(np.sin(angle / 2) - half_sine) < RESIDUAL_TOLERANCE
                if half_sine > 1e-9:  # the same axis, in body2's axes
                    assert np.abs(R2.T @ mine[3:] / angle - theirs[3:] / half_sine).max() < 1e-9
        if k == 0:
            print(f"{name}: residual at qpos0 {np.abs(r).max():.2e} (MuJoCo's {max(np.abs(x).max() for x in rows.values()):.2e})")


def _mujoco_kkt(mech, m, q, v, tau):
    """The exact constrained acceleration from MuJoCo's M, bias and point Jacobians at the equality anchors."""
    d = _mj_state(mech, m, q, v)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    rows, drift = [], []
    for e in range(m.neq):
        points = []
        for side, obj in ((0, m.eq_obj1id[e]), (1, m.eq_obj2id[e])):
            jacp, jacr, jdp, jdr = (np.zeros((3, m.nv)) for _ in range(4))
            if m.eq_objtype[e] == mujoco.mjtObj.mjOBJ_SITE:
                body, point = m.site_bodyid[obj], d.site_xpos[obj]
            else:
                body = obj
                weld = m.eq_type[e] == mujoco.mjtEq.mjEQ_WELD
                local = m.eq_data[e][3:6] if (side == 0) == weld else m.eq_data[e][0:3]
                point = d.xpos[body] + d.xmat[body].reshape(3, 3) @ local
            mujoco.mj_jac(m, d, jacp, jacr, point, body)
            mujoco.mj_jacDot(m, d, jdp, jdr, point, body)
            points.append((jacp, jacr, jdp, jdr))
        (p1, r1, dp1, dr1), (p2, r2, dp2, dr2) = points
        rows.append(p1 - p2)
        drift.append((dp1 - dp2) @ d.qvel)
        if m.eq_type[e] == mujoco.mjtEq.mjEQ_WELD:
            rows.append(r1 - r2)
            drift.append((dr1 - dr2) @ d.qvel)
    J, gamma = np.vstack(rows), np.concatenate(drift)
    generalized = np.zeros(m.nv)
    for a in range(m.nu):
        generalized[m.jnt_dofadr[m.actuator_trnid[a, 0]]] += tau[a]
    K = np.block([[M, J.T], [J, np.zeros((len(J), len(J)))]])
    solution = np.linalg.lstsq(K, np.concatenate([generalized - d.qfrc_bias, -gamma]), rcond=None)[0]
    return mech.mujoco_coordinates.velocity_map(q).T @ solution[: m.nv]  # no free joint here: T is a permutation


def test_forward_dynamics_matches_an_exact_kkt_on_mujocos_jacobians(imported, rng):
    """forward_dynamics = the KKT solve on mj_fullM, qfrc_bias, mj_jac and mj_jacDot, to 1e-8, at assembled states."""
    name, mech, m = imported
    theta, guess = START[name]
    q0 = pin.neutral(mech.model)
    for joint, value in guess.items():
        q0[mech.joint_index_q(joint)] = value
    q = closedloop.assemble(mech, theta, q0).q
    data = mech.create_data()
    J = closedloop.closure_jacobian(mech, data, q)
    worst = 0.0
    for _ in range(3):
        v = closedloop.consistent_velocity(mech, data, q, rng.normal(size=len(theta)))
        N = closedloop.internal_modes(mech, J)
        v = v + N @ rng.normal(size=N.shape[1])  # spin the rods too
        tau = rng.normal(size=len(theta))
        a = closedloop.forward_dynamics(mech, q, v, tau).a
        reference = _mujoco_kkt(mech, m, q, v, tau)
        worst = max(worst, np.abs(a - reference).max() / max(1.0, np.abs(reference).max()))
    print(f"{name}: forward dynamics vs MuJoCo's KKT, relative {worst:.1e}")
    assert worst < KKT_TOLERANCE


def test_four_bar_keeps_both_top_level_bodies(tmp_path):
    """The rocker, a second body under <worldbody>, is in the tree, and the mechanism has mobility 1."""
    mech = closedloop.load_mechanism(mjcf_models.write("four_bar", tmp_path))
    assert [mech.model.names[j] for j in range(1, mech.model.njoints)] == ["crank_joint", "coupler_joint", "rocker_joint"]
    assert mech.model.parents[mech.model.getJointId("rocker_joint")] == 0
    q0 = pin.neutral(mech.model)
    q0[mech.joint_index_q("coupler_joint")] = 0.5
    assert closedloop.mobility_report(mech, closedloop.assemble(mech, [0.4], q0).q).mobility == 1


def test_imported_four_bar_matches_the_urdf_four_bar(tmp_path):
    """The same four-bar from MJCF and from URDF + closures TOML: the same tree dynamics and closure rows."""
    tree, text = mjcf_models.four_bar()
    path = tmp_path / "four_bar.xml"
    path.write_text(text)
    from_mjcf = closedloop.load_mechanism(path)
    from_urdf = closedloop.load_mechanism(*tree.write(tmp_path / "urdf"), visuals=False)
    rng = np.random.default_rng(5)
    for _ in range(3):
        q, v = rng.normal(size=3), rng.normal(size=3)
        for f in (
            lambda mech, data: pin.crba(mech.model, data, q),
            lambda mech, data: pin.rnea(mech.model, data, q, v, v),
            lambda mech, data: closedloop.closure_residual(mech, data, q),
            lambda mech, data: closedloop.closure_jacobian(mech, data, q),
        ):
            assert np.abs(f(from_mjcf, from_mjcf.create_data()) - f(from_urdf, from_urdf.create_data())).max() < 1e-14


# --- Bad input ----------------------------------------------------------------------------------


def _edited(tmp_path, name, old, new):
    text = mjcf_models.MODELS[name]()[1]
    assert old in text
    path = tmp_path / f"{name}.xml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize(
    "name, old, new, message",
    [
        ("delta", 'body2="platform"', 'body2="platfrom"', r"equality 'ball_rod2a': unknown body 'platfrom'; did you mean 'platform'\?"),
        ("four_bar", 'site2="rocker_tip"', 'site2="rocker_top"', r"equality 'pin_C': unknown site 'rocker_top'; did you mean 'rocker_tip'\?"),
        ("four_bar", '<motor name="crank_joint_motor" joint="crank_joint"/>', "", r"no <actuator> drives a joint"),
        ("four_bar", "<worldbody>", "<worldbody><body name='x'><body name='y'><freejoint/><inertial pos='0 0 0' mass='1' diaginertia='1 1 1'/></body></body>", r"free joint"),
    ],
)
def test_bad_mjcf_is_one_line(tmp_path, name, old, new, message):
    """A missing body or site in an equality, no actuator, a free joint below the top: one ParameterError line."""
    with pytest.raises(ParameterError, match=message) as error:
        closedloop.load_mechanism(_edited(tmp_path, name, old, new))
    assert "\n" not in str(error.value)


def test_mjcf_takes_no_closures_file(tmp_path):
    """An MJCF says its closures itself: a closures file beside it is refused in one line."""
    path = mjcf_models.write("four_bar", tmp_path)
    with pytest.raises(ParameterError, match="pass closures=None"):
        closedloop.load_mechanism(path, tmp_path / "x.toml")


def test_geoms_become_visuals_where_mujoco_puts_them(tmp_path, rng):
    """Primitive geoms are the visual model, placed by Pinocchio where MuJoCo's geom_xpos/geom_xmat put them."""
    text = mjcf_models.MODELS["weld_leg"]()[1]
    text = text.replace('<body name="shin" pos="0.0 0.0 -0.4">', '<body name="shin" pos="0.0 0.0 -0.4"><geom name="shin_bar" type="capsule"'
                        ' fromto="0 0 0 0.02 0 -0.4" size="0.02" rgba="0.2 0.4 0.8 1" mass="0"/>')  # fmt: skip
    text = text.replace('<body name="foot" pos="0.0 0.0 0.0">', '<body name="foot" pos="0.0 0.0 0.0"><geom name="sole" type="box"'
                        ' pos="0.03 0 -0.02" euler="0 0.2 0" size="0.08 0.04 0.01" mass="0"/>')  # fmt: skip
    path = tmp_path / "leg.xml"
    path.write_text(text)
    mech = closedloop.load_mechanism(path)
    assert [g.name for g in mech.visual_model.geometryObjects] == ["shin_bar", "sole"]
    assert np.abs(mech.visual_model.geometryObjects[0].meshColor - [0.2, 0.4, 0.8, 1.0]).max() < 1e-7  # MuJoCo keeps float32
    m = mech.mujoco_coordinates.model
    q, v = _random_state(mech, rng)
    d = _mj_state(mech, m, q, v)
    data, gdata = mech.create_data(), mech.visual_model.createData()
    pin.forwardKinematics(mech.model, data, q)
    pin.updateGeometryPlacements(mech.model, data, mech.visual_model, gdata)
    for k, name in enumerate(("shin_bar", "sole")):
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        assert np.abs(gdata.oMg[k].translation - d.geom_xpos[g]).max() < 1e-14
        assert np.abs(gdata.oMg[k].rotation - d.geom_xmat[g].reshape(3, 3)).max() < 1e-14


def test_round_trip_mjcf_to_mechanism_to_mjcf_keeps_mj_fullM(imported, rng):
    """MJCF -> mechanism -> closedloop.mjcf_twin -> MuJoCo: the twin's mj_fullM equals the original file's, to 1e-12.

    Both mass matrices are MuJoCo's own, each mapped to Pinocchio's velocity
    order by its coordinate map (the original's ``mujoco_coordinates``, the
    twin's ``to_pinocchio_matrix``); Pinocchio's crba is not on this route.
    """
    name, mech, m = imported
    twin = closedloop.mjcf_twin(mech)
    m_twin = mujoco.MjModel.from_xml_string(twin.xml)
    worst = 0.0
    for _ in range(3):
        q, v = _random_state(mech, rng)
        M_file = _pinocchio_ordered_full_M(mech, m, q, v)[0]
        d_twin = mujoco.MjData(m_twin)
        d_twin.qpos[:] = twin.qpos(q)
        mujoco.mj_forward(m_twin, d_twin)
        M_twin = np.zeros((m_twin.nv, m_twin.nv))
        mujoco.mj_fullM(m_twin, d_twin, M_twin)
        worst = max(worst, np.abs(twin.to_pinocchio_matrix(M_twin) - M_file).max())
    print(f"{name}: round trip |M_twin - M_file| {worst:.1e}")
    assert worst < 1e-12
