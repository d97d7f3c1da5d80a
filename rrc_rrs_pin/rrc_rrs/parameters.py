"""The mechanism's numbers: one frozen, validated dataclass, loadable from TOML.

Every symbol is the paper's (Liu, Zhang, Meng 2025, section 4); the defaults
are the paper's example. Lengths [m], masses [kg], inertias [kg m^2],
gravity [m/s^2].
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .._checks import real_number
from ..errors import ParameterError
from ..tomlfile import dataclass_from_table, read_toml

LENGTHS = ("b1", "b2", "b3", "b4", "l11", "l12", "l21", "l22", "l31", "l32")
MASSES = ("m0", "m11", "m12", "m21", "m22", "m31", "m32")
INERTIAS = ("Jx", "Jy", "Jz", "J11", "J12", "J21", "J22", "J31", "J32")

MAX_SIZE = 1e3
"""Largest length, width or depth [m]: a kilometre-sized mechanism is a unit error, and 1e200 m would
overflow the links' inertias (width^2) into an OverflowError."""


@dataclasses.dataclass(frozen=True)
class Parameters:
    """Geometry, mass model and gravity of the 2-RRC/1-RRS manipulator.

    Attributes:
        b1: X coordinate of base joint B1 = (b1, 0, 0) [m].
        b2: half-distance of B2 = (0, b2, 0) and B3 = (0, -b2, 0) [m].
        b3: X coordinate of the spherical joint P1 in the platform frame [m].
        b4: half-distance of the two cylinder lines y = +-b4 of the platform [m].
        l11, l12, l21, l22, l31, l32: link lengths, l_i1 = B_iC_i, l_i2 = C_iP_i [m].
        m0: platform mass, centred at the platform origin P [kg].
        Jx, Jy, Jz: platform principal inertias about P [kg m^2]; only Jx
            enters the dynamics, since the platform rotates about X only.
        m11 ... m32: link masses, centred at mid-length [kg].
        J11 ... J32: link inertias about their centroid, about the axis of
            their joint [kg m^2].
        g: gravity along -Z [m/s^2]; the paper's tables use 9.8.
        link_width, link_depth: rectangular section of the links [m], used
            only for the visuals and the links' negligible axial inertia.
    """

    b1: float = 0.22
    b2: float = 0.12
    b3: float = 0.15
    b4: float = 0.12
    l11: float = 0.20
    l12: float = 0.20
    l21: float = 0.20
    l22: float = 0.20
    l31: float = 0.20
    l32: float = 0.20
    m0: float = 8.5
    Jx: float = 4.5e-2
    Jy: float = 1.2e-1
    Jz: float = 1.7e-1
    m11: float = 0.35
    m12: float = 0.34
    m21: float = 0.35
    m22: float = 0.38
    m31: float = 0.35
    m32: float = 0.38
    J11: float = 1.3e-3
    J12: float = 1.2e-3
    J21: float = 1.3e-3
    J22: float = 1.6e-3
    J31: float = 1.3e-3
    J32: float = 1.6e-3
    g: float = 9.8
    link_width: float = 0.02
    link_depth: float = 0.01

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = real_number(getattr(self, field.name), f"parameter '{field.name}'")
            object.__setattr__(self, field.name, value)
        for name in (*LENGTHS, *MASSES, *INERTIAS, "link_width", "link_depth"):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"parameter '{name}' must be > 0, got {getattr(self, name)!r}")
        for name in (*LENGTHS, "link_width", "link_depth"):
            if getattr(self, name) > MAX_SIZE:
                raise ParameterError(f"parameter '{name}' = {getattr(self, name):g} m exceeds the limit of {MAX_SIZE:g} m")
        if self.g < 0.0:
            raise ParameterError(f"parameter 'g' must be >= 0 (gravity points along -Z), got {self.g!r}")
        # Legs 2 and 3 must bridge at least the horizontal gap b2 - b4 between
        # their base joint and the platform's cylinder line, whatever gamma.
        gap = max(0.0, self.b2 - self.b4)
        for leg in (2, 3):
            reach = self.link_length(leg, 1) + self.link_length(leg, 2)
            if reach <= gap:
                raise ParameterError(
                    f"leg {leg} cannot assemble: l{leg}1 + l{leg}2 = {reach:g} m must exceed "
                    f"b2 - b4 = {gap:g} m, the gap between its base joint and the platform"
                )

    def link_length(self, leg: int, link: int) -> float:
        """Return l_{leg,link} [m], for leg 1..3 and link 1 (B_iC_i) or 2 (C_iP_i)."""
        return getattr(self, f"l{leg}{link}")

    def link_mass(self, leg: int, link: int) -> float:
        """Return m_{leg,link} [kg]."""
        return getattr(self, f"m{leg}{link}")

    def link_inertia(self, leg: int, link: int) -> float:
        """Return J_{leg,link} [kg m^2], about the centroid and the joint axis."""
        return getattr(self, f"J{leg}{link}")

    @property
    def platform_inertia_is_physical(self) -> bool:
        """Whether Jx, Jy, Jz obey the triangle inequality of a real rigid body.

        The paper's values do not (Jx + Jy = 0.165 < Jz = 0.17). Only Jx enters
        this mechanism's dynamics, so the paper's values are kept as given.
        """
        jx, jy, jz = self.Jx, self.Jy, self.Jz
        return jx + jy >= jz and jy + jz >= jx and jz + jx >= jy

    def to_dict(self) -> dict[str, float]:
        """Return the parameters as a plain {symbol: value} dict."""
        return dataclasses.asdict(self)

    def replace(self, **changes: float) -> Parameters:
        """Return a copy with some symbols changed (validated again)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], *, source: str = "parameters") -> Parameters:
        """Build parameters from a {symbol: value} mapping; missing symbols keep the paper's values.

        Raises:
            ParameterError: on an unknown key, a wrong type or a broken rule.
        """
        return dataclass_from_table(cls, values, source, kind="parameter")

    @classmethod
    def from_toml(cls, path: str | Path) -> Parameters:
        """Load parameters from a TOML file keyed by the paper's symbols.

        The symbols may sit at the top level or in a ``[parameters]`` table.

        Raises:
            ParameterError: when the file is missing or malformed, or a value is bad.
        """
        path = Path(path)
        data = read_toml(path, "parameter file")
        if "parameters" in data:
            data = data["parameters"]
        if not isinstance(data, dict):
            raise ParameterError(f"{path}: [parameters] must be a table")
        return cls.from_mapping(data, source=str(path))


PAPER = Parameters()
"""The paper's example (section 4)."""
