"""The public API exported by ``rrc_rrs_pin`` itself: every name resolves, cheaply."""

import ast
import collections
import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

import rrc_rrs_pin

ROOT = Path(__file__).resolve().parent.parent

EXPECTED = {
    "load_mechanism", "assemble", "inverse_dynamics", "forward_dynamics", "simulate",
    "rrc_rrs_mechanism", "Parameters", "WorkingMode", "inverse_kinematics", "forward_kinematics",
    "CycloidTrajectory", "PeriodicScreening", "sample_times", "driving_torques", "generalized_inertia",
    "ClosedLoopError",
    "RrcRrsError",
}  # fmt: skip
"""What a user writes code against (issue 7, "A public API")."""


def test_the_package_exports_the_users_names_and_a_version():
    assert set(rrc_rrs_pin.__all__) == EXPECTED | {"__version__"}
    assert re.fullmatch(r"\d+\.\d+\.\d+([.-]?(a|b|rc|dev)\d+)?", rrc_rrs_pin.__version__)
    assert EXPECTED <= set(dir(rrc_rrs_pin))


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_each_export_is_the_defining_modules_own_object(name):
    """rrc_rrs_pin.<name> is the object of the submodule that defines it, not a copy or a wrapper."""
    value = getattr(rrc_rrs_pin, name)
    home = importlib.import_module(f"rrc_rrs_pin.{rrc_rrs_pin._EXPORTS[name]}")
    assert value is getattr(home, name)
    assert callable(value)
    assert value.__doc__, f"{name} has no docstring"


def test_the_generic_names_come_from_the_closed_loop_layer():
    for name in ("assemble", "inverse_dynamics", "forward_dynamics", "simulate"):
        assert getattr(rrc_rrs_pin, name).__module__.startswith("rrc_rrs_pin.closedloop")


def test_load_mechanism_with_no_arguments_is_the_papers_and_otherwise_generic():
    """load_mechanism() is the paper's 2-RRC/1-RRS; with files it is any mechanism, without parameters."""
    from rrc_rrs_pin.resources import CLOSURES_PATH, URDF_PATH

    paper = rrc_rrs_pin.load_mechanism()
    assert paper.params == rrc_rrs_pin.Parameters() and paper.actuated == ("leg1_hip", "leg2_hip", "leg3_hip")
    generic = rrc_rrs_pin.load_mechanism(URDF_PATH, CLOSURES_PATH, visuals=False)
    assert not hasattr(generic, "params") and generic.visual_model is None
    assert generic.model.nv == paper.model.nv == 10


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="has no attribute 'velocity_basis'"):
        rrc_rrs_pin.velocity_basis  # noqa: B018


def test_the_version_is_the_one_the_build_uses():
    """pyproject.toml takes the version from rrc_rrs_pin/__init__.py, so there is one source."""
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" in project["project"]["dynamic"] and "version" not in project["project"]
    assert project["tool"]["hatch"]["version"]["path"] == "rrc_rrs_pin/__init__.py"


def test_importing_the_package_loads_no_heavy_dependency():
    """``import rrc_rrs_pin`` alone imports neither Pinocchio nor numpy, matplotlib or scipy."""
    heavy = ("pinocchio", "numpy", "matplotlib", "scipy", "meshcat")
    code = f"import sys, rrc_rrs_pin; print(','.join(m for m in {heavy!r} if m in sys.modules))"
    loaded = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert loaded.stdout.strip() == ""
    # ... and the check sees a heavy import when there is one.
    code = code.replace("import sys, rrc_rrs_pin", "import sys, rrc_rrs_pin; rrc_rrs_pin.Parameters; import numpy")
    loaded = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert "numpy" in loaded.stdout


def test_the_readme_documents_every_export():
    readme = (ROOT / "README.md").read_text()
    missing = sorted(name for name in EXPECTED if not re.search(rf"\b{name}\b", readme))
    assert missing == []


SAME_MEANING = {
    "load_mechanism": {"rrc_rrs_pin/rrc_rrs/model.py", "rrc_rrs_pin/closedloop/_loading.py"},
    "generalized_inertia": {"rrc_rrs_pin/rrc_rrs/dynamics.py", "rrc_rrs_pin/closedloop/_batched.py"},
    "simulate_reduced": {"rrc_rrs_pin/rrc_rrs/reduced.py", "rrc_rrs_pin/closedloop/_reduced.py"},
    "rollout": {"rrc_rrs_pin/rrc_rrs/rollout.py", "rrc_rrs_pin/closedloop/_rollout.py"},
    "gain_sweep": {"rrc_rrs_pin/cli/gains.py", "rrc_rrs_pin/closedloop/_gains.py"},
}
"""Names defined twice on purpose: model.load_mechanism is closedloop's, with the paper's mechanism as default;
dynamics.generalized_inertia is closedloop's, taking platform poses for the closed-form motion;
reduced.simulate_reduced and rollout.rollout are closedloop's on the platform coordinates, with the closed-form kernel;
the gains command's gain_sweep is closedloop's study on the 2-RRC/1-RRS, its plant a heavier payload."""

COMMAND_ENTRY_POINTS = {"main", "build_parser"}
"""Every command-line module has its own ``main`` and ``build_parser``: one meaning, one per command."""


def public_definitions(root: Path) -> dict[str, set[str]]:
    """Each public function or class defined at module level under ``root``, and the files defining it."""
    found = collections.defaultdict(set)
    for path in root.rglob("*.py"):
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
                found[node.name].add(path.relative_to(root.parent).as_posix())
    return found


def test_no_public_name_means_two_things_in_two_modules(tmp_path):
    """A public function or class is defined in one module only (re-exports are fine); the check can fail."""
    twice = {
        name: files
        for name, files in public_definitions(ROOT / "rrc_rrs_pin").items()
        if len(files) > 1 and name not in COMMAND_ENTRY_POINTS
    }
    assert twice == SAME_MEANING
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "a.py").write_text("def velocity_basis():\n    pass\n")
    (tmp_path / "pkg" / "b.py").write_text("from .a import velocity_basis\nclass velocity_basis:\n    pass\n")
    assert public_definitions(tmp_path / "pkg") == {"velocity_basis": {"pkg/a.py", "pkg/b.py"}}
