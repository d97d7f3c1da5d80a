"""The closed-loop test mechanisms, generated here (no other project's files are copied).

Each builder returns a TreeMechanism (see tree.py) and, in ``START``, a
configuration guess and actuator angles to assemble at, and a start for the
passive simulation. All lengths [m], masses [kg]; Z is up.
"""

from __future__ import annotations

import numpy as np

from .tree import Body, TreeMechanism, rod

Y_DOWN = (0.0, -1.0, 0.0)  # a revolute about -Y turns +X toward +Z: angles measured as in the XZ plane


# --- Planar four-bar (crank-rocker) ------------------------------------------

FOUR_BAR = {"ground": 0.40, "crank": 0.12, "coupler": 0.36, "rocker": 0.30, "masses": (0.5, 1.2, 0.9)}
"""Grashof crank-rocker: 0.12 + 0.40 <= 0.36 + 0.30, so the crank turns fully and the loop never locks."""


def four_bar() -> TreeMechanism:
    """Crank at A = origin, rocker at D = (ground, 0, 0), coupler tip closed on the rocker tip (3D point)."""
    p = FOUR_BAR
    m1, m2, m3 = p["masses"]
    bodies = [
        rod("crank", "world", "crank_joint", "revolute", (0, 0, 0), (p["crank"], 0, 0), m1, axis=Y_DOWN),
        rod("coupler", "crank", "coupler_joint", "revolute", (p["crank"], 0, 0), (p["coupler"], 0, 0), m2, axis=Y_DOWN,
            sites={"coupler_tip": (p["coupler"], 0, 0)}),
        rod("rocker", "world", "rocker_joint", "revolute", (p["ground"], 0, 0), (p["rocker"], 0, 0), m3, axis=Y_DOWN,
            sites={"rocker_tip": (p["rocker"], 0, 0)}),
    ]  # fmt: skip
    return TreeMechanism("four_bar", bodies, [("pin_C", "3d", "coupler_tip", "rocker_tip")], ["crank_joint"])


# --- Planar five-bar, heavy, closed by a 3D point ------------------------------


def five_bar(distal_mass: float = 40.0) -> TreeMechanism:
    """Two cranks 0.3 m apart, heavy distal links (default 40 kg) meeting at a 3D point closure."""
    half, l1, l2 = 0.15, 0.25, 0.35
    bodies = [
        rod("left_crank", "world", "left_motor", "revolute", (-half, 0, 0), (l1, 0, 0), 2.0, axis=Y_DOWN),
        rod("left_distal", "left_crank", "left_elbow", "revolute", (l1, 0, 0), (l2, 0, 0), distal_mass, axis=Y_DOWN,
            sites={"left_tip": (l2, 0, 0)}),
        rod("right_crank", "world", "right_motor", "revolute", (half, 0, 0), (l1, 0, 0), 2.0, axis=Y_DOWN),
        rod("right_distal", "right_crank", "right_elbow", "revolute", (l1, 0, 0), (l2, 0, 0), distal_mass, axis=Y_DOWN,
            sites={"right_tip": (l2, 0, 0)}),
    ]  # fmt: skip
    return TreeMechanism("five_bar", bodies, [("tip", "3d", "left_tip", "right_tip")], ["left_motor", "right_motor"])


# --- Delta-like: three arms, parallelograms of ball-jointed rods -------------------

DELTA = {"base": 0.20, "arm": 0.20, "rod": 0.45, "platform": 0.05, "half_width": 0.03}


def delta() -> TreeMechanism:
    """A delta robot: arms on revolutes tangent to the base circle, two ball-jointed rods per arm.

    The rods hang from ball joints at the elbows; the platform hangs from rod
    1a's lower end by a ball joint, and the other five rods close on it (3D
    points). Each rod spins freely about its axis: six internal modes. In the
    neutral configuration (arms horizontal) the loops are closed exactly.
    """
    p = DELTA
    reach = p["base"] + p["arm"] - p["platform"]
    drop = float(np.sqrt(p["rod"] ** 2 - reach**2))
    bodies, closures = [], []
    attach = {}
    for i, angle in enumerate((0.0, 2 * np.pi / 3, 4 * np.pi / 3), start=1):
        u = np.array([np.cos(angle), np.sin(angle), 0.0])
        t = np.array([-np.sin(angle), np.cos(angle), 0.0])
        arm = f"arm{i}"
        bodies.append(rod(arm, "world", f"motor{i}", "revolute", p["base"] * u, p["arm"] * u, 0.8, axis=tuple(t)))
        for side, sign in (("a", 1.0), ("b", -1.0)):
            elbow = p["arm"] * u + sign * p["half_width"] * t
            down = -reach * u + np.array([0.0, 0.0, -drop])  # from the elbow to the platform's attachment point
            name = f"rod{i}{side}"
            bodies.append(rod(name, arm, f"{name}_top", "ball", elbow, down, 0.05, sites={f"{name}_end": tuple(down)}))
            attach[name] = p["base"] * u + elbow + down  # world position in the neutral configuration
    origin = attach["rod1a"]  # the platform's frame sits at rod 1a's lower end
    rod1a = next(b for b in bodies if b.name == "rod1a")
    platform = Body("platform", "rod1a", "platform_ball", "ball", rod1a.sites["rod1a_end"], mass=0.1,
                    com=tuple(np.array([0.0, 0.0, -drop]) - origin), inertia=2e-4 * np.eye(3))  # fmt: skip
    for name, point in attach.items():
        if name != "rod1a":
            platform.sites[f"platform_{name}"] = tuple(point - origin)
            closures.append((f"ball_{name}", "3d", f"{name}_end", f"platform_{name}"))
    bodies.append(platform)
    return TreeMechanism("delta", bodies, closures, ["motor1", "motor2", "motor3"])


# --- A leg with a closed ankle linkage (Digit-like) ------------------------------


def leg() -> TreeMechanism:
    """Hip and knee pitch, a passive 2-DOF ankle, and two shin motors driving the foot through rods.

    Each ankle motor turns a 6 cm crank; a ball-jointed rod from the crank tip
    closes on the foot (3D point) 4 cm ahead of the ankle and 4 cm either
    side of its roll axis: moved together the motors pitch the foot, moved
    apart they roll it. In side view each loop is a four-bar of 0.04 (foot
    lever), 0.35 (shin), 0.06 (crank) and 0.35 (rod): Grashof, not a
    parallelogram (0.04 + 0.35 < 0.06 + 0.35), so it has no change point
    where the loop would lock.
    """
    thigh, shin, crank, lever, height, side = 0.40, 0.40, 0.06, 0.04, 0.35, 0.04
    bodies = [
        rod("thigh", "world", "hip_pitch", "revolute", (0, 0, 0), (0, 0, -thigh), 4.0, axis=(0, 1, 0)),
        rod("shin", "thigh", "knee", "revolute", (0, 0, -thigh), (0, 0, -shin), 2.0, axis=(0, 1, 0)),
        Body("ankle_link", "shin", "ankle_pitch", "revolute", (0, 0, -shin), (0, 1, 0), 0.05, inertia=1e-5 * np.eye(3)),
        Body("foot", "ankle_link", "ankle_roll", "revolute", (0, 0, 0), (1, 0, 0), 0.6, com=(0.03, 0, -0.02),
             inertia=np.diag([4e-4, 1.2e-3, 1.4e-3]), sites={"foot_left": (lever, side, 0.0), "foot_right": (lever, -side, 0.0)}),
    ]  # fmt: skip
    down = (lever - crank, 0.0, -height)  # from the crank tip to the foot's attachment point
    for name, y in (("left", side), ("right", -side)):
        bodies.append(rod(f"{name}_crank", "shin", f"{name}_motor", "revolute", (0, y, -(shin - height)), (crank, 0, 0), 0.1, axis=(0, 1, 0)))
        bodies.append(rod(f"{name}_rod", f"{name}_crank", f"{name}_rod_top", "ball", (crank, 0, 0), down, 0.08,
                          sites={f"{name}_rod_end": down}))  # fmt: skip
    closures = [("ankle_left", "3d", "left_rod_end", "foot_left"), ("ankle_right", "3d", "right_rod_end", "foot_right")]
    return TreeMechanism("leg", bodies, closures, ["hip_pitch", "knee", "left_motor", "right_motor"])


# --- Spatial RSSR, its rod cut by a weld: loaded from a Gepetto-style robot.yaml --------


def rssr() -> TreeMechanism:
    """Crank about Y at the origin, rocker about X at (0.3, 0.2, 0); the rod's two halves are welded (6D)."""
    crank_tip = np.array([0.1, 0.0, 0.0])
    rocker_base, rocker_tip = np.array([0.3, 0.2, 0.0]), np.array([0.3, 0.2, 0.25])
    middle = 0.5 * (crank_tip + rocker_tip)
    bodies = [
        rod("crank", "world", "crank", "revolute", (0, 0, 0), crank_tip, 0.3, axis=(0, 1, 0)),
        rod("rod_a", "crank", "rod_a_ball", "ball", crank_tip, middle - crank_tip, 0.1, sites={"rod_a_middle": tuple(middle - crank_tip)}),
        rod("rocker", "world", "rocker", "revolute", rocker_base, rocker_tip - rocker_base, 0.4, axis=(1, 0, 0)),
        rod("rod_b", "rocker", "rod_b_ball", "ball", rocker_tip - rocker_base, middle - rocker_tip, 0.1,
            sites={"rod_b_middle": tuple(middle - rocker_tip)}),
    ]  # fmt: skip
    return TreeMechanism("rssr", bodies, [("rod_weld", "6d", "rod_a_middle", "rod_b_middle")], ["crank"])
