"""An independent route to the constrained dynamics: MuJoCo's own M, bias and Jacobians, closed by an exact KKT solve.

MuJoCo's soft equality constraints are not accurate enough to check
accelerations (about 3e-3 off on a five-bar), so none are used: the MJCF is
the open tree, and the closures are imposed here, from MuJoCo's site
Jacobians (``mj_jacSite``) and their time derivatives (``mj_jacDot``):

    [ M   J^T ] [  a  ]   [ S^T tau - bias ]
    [ J    0  ] [ -lam] = [   -Jdot v      ]

solved in least squares (the closure rows may be redundant). Nothing from
Pinocchio enters: only the state (q, v) is shared, mapped joint by joint by name.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .tree import TreeMechanism


class MujocoReference:
    """The MuJoCo model of a TreeMechanism and the KKT solves on it."""

    def __init__(self, spec: TreeMechanism, pin_model):
        """Args:
            spec: the mechanism description (it writes the MJCF).
            pin_model: the Pinocchio model, only to map q and v by joint name.
        """
        self.spec = spec
        self.model = mujoco.MjModel.from_xml_string(spec.mjcf())
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.q_map, self.v_map, self.balls = [], [], []
        for b in spec.bodies:
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, b.joint)
            pin_joint = pin_model.joints[pin_model.getJointId(b.joint)]
            qadr, vadr = int(m.jnt_qposadr[jid]), int(m.jnt_dofadr[jid])
            if b.kind == "ball":
                self.balls.append((pin_joint.idx_q, qadr))
                self.v_map += [(pin_joint.idx_v + k, vadr + k) for k in range(3)]
            else:
                self.q_map.append((pin_joint.idx_q, qadr))
                self.v_map.append((pin_joint.idx_v, vadr))
        self.sites = {
            name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name) for _, _, s1, s2 in spec.closures for name in (s1, s2)
        }
        self.actuated_dofs = [int(m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]) for j in spec.actuated]

    def _set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        d = self.data
        for i_pin, i_mj in self.q_map:
            d.qpos[i_mj] = q[i_pin]
        for i_pin, i_mj in self.balls:  # Pinocchio (x, y, z, w) -> MuJoCo (w, x, y, z)
            d.qpos[i_mj : i_mj + 4] = [q[i_pin + 3], q[i_pin], q[i_pin + 1], q[i_pin + 2]]
        for i_pin, i_mj in self.v_map:
            d.qvel[i_mj] = v[i_pin]
        d.qacc[:] = 0.0
        mujoco.mj_forward(self.model, d)

    def to_pinocchio_v(self, x_mj: np.ndarray) -> np.ndarray:
        out = np.zeros(self.model.nv)
        for i_pin, i_mj in self.v_map:
            out[i_pin] = x_mj[i_mj]
        return out

    def _closure_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """(J, Jdot v) of the closures in world axes, from MuJoCo's site Jacobians."""
        m, d = self.model, self.data
        rows, drifts = [], []
        for _, kind, s1, s2 in self.spec.closures:
            parts = []
            for name in (s1, s2):
                sid = self.sites[name]
                jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
                mujoco.mj_jacSite(m, d, jacp, jacr, sid)
                dp, dr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
                mujoco.mj_jacDot(m, d, dp, dr, d.site_xpos[sid], int(m.site_bodyid[sid]))
                parts.append((jacp, jacr, dp, dr))
            (p1, r1, dp1, dr1), (p2, r2, dp2, dr2) = parts
            rows.append(p1 - p2)
            drifts.append((dp1 - dp2) @ d.qvel)
            if kind == "6d":
                rows.append(r1 - r2)
                drifts.append((dr1 - dr2) @ d.qvel)
        return np.vstack(rows), np.concatenate(drifts)

    def _mass_and_bias(self) -> tuple[np.ndarray, np.ndarray]:
        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, M)
        return M, self.data.qfrc_bias.copy()

    def forward(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The constrained acceleration under actuator torques tau, in Pinocchio's velocity order."""
        self._set_state(q, v)
        M, bias = self._mass_and_bias()
        J, drift = self._closure_rows()
        nv, m = M.shape[0], J.shape[0]
        generalized = np.zeros(nv)
        generalized[self.actuated_dofs] = tau
        K = np.block([[M, J.T], [J, np.zeros((m, m))]])
        solution = np.linalg.lstsq(K, np.concatenate([generalized - bias, -drift]), rcond=None)[0]
        return self.to_pinocchio_v(solution[:nv])

    def inverse(self, q: np.ndarray, v: np.ndarray, a_pin: np.ndarray) -> np.ndarray:
        """Actuator torques tau: S^T tau + J^T lam = M a + bias, in least squares (tau is unique)."""
        self._set_state(q, v)
        M, bias = self._mass_and_bias()
        J, _ = self._closure_rows()
        a = np.zeros(self.model.nv)
        for i_pin, i_mj in self.v_map:
            a[i_mj] = a_pin[i_pin]
        S_T = np.zeros((self.model.nv, len(self.actuated_dofs)))
        S_T[self.actuated_dofs, np.arange(len(self.actuated_dofs))] = 1.0
        solution = np.linalg.lstsq(np.hstack([S_T, J.T]), M @ a + bias, rcond=None)[0]
        return solution[: len(self.actuated_dofs)]
