"""Loading a mechanism from its files: the one entry point over the formats (URDF + closures, URDF template, MJCF).

It sits above the modules it dispatches to (``_mechanism``'s builder, ``_mjcf_import``, ``_placeholders``,
``_simplify``), which all build on ``_mechanism`` or on nothing; none of them imports this one.
``_template``'s ``Template.load`` loads its design through it.
"""

from __future__ import annotations

import os
from pathlib import Path

from ._errors import ParameterError
from ._files import MAX_MODEL_BYTES, read_text_file
from ._mechanism import Mechanism, build_mechanism
from ._mjcf_import import load_mjcf  # imports MuJoCo only when an MJCF is read
from ._simplify import merge_revolute_balls
from ._spec import ClosureSpec
from ._placeholders import render_template

MJCF_SUFFIXES = (".xml", ".mjcf")
"""Files read as MuJoCo's MJCF by load_mechanism."""


def load_mechanism(
    description: str | Path,
    closures: str | Path | None = None,
    *,
    package_dirs: list[str] | None = None,
    visuals: bool = True,
    root: str | None = None,
    merge_ball_joints: bool = False,
    parameters: dict[str, float] | None = None,
) -> Mechanism:
    """Load a mechanism from a URDF and a closures file (TOML or Gepetto's robot.yaml), or from one MJCF file.

    Args:
        description: path to the URDF of the spanning tree, or to an MJCF
            (``.xml``/``.mjcf``: see :func:`load_mjcf`).
        closures: path to the closures TOML, or to a ``robot.yaml``; None
            for an MJCF, whose ``<equality>`` and ``<actuator>`` say it.
        package_dirs: folders to resolve ``package://`` meshes in (default:
            the URDF's folder and its parent).
        visuals: load the visuals; False needs no meshes.
        root: the URDF's root: None/"fixed", or "free_flyer" (see
            :func:`build_mechanism`); an MJCF's ``free`` joint is its own.
        merge_ball_joints: merge three concurrent revolutes through massless links into one spherical joint (see _simplify).
        parameters: the URDF is a template: the value of each ``${name}`` placeholder
            (see ``_template``; a Template's ``placeholders()`` gives them).

    Raises:
        ParameterError: a file is missing or malformed, or a name is unknown.
    """
    if not isinstance(description, (str, os.PathLike)):
        raise ParameterError(f"the robot description must be a path (URDF or MJCF), got {description!r} ({type(description).__name__})")
    path = Path(description)
    if path.suffix.lower() in MJCF_SUFFIXES:
        if parameters is not None:
            raise ParameterError(f"{path} is an MJCF: parameters= fills a URDF template's ${{name}} placeholders, not an MJCF")
        if closures is not None:
            raise ParameterError(f"{path} is an MJCF: its <equality> and <actuator> give the closures and actuation; pass closures=None")
        if root not in (None, "fixed"):
            raise ParameterError(f"root={root!r} is for a URDF; an MJCF's floating base is a <freejoint> in the file")
        mech = load_mjcf(path, visuals=visuals)
    else:
        text = read_text_file(path, "URDF", MAX_MODEL_BYTES)
        if parameters is not None:
            text = render_template(text, parameters, source=str(path))
        if closures is None:
            raise ParameterError(f"{path} is a URDF: it needs a closures file (TOML or robot.yaml) beside it")
        if package_dirs is None:
            package_dirs = [str(path.resolve().parent), str(path.resolve().parent.parent)]
        mech = build_mechanism(text, ClosureSpec.from_file(closures), package_dirs=package_dirs, visuals=visuals, root=root)
    return merge_revolute_balls(mech) if merge_ball_joints else mech


__all__ = ["MJCF_SUFFIXES", "load_mechanism"]
