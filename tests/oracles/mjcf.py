"""MJCF of the 2-RRC/1-RRS, generated from the same Parameters as the URDF, for MuJoCo comparisons.

The MJCF mirrors the URDF's spanning tree joint for joint (same names, axes,
order and mass model; see urdf.py), so that MuJoCo's mass matrix in its own
joint coordinates is Pinocchio's ``crba`` in the tree's, and closes the loops
with MuJoCo's equality constraints: a ``connect`` at the spherical joint P1
and a ``weld`` of leg 3's sleeve to the platform at P3.

Two departures, neither of which changes the mass matrix:

- URDF needs a massless link between a cylinder's slider and its roll joint;
  MuJoCo rejects massless moving bodies, and lets one body carry several
  joints, so the slider and roll joints sit on the sleeve body, in that order.
  Leg 2's sleeve, massless in the URDF, carries the platform's half of the
  platform's inertia directly (the URDF fixes the platform to it).
- The paper's platform inertia (Jx, Jy, Jz) = (0.045, 0.12, 0.17) kg m^2
  breaks the triangle inequality Jx + Jy >= Jz, which MuJoCo's compiler
  rejects. Only Jx enters this mechanism's dynamics: every joint that moves
  the platform turns about X, so its angular velocity is always along X,
  in the tree as in the closed mechanism. :func:`platform_inertia` keeps Jx
  and the larger of the paper's (Jy, Jz) as given, and makes the third the
  value of a thin plate in the platform's XY plane (Jz = Jx + Jy), the
  nearest valid rigid body; tests/test_mjcf.py checks that MuJoCo's mass
  matrix equals crba of the paper's values.

Actuators: one ``general`` actuator per actuated joint with an affine bias,
force = ctrl - kp theta - kd theta_dot, so that a control sequence
ctrl(t) = tau_ff + kp theta_d + kd theta_dot_d applies the same
feed-forward-plus-PD law as ``GridTorqueLaw``; kp = kd = 0 gives plain
torque motors.

This hand-written MJCF is kept beside the generic export
(``closedloop.mjcf_twin``, which writes any mechanism's MJCF from its
Pinocchio model): it is written from the Parameters, not from the URDF, so
that tests/test_mjcf.py checks the URDF generator's mass model against an
independent route. :func:`twin` gives the generic export of the same
mechanism, with the platform inertia made valid in the same way.

This module does not import mujoco; :func:`load_model` does, on demand
(MuJoCo is a test and benchmark dependency only).
"""

from __future__ import annotations

from xml.etree import ElementTree as ET

import numpy as np

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.errors import ParameterError
from rrc_rrs_pin.rrc_rrs.parameters import Parameters
from rrc_rrs_pin.rrc_rrs.urdf import PLATFORM_MASS_SHARE_ON_LEG3, _bar_inertia

TIMESTEP = 1e-3
"""Default MJCF time step [s]: the 1 kHz of the project's simulations."""

_AXIS_LEG1 = (0.0, -1.0, 0.0)  # leg 1 turns about -Y (see urdf.py)
_AXIS_X = (1.0, 0.0, 0.0)


def _fmt(*values: float) -> str:
    return " ".join(repr(float(v)) for v in values)


def platform_inertia(params: Parameters) -> tuple[float, float, float]:
    """(Jx, Jy, Jz) of the platform for MuJoCo: Jx as given, (Jy, Jz) made to obey the triangle inequality.

    A thin plate in the XY plane has Jz = Jx + Jy; when the paper's Jz exceeds
    that, Jz takes it (and symmetrically for Jy). Jy and Jz never enter the
    dynamics (module docstring).
    """
    jx, jy, jz = params.Jx, params.Jy, params.Jz
    if params.platform_inertia_is_physical:
        return jx, jy, jz
    if jz > jx + jy:
        jz = jx + jy
    if jy > jx + jz:
        jy = jx + jz
    if jx > jy + jz:  # only Jx matters, so raise the others rather than touch it
        jy = jz = jx / 2.0
    return jx, jy, jz


def generate_mjcf(params: Parameters, *, timestep: float = TIMESTEP, kp: float = 0.0, kd: float = 0.0) -> str:
    """Return the MJCF text of the mechanism for ``params``.

    Args:
        params: the mechanism's parameters.
        timestep: MuJoCo's step [s].
        kp, kd: the actuators' PD gains [N m/rad], [N m s/rad] (module docstring).

    Raises:
        ParameterError: on a non-positive time step or negative gains.
    """
    if not timestep > 0:
        raise ParameterError(f"MJCF timestep must be > 0 s, got {timestep!r}")
    if not (kp >= 0 and kd >= 0):
        raise ParameterError(f"actuator gains must be >= 0, got kp={kp!r}, kd={kd!r}")
    p = params
    root = ET.Element("mujoco", model="rrc_rrs")
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    # Euler is MuJoCo's default; the connect/weld rows are redundant (rank 7 of 9), as in Pinocchio.
    ET.SubElement(root, "option", timestep=repr(float(timestep)), gravity=_fmt(0.0, 0.0, -p.g), integrator="Euler")
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "geom", contype="0", conaffinity="0", rgba="0.5 0.5 0.5 1")
    world = ET.SubElement(root, "worldbody")

    def body(parent, name, pos):
        return ET.SubElement(parent, "body", name=name, pos=_fmt(*pos))

    def inertial(element, mass, pos, diag):
        ET.SubElement(element, "inertial", pos=_fmt(*pos), mass=repr(float(mass)), diaginertia=_fmt(*diag))

    def joint(element, name, kind, axis):
        ET.SubElement(element, "joint", name=name, type=kind, axis=_fmt(*axis), limited="false")

    def leg(number, origin, axis, along):
        parent, pos = world, origin
        for link, role in ((1, "hip"), (2, "knee")):
            length = p.link_length(number, link)
            element = body(parent, f"leg{number}_link{link}", pos)
            joint(element, f"leg{number}_{role}", "hinge", axis)
            tip = [along[k] * length for k in range(3)]
            inertial(element, p.link_mass(number, link), [t / 2 for t in tip], _bar_inertia(p, number, link))
            ET.SubElement(element, "geom", type="capsule", size="0.008", fromto=_fmt(0, 0, 0, *tip))
            parent, pos = element, tip
        return parent, pos

    distal, tip = leg(1, (p.b1, 0.0, 0.0), _AXIS_LEG1, (1.0, 0.0, 0.0))
    ET.SubElement(distal, "site", name="leg1_tip", pos=_fmt(*tip))

    jx, jy, jz = platform_inertia(p)
    for number, y in ((2, p.b2), (3, -p.b2)):
        distal, tip = leg(number, (0.0, y, 0.0), _AXIS_X, (0.0, 1.0, 0.0))
        sleeve = body(distal, f"leg{number}_sleeve", tip)
        joint(sleeve, f"leg{number}_slide", "slide", _AXIS_X)
        joint(sleeve, f"leg{number}_roll", "hinge", _AXIS_X)
        # Both halves of the platform sit at its origin P: at -b4 from leg 2's sleeve, +b4 from leg 3's.
        share = PLATFORM_MASS_SHARE_ON_LEG3 if number == 3 else 1.0 - PLATFORM_MASS_SHARE_ON_LEG3
        offset = -p.b4 if number == 2 else p.b4
        inertial(sleeve, share * p.m0, (0.0, offset, 0.0), (share * jx, share * jy, share * jz))
        if number == 2:
            ET.SubElement(sleeve, "geom", type="box", size=_fmt(0.08, p.b4, 0.006), pos=_fmt(0.0, -p.b4, 0.0))
            ET.SubElement(sleeve, "site", name="platform_P1", pos=_fmt(p.b3, -p.b4, 0.0))
            ET.SubElement(sleeve, "site", name="platform_P3", pos=_fmt(0.0, -2 * p.b4, 0.0))
        else:
            ET.SubElement(sleeve, "site", name="leg3_sleeve", pos="0 0 0")

    equality = ET.SubElement(root, "equality")
    ET.SubElement(equality, "connect", name="spherical_P1", site1="leg1_tip", site2="platform_P1")
    ET.SubElement(equality, "weld", name="cylinder_P3", site1="leg3_sleeve", site2="platform_P3")
    actuator = ET.SubElement(root, "actuator")
    for number in (1, 2, 3):
        ET.SubElement(
            actuator, "general", name=f"leg{number}_motor", joint=f"leg{number}_hip",
            gainprm="1", biastype="affine", biasprm=_fmt(0.0, -kp, -kd),
        )
    ET.indent(root)
    return "<!-- Generated by tests.oracles.mjcf from rrc_rrs_pin.rrc_rrs.parameters; do not edit. -->\n" + ET.tostring(root, encoding="unicode") + "\n"


def twin(mech, **options) -> closedloop.MjcfTwin:
    """The generic export of the 2-RRC/1-RRS (``closedloop.mjcf_twin``), its platform inertia made valid as :func:`platform_inertia`.

    The platform halves sit on the roll joints' bodies (leg 2 and leg 3);
    each gets its share of the change from the paper's (Jx, Jy, Jz) to the
    valid ones, in the platform's axes, which are those bodies' axes. Jx and
    the X column, all that enters the dynamics, are left as they are.

    Args:
        mech: the 2-RRC/1-RRS mechanism (``rrc_rrs_mechanism``).
        **options: the export's options (timestep, kp, kd).
    """
    import pinocchio as pin  # only here: the hand-written MJCF above needs no Pinocchio

    p = mech.params
    change = np.diag(np.subtract(platform_inertia(p), (p.Jx, p.Jy, p.Jz)))
    inertias = {}
    for joint, share in (("leg2_roll", 1.0 - PLATFORM_MASS_SHARE_ON_LEG3), ("leg3_roll", PLATFORM_MASS_SHARE_ON_LEG3)):
        inertia = mech.model.inertias[mech.model.getJointId(joint)]
        inertias[joint] = pin.Inertia(inertia.mass, inertia.lever, inertia.inertia + share * change)
    return closedloop.mjcf_twin(mech, inertias=inertias, **options)


def load_model(params: Parameters | None = None, **options):
    """A ``mujoco.MjModel`` of :func:`generate_mjcf` (imports mujoco).

    Raises:
        ParameterError: when mujoco is not installed (it is in the ``test`` extra).
    """
    try:
        import mujoco
    except ImportError:
        raise ParameterError("MuJoCo is not installed: pip install 'rrc_rrs_pin[test]'") from None
    return mujoco.MjModel.from_xml_string(generate_mjcf(params or Parameters(), **options))
