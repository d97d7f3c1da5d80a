"""The layers' import direction, read from the source with ``ast`` (nothing is imported).

- The generic closed-loop layer, ``rrc_rrs_pin/closedloop``, imports nothing
  else of rrc_rrs_pin: it knows no 2-RRC/1-RRS.
- No module of the mechanism layer (``rrc_rrs``) or of the foundations
  imports a front-end (``cli``, ``run``, ``viz``, ``study``, the package's
  ``__main__``): the front-ends sit on top.

Every import counts, wherever it is written (a lazy import inside a function
too), relative or absolute, and so does ``importlib.import_module("...")``
or ``__import__("...")`` with a constant name.
"""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

PACKAGE = "rrc_rrs_pin"
PACKAGE_ROOT = Path(__file__).resolve().parent.parent / PACKAGE
GENERIC_LAYER = f"{PACKAGE}.closedloop"
FRONT_ENDS = tuple(f"{PACKAGE}.{name}" for name in ("__main__", "cli", "run", "viz", "study"))


def module_name(path: Path, root: Path) -> str:
    """Dotted name of a source file under the package folder ``root`` (named PACKAGE)."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join([PACKAGE, *parts])


def imported_modules(path: Path, root: Path) -> list[tuple[int, str]]:
    """(line, absolute dotted name) of every module ``path`` imports.

    Relative imports are resolved against the file's own package. ``from X
    import a`` imports X.a when X is a package (a folder, where a may be a
    submodule), and X itself otherwise.
    """
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                origin = ".".join(base + ([node.module] if node.module else []))
            else:
                origin = node.module
            if (root.parent / origin.replace(".", "/")).is_dir():
                found += [(node.lineno, f"{origin}.{alias.name}") for alias in node.names if alias.name != "*"]
            else:
                found.append((node.lineno, origin))
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if called in ("import_module", "__import__") and isinstance(node.args[0].value, str):
                found.append((node.lineno, node.args[0].value))
    return found


def within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def generic_layer_violations(root: Path) -> list[str]:
    """Imports of rrc_rrs_pin modules outside closedloop by modules of closedloop, as "file:line -> name"."""
    bad = []
    for path in sorted((root / "closedloop").rglob("*.py")):
        for line, target in imported_modules(path, root):
            if within(target, PACKAGE) and not within(target, GENERIC_LAYER):
                bad.append(f"{path.relative_to(root.parent)}:{line} -> {target}")
    return bad


def front_end_violations(root: Path) -> list[str]:
    """Imports of a front-end by a module that is not itself part of a front-end."""
    bad = []
    for path in sorted(root.rglob("*.py")):
        if any(within(module_name(path, root), front) for front in FRONT_ENDS):
            continue
        for line, target in imported_modules(path, root):
            if any(within(target, front) for front in FRONT_ENDS):
                bad.append(f"{path.relative_to(root.parent)}:{line} -> {target}")
    return bad


def test_the_closed_loop_layer_imports_nothing_of_the_2rrc_1rrs():
    assert (PACKAGE_ROOT / "closedloop" / "__init__.py").is_file()
    assert generic_layer_violations(PACKAGE_ROOT) == []


def test_the_mechanism_layer_imports_no_front_end():
    assert front_end_violations(PACKAGE_ROOT) == []


def test_the_checks_see_every_kind_of_bad_import(tmp_path):
    """On a synthetic package, each forbidden import is reported once and the allowed ones are not."""
    root = tmp_path / PACKAGE
    (root / "closedloop" / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "",
        "kinematics.py": "import numpy as np\nfrom .closedloop import assemble\nfrom .cli import plots\n",
        "dynamics.py": "def later():\n    import rrc_rrs_pin.viz.page\n",
        "run.py": "from .cli import plots\nfrom . import kinematics\n",
        "closedloop/__init__.py": "from ._core import assemble\nfrom . import _spec\n",
        "closedloop/_core.py": textwrap.dedent(
            """\
            import importlib
            import pinocchio as pin
            from ._spec import Spec
            from .. import kinematics
            from ..dynamics import simulate

            def load():
                from rrc_rrs_pin import model
                return importlib.import_module("rrc_rrs_pin.lagrange")
            """
        ),
        "closedloop/_spec.py": "import rrc_rrs_pin.closedloop._core\nimport rrc_rrs_pin.trajectory\n",
        "closedloop/sub/__init__.py": "from ... import errors\nfrom .. import _spec\n",
    }
    for name, text in files.items():
        (root / name).write_text(text)
    assert generic_layer_violations(root) == [
        f"{PACKAGE}/closedloop/_core.py:4 -> {PACKAGE}.kinematics",
        f"{PACKAGE}/closedloop/_core.py:5 -> {PACKAGE}.dynamics",
        f"{PACKAGE}/closedloop/_core.py:8 -> {PACKAGE}.model",
        f"{PACKAGE}/closedloop/_core.py:9 -> {PACKAGE}.lagrange",
        f"{PACKAGE}/closedloop/_spec.py:2 -> {PACKAGE}.trajectory",
        f"{PACKAGE}/closedloop/sub/__init__.py:1 -> {PACKAGE}.errors",
    ]
    assert front_end_violations(root) == [
        f"{PACKAGE}/dynamics.py:2 -> {PACKAGE}.viz.page",
        f"{PACKAGE}/kinematics.py:3 -> {PACKAGE}.cli",
    ]
