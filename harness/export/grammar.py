"""Python 3.10 compatibility checks of generated files (the server's Python, inferred).

Two checks, both static:

1. the file parses with Python 3.10's grammar (``ast.parse(..., feature_version=(3, 10))``),
   which rejects e.g. ``except*`` and PEP 695 type parameters;
2. it uses none of the standard-library names added after 3.10 that a script is likely to reach
   for (``typing.Self``, ``datetime.UTC``, ``ExceptionGroup``, ``itertools.batched``, ...).
   This table is a safety net, not a complete API diff.
"""

from __future__ import annotations

import ast
import builtins
from collections.abc import Mapping

from formation.errors import ExportError
from harness.export.libraries import SERVER_PYTHON

__all__ = ["NEWER_THAN_310", "check_python310"]

#: Standard-library names absent from Python 3.10 -> the version that added them.
NEWER_THAN_310: dict[str, str] = {
    "typing.Self": "3.11",
    "typing.LiteralString": "3.11",
    "typing.Never": "3.11",
    "typing.assert_never": "3.11",
    "typing.assert_type": "3.11",
    "typing.reveal_type": "3.11",
    "typing.Required": "3.11",
    "typing.NotRequired": "3.11",
    "typing.TypeVarTuple": "3.11",
    "typing.Unpack": "3.11",
    "typing.dataclass_transform": "3.11",
    "typing.override": "3.12",
    "typing.TypeAliasType": "3.12",
    "typing.ReadOnly": "3.13",
    "typing.TypeIs": "3.13",
    "datetime.UTC": "3.11",
    "enum.StrEnum": "3.11",
    "asyncio.TaskGroup": "3.11",
    "asyncio.timeout": "3.11",
    "itertools.batched": "3.12",
    "math.cbrt": "3.11",
    "math.exp2": "3.11",
    "hashlib.file_digest": "3.11",
    "operator.call": "3.11",
    "contextlib.chdir": "3.11",
    "builtins.ExceptionGroup": "3.11",
    "builtins.BaseExceptionGroup": "3.11",
    "builtins.PythonFinalizationError": "3.13",
}


def _newer_names(file: str, tree: ast.AST) -> list[str]:
    aliases: dict[str, str] = {}  # local name -> module or module.attr
    problems: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                top = a.name.split(".")[0]
                aliases[a.asname or top] = a.name if a.asname else top
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            for a in node.names:
                full = f"{node.module}.{a.name}"
                aliases[a.asname or a.name] = full
                if full in NEWER_THAN_310:
                    problems.append(
                        f"{file}:{node.lineno}: '{full}' needs Python {NEWER_THAN_310[full]} "
                        f"(the server runs {SERVER_PYTHON[0]}.{SERVER_PYTHON[1]})"
                    )
    for node in ast.walk(tree):
        full = None
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            base = aliases.get(node.value.id)
            if base is not None:
                full = f"{base}.{node.attr}"
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load):
            if node.id not in aliases and hasattr(builtins, node.id):
                full = f"builtins.{node.id}"
        if full in NEWER_THAN_310:
            problems.append(
                f"{file}:{node.lineno}: '{full}' needs Python {NEWER_THAN_310[full]} "
                f"(the server runs {SERVER_PYTHON[0]}.{SERVER_PYTHON[1]})"
            )
    return problems


def check_python310(files: Mapping[str, str]) -> None:
    """Check that every generated file would run on the server's Python 3.10.

    Parameters
    ----------
    files : mapping
        File name -> Python source.

    Raises
    ------
    ExportError
        Naming the file, line and construct that Python 3.10 does not accept.
    """
    problems: list[str] = []
    for file in sorted(files):
        try:
            tree = ast.parse(files[file], filename=file, feature_version=SERVER_PYTHON)
        except SyntaxError as exc:
            problems.append(
                f"{file}:{exc.lineno}: not valid Python {SERVER_PYTHON[0]}.{SERVER_PYTHON[1]} "
                f"syntax: {exc.msg}"
            )
            continue
        problems.extend(_newer_names(file, tree))
    if problems:
        raise ExportError(
            "refusing to export: the generated files need a newer Python than the Robotarium "
            "server's:\n  " + "\n  ".join(problems)
        )
