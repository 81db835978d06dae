"""Check calls of rps functions in generated code against the installed reference ``rps`` (V1).

The harness extends some rps functions with extra keywords (``rng=``, ``physics=``, ...); a script
that uses them runs on the harness but fails on the testbed; so do calls of the V1 functions
that are broken in rps (:data:`BROKEN_V1`), which the harness implements correctly.  For the V1
target, when the
reference simulator is installed (the ``test`` extra), every call of a name imported from ``rps``
(``from rps.x import f; f(...)``, ``import rps.x as m; m.f(...)``) is bound to the real
function's signature with :meth:`inspect.Signature.bind`; calls with ``*args``/``**kwargs`` are
skipped.  Importing ``rps.utilities.barrier_certificates`` overwrites ``cvxopt.solvers.options``;
they are restored afterwards.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import inspect
from collections.abc import Mapping

from formation.errors import ExportError

__all__ = ["BROKEN_V1", "check_rps_calls", "rps_available"]

#: V1 functions that exist but raise whenever called, in the PyPI package and on the 2020–2025 V1
#: master (robotarium-api.md §2.2, §2.5): a call binds to the signature and still fails on the
#: testbed, so it is refused with what to use instead.
BROKEN_V1: dict[tuple[str, str], str] = {
    ("rps.utilities.misc", "at_position"): (
        "raises NameError on rps 2020 and the V1 master up to 2025 (issue #15, an assertion "
        "names an undefined variable; fixed only on v1.0.0/main in 2026): compare "
        "np.linalg.norm(states[:2] - points, axis=0) with the tolerance, or use at_pose"
    ),
    (
        "rps.utilities.barrier_certificates",
        "create_unicycle_differential_drive_barrier_certificate",
    ): (
        "raises NameError on rps 2020 and every V1 master (its QP solver module is never "
        "imported): use create_unicycle_differential_drive_barrier_certificate_with_boundary"
    ),
}


def rps_available() -> bool:
    """Whether the reference ``rps`` package is importable."""
    return importlib.util.find_spec("rps") is not None


def _import_rps(module: str):
    try:
        from cvxopt import solvers
    except ImportError:  # pragma: no cover - cvxopt comes with rps
        solvers = None
    saved = dict(solvers.options) if solvers is not None else None
    try:
        return importlib.import_module(module)
    except ImportError:
        return None
    finally:
        if solvers is not None:
            solvers.options.clear()
            solvers.options.update(saved)


def _bindings(tree: ast.AST) -> tuple[dict[str, tuple[str, str]], dict[str, str]]:
    names: dict[str, tuple[str, str]] = {}  # local name -> (rps module, attribute)
    modules: dict[str, str] = {}  # local alias -> rps module
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("rps"):
            for a in node.names:
                names[a.asname or a.name] = (node.module, a.name)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("rps") and a.asname:
                    modules[a.asname] = a.name
    return names, modules


def check_rps_calls(files: Mapping[str, str]) -> int:
    """Bind every static call of an rps function to the installed rps V1 signature.

    Returns
    -------
    int
        Number of calls checked.

    Raises
    ------
    ExportError
        Naming the file, line, function and the argument rps does not accept.
    """
    checked = 0
    problems = []
    for file in sorted(files):
        tree = ast.parse(files[file], filename=file)
        names, modules = _bindings(tree)
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            if any(isinstance(a, ast.Starred) for a in node.args) or any(
                kw.arg is None for kw in node.keywords
            ):
                continue
            func = node.func
            target = None
            if isinstance(func, ast.Name) and func.id in names:
                target = names[func.id]
            elif (
                isinstance(func, ast.Attribute)
                and isinstance(func.value, ast.Name)
                and func.value.id in modules
            ):
                target = (modules[func.value.id], func.attr)
            if target is None:
                continue
            if target in BROKEN_V1:
                problems.append(
                    f"{file}:{node.lineno}: {target[0]}.{target[1]}() {BROKEN_V1[target]}"
                )
                continue
            module = _import_rps(target[0])
            obj = getattr(module, target[1], None) if module is not None else None
            if obj is None:
                problems.append(f"{file}:{node.lineno}: rps has no {target[0]}.{target[1]}")
                continue
            try:
                sig = inspect.signature(obj)
            except (TypeError, ValueError):  # pragma: no cover - builtins
                continue
            try:
                sig.bind(*node.args, **{kw.arg: kw.value for kw in node.keywords})
            except TypeError as exc:
                problems.append(
                    f"{file}:{node.lineno}: {target[0]}.{target[1]}() on the Robotarium: {exc}"
                )
            checked += 1
    if problems:
        raise ExportError(
            "refusing to export: calls that the Robotarium's rps does not accept:\n  "
            + "\n  ".join(problems)
        )
    return checked
