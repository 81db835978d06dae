"""``harness run SCRIPT.py`` and ``harness run --as-rps SCRIPT.py``: run Robotarium scripts.

A script runs as ``__main__`` (:func:`runpy.run_path`) with ``sys.argv = [SCRIPT, *script_args]``
and its folder first on ``sys.path``, as ``python SCRIPT.py`` would.  ``--physics``, ``--noise``
and ``--seed`` become defaults for every :class:`~harness.robotarium.Robotarium` the script builds
(options the script passes itself win); without ``--show`` the run is headless.

With ``--as-rps`` the modules ``rps``, ``rps.robotarium``, ``rps.robotarium_abc`` and
``rps.utilities.*`` resolve to the harness for the duration of the run only (the real ``rps``
may be installed too: the redirect takes precedence, and any ``rps`` modules imported before
are put back afterwards).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.abc
import os
import random
import runpy
import sys
import types
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from formation.errors import ConfigError

__all__ = ["cmd_run_script", "robotarium_session", "rps_redirect", "run_script"]

_UTILITY_MODULES = ("transformations", "barrier_certificates", "controllers", "graph", "misc")


def _alias_table() -> dict[str, types.ModuleType]:
    """``rps`` module names → harness modules (utilities that fail to import are left out)."""
    import harness.robotarium

    try:
        utilities = importlib.import_module("harness.utilities")
    except ImportError:  # pragma: no cover - a broken install: rps.utilities.* then fail clearly
        utilities = types.ModuleType("rps.utilities")
        utilities.__path__ = []
    table: dict[str, types.ModuleType] = {
        "rps.robotarium": harness.robotarium,
        "rps.robotarium_abc": harness.robotarium,
        "rps.utilities": utilities,
    }
    for name in _UTILITY_MODULES:
        try:
            table[f"rps.utilities.{name}"] = importlib.import_module(f"harness.utilities.{name}")
        except ImportError:  # pragma: no cover - a broken install: that module fails clearly
            continue
    root = types.ModuleType("rps", "The harness standing in for the Robotarium's rps package.")
    root.__path__ = []  # a package, so `import rps.x` is looked up (and answered by the finder)
    root.__file__ = harness.robotarium.__file__
    root.robotarium = harness.robotarium
    root.robotarium_abc = harness.robotarium
    root.utilities = utilities
    table["rps"] = root
    return table


class _RpsFinder(importlib.abc.MetaPathFinder):
    """Refuses every ``rps.*`` module the harness does not provide (so the real one never loads)."""

    def __init__(self, provided: Sequence[str]) -> None:
        self.provided = sorted(provided)

    def find_spec(self, fullname, path=None, target=None):
        if fullname == "rps" or fullname.startswith("rps."):
            raise ModuleNotFoundError(
                f"--as-rps: module {fullname!r} has no harness counterpart; the harness provides "
                f"{', '.join(self.provided)}",
                name=fullname,
            )
        return None


@contextlib.contextmanager
def rps_redirect() -> Iterator[dict[str, types.ModuleType]]:
    """Make ``import rps...`` resolve to the harness inside the ``with`` block only."""
    table = _alias_table()
    saved = {k: v for k, v in sys.modules.items() if k == "rps" or k.startswith("rps.")}
    for k in saved:
        del sys.modules[k]
    finder = _RpsFinder(table)
    sys.modules.update(table)
    sys.meta_path.insert(0, finder)
    try:
        yield table
    finally:
        with contextlib.suppress(ValueError):
            sys.meta_path.remove(finder)
        for k in [k for k in sys.modules if k == "rps" or k.startswith("rps.")]:
            del sys.modules[k]
        sys.modules.update(saved)


@contextlib.contextmanager
def robotarium_session(
    *, physics: bool = False, noise: bool = False, seed: int | None = None, headless: bool = True
) -> Iterator[dict]:
    """Defaults for every Robotarium built inside the block (what ``harness run`` flags set).

    ``seed`` seeds the injected generator (initial poses, noise) and, for the script's own draws,
    numpy's legacy global generator and :mod:`random` (their states are restored afterwards).
    """
    from harness import robotarium as _r
    from harness.noise import NoiseModel

    options: dict = {}
    if physics:
        options["physics"] = True
    if seed is not None or noise:
        options["rng"] = np.random.default_rng(seed)
    if noise:
        options["noise"] = NoiseModel.default()
    previous = dict(_r._session)
    # Scripts written for rps draw from numpy's global generator (rps's own
    # generate_initial_conditions does): seed it for them, and put its state back afterwards.
    np_state = np.random.get_state()  # noqa: NPY002
    py_state = random.getstate()
    if seed is not None:
        np.random.seed(seed)  # noqa: NPY002
        random.seed(seed)
    _r._session.update(options=options, headless=headless)
    try:
        yield options
    finally:
        _r._session.clear()
        _r._session.update(previous)
        np.random.set_state(np_state)  # noqa: NPY002
        random.setstate(py_state)


def run_script(
    path: str | os.PathLike,
    argv: Sequence[str] = (),
    *,
    as_rps: bool = False,
    physics: bool = False,
    noise: bool = False,
    seed: int | None = None,
    show: bool = False,
) -> dict:
    """Run a Robotarium script as ``__main__``; return its global namespace.

    Raises
    ------
    ConfigError
        If ``path`` is not an existing ``.py`` file.
    """
    script = Path(path)
    if script.suffix != ".py" or not script.is_file():
        raise ConfigError(f"SCRIPT must be an existing .py file, got {str(path)!r}")
    script = script.resolve()
    if not show:
        import matplotlib

        matplotlib.use("Agg", force=True)
    old_argv, old_path = sys.argv[:], sys.path[:]
    sys.argv = [str(script), *argv]
    sys.path.insert(0, str(script.parent))
    redirect = rps_redirect() if as_rps else contextlib.nullcontext()
    try:
        with (
            robotarium_session(physics=physics, noise=noise, seed=seed, headless=not show),
            redirect,
        ):
            return runpy.run_path(str(script), run_name="__main__")
    finally:
        sys.argv, sys.path[:] = old_argv, old_path


def cmd_run_script(args: argparse.Namespace) -> int:
    """CLI handler of ``harness run SCRIPT.py [--as-rps] [--physics] [--noise] [--seed N]``."""
    if getattr(args, "overrides", None):
        raise ConfigError(f"--set applies to experiments, not to scripts; got {args.overrides}")
    if getattr(args, "coupled", False):
        raise ConfigError("--coupled applies to experiments, not to scripts")
    argv = list(getattr(args, "script_args", []) or [])
    out = getattr(args, "out", None)
    cwd = os.getcwd()
    target = os.path.abspath(args.target)
    if out:
        if Path(out).exists() and not Path(out).is_dir():
            raise ConfigError(f"--out {out!r}: exists and is not a folder")
        try:
            Path(out).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--out {out!r}: cannot create the folder ({exc.strerror})") from None
        os.chdir(out)
    try:
        run_script(
            target,
            argv,
            as_rps=bool(args.as_rps),
            physics=bool(args.physics),
            noise=bool(args.noise),
            seed=args.seed,
            show=bool(args.show),
        )
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    finally:
        os.chdir(cwd)
    return 0
