"""Lazy public names for a package (PEP 562): each is imported from its submodule on first use.

Used by ``rrc_rrs_pin`` and ``rrc_rrs_pin.closedloop``, so that importing
either (or only its exception family) does not load Pinocchio.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_attributes(
    package: str, module_of: Mapping[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """Return a package's ``__getattr__`` and ``__dir__`` for names imported on first use.

    Args:
        package: the package's dotted name (its ``__name__``).
        module_of: each lazy public name and the submodule (relative to
            ``package``) that defines it.
        namespace: the package's ``globals()``; a name once imported is
            stored there, so that later look-ups skip ``__getattr__``.
    """

    def __getattr__(name: str) -> Any:
        module = module_of.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(module_of))

    return __getattr__, __dir__
