"""Static import checking of generated Robotarium files (``ast`` based; nothing is imported).

Every ``import``/``from ... import`` statement of every generated file, at any depth (module
level, inside functions, inside ``try``), and every ``importlib.import_module("...")`` /
``__import__("...")`` call with a literal name, must resolve to the standard library of the
server's Python, a distribution of the server's library list, ``rps``, or one of the modules
shipped in the export itself.

One exception, recorded in the manifest: an import *inside a function* and *inside a ``try``
whose handler catches ``ImportError``* is an optional back end (the safety filter's lazy
``piqp``/``qpsolvers`` imports): the code reports its absence itself, and an export plugs in
the CVXOPT solver so those functions are never reached.  Such imports may name modules the
server lacks; they are listed with ``"optional": true``.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from formation.errors import ExportError
from harness.export.libraries import SERVER_LIBRARIES_DATE, server_libraries, stdlib_modules

__all__ = ["ImportRecord", "check_imports", "collect_imports", "import_origin"]


@dataclass(frozen=True)
class ImportRecord:
    """One import found in a generated file.

    Attributes
    ----------
    file : str
        File name inside the export (``"main.py"``).
    lineno : int
        1-based line of the statement.
    module : str
        Absolute dotted module name (``"rps.utilities.transformations"``); ``"." * level + name``
        for a relative import.
    names : tuple of str
        Names taken by ``from module import ...`` (empty for ``import module``).
    kind : str
        ``"import"``, ``"from"`` or ``"dynamic"`` (``importlib.import_module`` / ``__import__``).
    scope : str
        ``"module"`` for top-level statements, ``"function"`` inside a function or class body.
    optional : bool
        Inside a ``try`` whose handlers catch ``ImportError`` (or ``ModuleNotFoundError``).
    """

    file: str
    lineno: int
    module: str
    names: tuple[str, ...]
    kind: str
    scope: str
    optional: bool = False

    @property
    def top_level(self) -> str:
        """First component of the module name (``"rps"`` for ``rps.utilities.misc``)."""
        return self.module.split(".", 1)[0]

    def to_dict(self) -> dict:
        return {
            "file": self.file,
            "line": self.lineno,
            "module": self.module,
            "names": list(self.names),
            "kind": self.kind,
            "scope": self.scope,
            "optional": self.optional,
        }


def _catches_import_error(node: ast.expr | None) -> bool:
    if node is None:
        return False
    if isinstance(node, ast.Tuple):
        return any(_catches_import_error(e) for e in node.elts)
    name = node.id if isinstance(node, ast.Name) else getattr(node, "attr", "")
    return name in ("ImportError", "ModuleNotFoundError")


class _Collector(ast.NodeVisitor):
    def __init__(self, file: str) -> None:
        self.file = file
        self.depth = 0
        self.guard = 0
        self.records: list[ImportRecord] = []
        self.unresolved: list[tuple[int, str]] = []

    def _scope(self) -> str:
        return "module" if self.depth == 0 else "function"

    def _nested(self, node: ast.AST) -> None:
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = _nested
    visit_AsyncFunctionDef = _nested
    visit_ClassDef = _nested
    visit_Lambda = _nested

    def visit_Try(self, node: ast.Try) -> None:
        catches = any(_catches_import_error(h.type) for h in node.handlers)
        self.guard += catches
        for stmt in node.body:
            self.visit(stmt)
        self.guard -= catches
        for part in (*node.handlers, *node.orelse, *node.finalbody):
            self.visit(part)

    visit_TryStar = visit_Try

    def _rec(self, lineno: int, module: str, names: tuple[str, ...], kind: str) -> ImportRecord:
        return ImportRecord(
            self.file, lineno, module, names, kind, self._scope(), optional=self.guard > 0
        )

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self.records.append(self._rec(node.lineno, alias.name, (), "import"))

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        module = "." * node.level + (node.module or "")
        names = tuple(alias.name for alias in node.names)
        self.records.append(self._rec(node.lineno, module, names, "from"))

    def visit_Call(self, node: ast.Call) -> None:
        func = node.func
        is_dynamic = (isinstance(func, ast.Name) and func.id == "__import__") or (
            isinstance(func, ast.Attribute)
            and func.attr == "import_module"
            and isinstance(func.value, ast.Name)
            and func.value.id == "importlib"
        )
        if is_dynamic:
            arg = node.args[0] if node.args else None
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                self.records.append(self._rec(node.lineno, arg.value, (), "dynamic"))
            else:
                self.unresolved.append((node.lineno, ast.unparse(node)))
        self.generic_visit(node)


def collect_imports(file: str, source: str) -> tuple[list[ImportRecord], list[tuple[int, str]]]:
    """Every import of one file, and the dynamic imports whose module name is not a literal.

    Parameters
    ----------
    file : str
        Name used in records and messages.
    source : str
        The file's Python source.

    Returns
    -------
    records : list of ImportRecord
    unresolved : list of (lineno, call source)
    """
    try:
        tree = ast.parse(source, filename=file)
    except SyntaxError as exc:
        raise ExportError(
            f"{file}:{exc.lineno}: cannot parse the generated file: {exc.msg}"
        ) from None
    collector = _Collector(file)
    collector.visit(tree)
    return collector.records, collector.unresolved


def import_origin(top_level: str, local_modules: Iterable[str] = ()) -> str | None:
    """Where the server would find top-level module ``top_level``, or ``None`` if nowhere.

    Returns one of ``"local"`` (shipped in the export), ``"rps"``, ``"stdlib"``, ``"server"``.
    """
    if top_level in set(local_modules):
        return "local"
    if top_level == "rps":
        return "rps"
    if top_level in stdlib_modules():
        return "stdlib"
    if server_libraries().provides(top_level):
        return "server"
    return None


def check_imports(
    files: Mapping[str, str], local_modules: Iterable[str] | None = None
) -> list[ImportRecord]:
    """Check every import of the generated ``files`` against what the server has.

    Parameters
    ----------
    files : mapping
        File name (``"main.py"``) -> Python source, for every ``.py`` file of the export.
    local_modules : iterable of str, optional
        Module names shipped in the export; defaults to the stems of ``files``.

    Returns
    -------
    list of ImportRecord
        Every import, in file order then line order.

    Raises
    ------
    ExportError
        Naming each import (other than an optional back end, see the module docstring) that
        the server cannot satisfy and the file and line it is in; also
        for relative imports (a submission is a flat set of files) and for dynamic imports whose
        module name is computed (they cannot be checked).
    """
    if local_modules is None:
        local_modules = [name[:-3] for name in files if name.endswith(".py")]
    local = set(local_modules)
    records: list[ImportRecord] = []
    problems: list[str] = []
    for file in sorted(files):
        found, unresolved = collect_imports(file, files[file])
        records.extend(found)
        for lineno, call in unresolved:
            problems.append(
                f"{file}:{lineno}: dynamic import {call} has a computed module name, "
                "so it cannot be checked against the server's libraries"
            )
        for rec in found:
            if rec.module.startswith("."):
                problems.append(
                    f"{file}:{rec.lineno}: relative import 'from {rec.module} import ...' "
                    "cannot work in a flat Robotarium submission"
                )
            elif import_origin(rec.top_level, local) is None and not (
                rec.optional and rec.scope == "function"
            ):
                problems.append(
                    f"{file}:{rec.lineno}: import of '{rec.module}' is not available on the "
                    f"Robotarium server (not in the standard library, not in the server's "
                    f"library list of {SERVER_LIBRARIES_DATE}, not rps and not a file of this "
                    "export)"
                )
    if problems:
        raise ExportError(
            "refusing to export: the generated files import what the Robotarium cannot "
            "provide:\n  " + "\n  ".join(problems)
        )
    return records
