"""Subpackages export their public names lazily (PEP 562): importing one module of a
subpackage does not import its siblings (``fayet_ros.bag.cdr`` without rosbags).

A package lists its public names once, as ``from module import Name as Name`` under
``if TYPE_CHECKING:`` (what the type checker and the linter read as re-exports); the
package's ``__all__`` and ``__getattr__`` are read from those lines of its own source.
"""

from __future__ import annotations

import ast
from collections.abc import Callable
import importlib
from pathlib import Path
from typing import Any


def type_checking_imports(source: str) -> dict[str, str]:
    """{name: module} of the ``from module import name`` statements under a top-level
    ``if TYPE_CHECKING:`` of a module's source."""
    home: dict[str, str] = {}
    for node in ast.parse(source).body:
        if isinstance(node, ast.If) and getattr(node.test, 'id', None) == 'TYPE_CHECKING':
            for statement in node.body:
                if isinstance(statement, ast.ImportFrom) and statement.module:
                    for alias in statement.names:
                        home[alias.asname or alias.name] = statement.module
    return home


def lazy_exports(package: str, init_file: str) -> tuple[list[str], Callable[[str], Any]]:
    """``(__all__, __getattr__)`` for ``package``, whose ``__init__`` is ``init_file``: each
    name of its TYPE_CHECKING imports imported from its module when first asked for."""
    home = type_checking_imports(Path(init_file).read_text(encoding='utf-8'))

    def __getattr__(name: str) -> Any:
        if name not in home:
            raise AttributeError(f'module {package!r} has no attribute {name!r}')
        return getattr(importlib.import_module(home[name]), name)

    return list(home), __getattr__
