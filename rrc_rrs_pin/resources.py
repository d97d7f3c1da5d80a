"""Where the shipped URDF and closures file live: the one place that resolves them.

In a source checkout they are in the top-level ``urdf/`` folder; an installed
wheel carries the same folder inside the package (see pyproject.toml).
"""

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
URDF_DIR = _PACKAGE / "urdf" if (_PACKAGE / "urdf").is_dir() else _PACKAGE.parent / "urdf"
URDF_PATH = URDF_DIR / "rrc_rrs.urdf"
CLOSURES_PATH = URDF_DIR / "rrc_rrs.closures.toml"
