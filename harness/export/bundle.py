"""Collect the project modules a script needs and rewrite them as flat files.

Starting from the script, every import of a bundled package (``formation``; ``robot_models`` where
a script uses the sheet for control) is followed, at any depth, and each module found is read
from its source file, rewritten by :mod:`harness.export.rewrite` and named by
:func:`~harness.export.rewrite.flat_name` (``formation.safety.obstacle`` ->
``formation_safety_obstacle.py``).  Nothing is imported; files are located from the package's
import spec.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from formation.errors import ExportError
from harness.export.rewrite import ModuleMap, V2Renames, flat_name, rewrite

__all__ = ["BundledFile", "bundle_modules", "module_file"]


@dataclass(frozen=True)
class BundledFile:
    """One file of the export: its name, text and where it came from (a project path or None)."""

    name: str
    text: str
    source: str | None


@cache
def _package_root(top: str) -> Path | None:
    spec = importlib.util.find_spec(top)
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def module_file(module: str) -> tuple[Path, bool] | None:
    """Source file of dotted project ``module`` and whether it is a package ``__init__``."""
    parts = module.split(".")
    root = _package_root(parts[0])
    if root is None:
        return None
    base = root.joinpath(*parts[1:])
    init = base / "__init__.py"
    if init.is_file():
        return init, True
    if len(parts) > 1 and base.with_suffix(".py").is_file():
        return base.with_suffix(".py"), False
    return None


_ROOT = Path(__file__).resolve().parents[2]  # the folder holding the harness package


def _project_path(path: Path) -> str:
    """``path`` relative to the project root (so manifests do not depend on the cwd)."""
    try:
        return path.resolve().relative_to(_ROOT).as_posix()
    except ValueError:
        return path.as_posix()


def bundle_modules(
    main_source: str,
    main_name: str,
    *,
    extra: dict[str, str] | None = None,
    v2: V2Renames | None = None,
    bundled_packages: tuple[str, ...] = ("formation", "robot_models"),
    notes: list[str] | None = None,
) -> tuple[str, dict[str, str], list[BundledFile]]:
    """Rewrite ``main_source`` and every project module it reaches.

    Parameters
    ----------
    main_source : str
        The script's source.
    main_name : str
        Its file name in the export (``"main.py"``).
    extra : dict, optional
        Further generated files (name -> source) to rewrite and follow (the QP adapter).
    v2 : V2Renames, optional
        V2 renames for the V2 target.
    bundled_packages : tuple of str
        Packages whose modules are copied in.
    notes : list, optional
        Receives the V2 behaviour notes of :func:`~harness.export.rewrite.rewrite`.

    Returns
    -------
    main_text : str
        The rewritten script.
    extra_text : dict
        The rewritten extra files.
    modules : list of BundledFile
        The flat copies of the bundled modules, sorted by name.
    """
    modules = ModuleMap(bundled_packages=bundled_packages, resolver=lambda m: module_file(m))
    main_text = rewrite(main_source, main_name, modules, v2=v2, notes=notes)
    extra_text = {
        name: rewrite(src, name, modules, v2=v2, notes=notes) for name, src in (extra or {}).items()
    }
    done: dict[str, BundledFile] = {}
    while True:
        pending = sorted(m for m in modules.bundled if m not in done)
        if not pending:
            break
        for module in pending:
            found = module_file(module)
            if found is None:
                raise ExportError(
                    f"cannot export: module '{module}' is imported but its source file was "
                    "not found"
                )
            path, is_package = found
            package = module if is_package else module.rpartition(".")[0]
            text = rewrite(
                path.read_text(encoding="utf-8"),
                _project_path(path),
                modules,
                package=package or None,
                v2=v2,
                notes=notes,
            )
            name = flat_name(module) + ".py"
            done[module] = BundledFile(name=name, text=text, source=_project_path(path))
    return main_text, extra_text, sorted(done.values(), key=lambda f: f.name)
