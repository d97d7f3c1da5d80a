"""A heavy five-bar whose passive swing passes through direct singularities, with its closed-form event.

The builder is ``mechanisms.five_bar`` with 100 kg distal links on 2 kg
cranks. Released from rest at the start below, gravity swings it so that
its two distal links pass through alignment (stretched or folded onto each
other) a few times a second. There, with both motors held, the elbows can
move: a direct singularity, where the passive Jacobian J_p = [p_L, -p_R]
(each column at right angles to its distal link) loses rank. In closed
form, with each distal link's absolute angle in the XZ plane being its
motor angle plus its elbow angle, the event is

    sin(psi) = 0,   psi = (theta_L + phi_L) - (theta_R + phi_R).
"""

from __future__ import annotations

import numpy as np

from .mechanisms import five_bar

DISTAL_MASS = 100.0  # [kg], on 2 kg cranks
THETA0 = (1.7, 1.0)  # [rad]: the motors' start
ELBOW_GUESS = {"left_elbow": -1.2, "right_elbow": 1.4}  # [rad]: the assembly branch


def heavy_five_bar():
    """The TreeMechanism (see mechanisms.five_bar)."""
    return five_bar(DISTAL_MASS)


def alignment_sine(index_q: dict[str, int], q: np.ndarray) -> np.ndarray:
    """sin(psi) of states q, shape (..., nq) -> (...): zero where the distal links align.

    Args:
        index_q: configuration index of each of the four joints, by name.
        q: tree configurations.
    """
    q = np.asarray(q)
    left = q[..., index_q["left_motor"]] + q[..., index_q["left_elbow"]]
    right = q[..., index_q["right_motor"]] + q[..., index_q["right_elbow"]]
    return np.sin(left - right)
