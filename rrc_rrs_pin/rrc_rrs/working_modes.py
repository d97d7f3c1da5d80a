"""The 8 working modes: which of its two inverse-kinematics roots each leg takes.

Each leg is a planar 2R chain. In the leg's plane, with u the in-plane
horizontal axis (+X for leg 1, +Y for legs 2 and 3) and w = Z, the target P_i
lies at distance r and direction phi = atan2(w, u) from the base joint B_i.
The law of cosines gives kappa, the angle at B_i between the reach line B_iP_i
and the first link B_iC_i. The two roots of Eq. 13-15 are
theta_i = phi - kappa and theta_i = phi + kappa.
"""

from __future__ import annotations

import enum
import itertools
from typing import NamedTuple

from ..errors import ParameterError


class Knee(enum.Enum):
    """One leg's inverse-kinematics root.

    RIGHT: theta_i = phi_i - kappa_i. Seen in the leg's plane with +u to the
        right and +Z up, the knee C_i lies to the right of the reach line
        B_iP_i, i.e. on its +X side (leg 1) or +Y side (legs 2, 3). This is
        the paper's choice on every leg.
    LEFT: theta_i = phi_i + kappa_i, the mirror image of the knee about the
        reach line. With l_i1 = l_i2 it swaps theta_i and alpha_i.
    """

    RIGHT = "R"
    LEFT = "L"

    @property
    def kappa_sign(self) -> float:
        """-1 for RIGHT (theta = phi - kappa), +1 for LEFT (theta = phi + kappa)."""
        return -1.0 if self is Knee.RIGHT else 1.0


class WorkingMode(NamedTuple):
    """The knee root of legs 1, 2 and 3. Its name is three letters, e.g. "RRR"."""

    leg1: Knee
    leg2: Knee
    leg3: Knee

    @property
    def name(self) -> str:
        """The mode's three-letter name, leg 1 first, e.g. "RRL"."""
        return "".join(knee.value for knee in self)

    def __str__(self) -> str:
        return self.name

    @classmethod
    def from_name(cls, name: str) -> WorkingMode:
        """Parse a three-letter name of R and L, leg 1 first ("RRR" is the paper's mode).

        Raises:
            ParameterError: when the name is not three letters R or L.
        """
        text = str(name).strip().upper()
        if len(text) != 3 or any(c not in "RL" for c in text):
            raise ParameterError(
                f"working mode {name!r} must be three letters R or L, leg 1 first, e.g. 'RRR' (the paper's)"
            )
        return cls(*(Knee(c) for c in text))

    @classmethod
    def of(cls, mode: WorkingMode | str) -> WorkingMode:
        """Accept a WorkingMode or its three-letter name ("RRR" is the paper's).

        Raises:
            ParameterError: for anything else, or a malformed name.
        """
        if isinstance(mode, WorkingMode):
            return mode
        if isinstance(mode, str):
            return cls.from_name(mode)
        raise ParameterError(f"working mode must be a WorkingMode or a name such as 'RRR', got {mode!r}")

    @classmethod
    def all(cls) -> tuple[WorkingMode, ...]:
        """All 8 working modes, the paper's "RRR" first."""
        return tuple(cls(*knees) for knees in itertools.product((Knee.RIGHT, Knee.LEFT), repeat=3))


PAPER_MODE = WorkingMode(Knee.RIGHT, Knee.RIGHT, Knee.RIGHT)
"""The working mode of the paper's example: theta_i = phi_i - kappa_i on every leg."""
