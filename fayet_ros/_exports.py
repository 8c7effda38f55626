"""Subpackages export their public names lazily (PEP 562): importing one module of a
subpackage does not import its siblings (``fayet_ros.bag.cdr`` without rosbags)."""

from __future__ import annotations

from collections.abc import Callable
import importlib
from typing import Any


def lazy(package: str, where: dict[str, list[str]]) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``package`` that imports each name of {module: [names]}
    from its module when it is first asked for."""
    home = {name: module for module, names in where.items() for name in names}

    def __getattr__(name: str) -> Any:
        if name not in home:
            raise AttributeError(f'module {package!r} has no attribute {name!r}')
        return getattr(importlib.import_module(f'{package}.{home[name]}'), name)

    return __getattr__
