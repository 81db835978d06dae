"""``harness run SCRIPT.py`` and ``harness run --as-rps SCRIPT.py``: run Robotarium scripts.

A script runs as ``__main__`` (:func:`runpy.run_path`) with ``sys.argv = [SCRIPT, *script_args]``
and its folder first on ``sys.path``, as ``python SCRIPT.py`` would.  ``--physics``, ``--noise``
and ``--seed`` become defaults for every :class:`~harness.robotarium.Robotarium` the script builds
(options the script passes itself win); without ``--show`` the run is headless.

With ``--as-rps`` the modules ``rps``, ``rps.robotarium``, ``rps.robotarium_abc`` and
``rps.utilities.*`` resolve to the harness for the duration of the run only (the real ``rps``
may be installed too: the redirect takes precedence, and any ``rps`` modules imported before
are put back afterwards). Without ``--as-rps``, importing ``rps`` is refused with a hint to use
it (:func:`rps_guard`), so a script never runs on another simulator unasked.

Errors raised by a script are reported against the user's code (:func:`report_script_error`).
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import importlib
import importlib.abc
import linecache
import os
import random
import runpy
import sys
import traceback
import types
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from formation.errors import ConfigError, HarnessError

__all__ = [
    "RpsImportError",
    "cmd_run_script",
    "robotarium_session",
    "rps_guard",
    "rps_redirect",
    "run_script",
    "script_seed_argv",
]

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

    Without ``as_rps``, importing ``rps`` raises :class:`RpsImportError` (whether or not the real
    package is installed): the harness never runs a script on another simulator unasked.
    ``seed`` seeds numpy's global generator and :mod:`random` before the script starts, and is
    passed on as ``--seed N`` when the script declares that option (:func:`script_seed_argv`).

    Raises
    ------
    ConfigError
        If ``path`` is not an existing ``.py`` file.
    RpsImportError
        If the script imports ``rps`` and ``as_rps`` is false.
    """
    script = Path(path)
    if script.suffix != ".py" or not script.is_file():
        raise ConfigError(f"SCRIPT must be an existing .py file, got {str(path)!r}")
    script = script.resolve()
    if not show:
        import matplotlib

        matplotlib.use("Agg", force=True)
    old_argv, old_path = sys.argv[:], sys.path[:]
    sys.argv = [str(script), *script_seed_argv(script, argv, seed)]
    sys.path.insert(0, str(script.parent))
    redirect = rps_redirect() if as_rps else rps_guard(script)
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
    except Exception as exc:
        return report_script_error(exc, target)
    finally:
        os.chdir(cwd)
    return 0


# ----------------------------------------------------------------------------------- --seed


def _declares_seed_option(script: Path) -> bool:
    """True when the script's source has a call ``*.add_argument(..., "--seed", ...)``."""
    try:
        tree = ast.parse(script.read_bytes(), filename=str(script))
    except (OSError, SyntaxError, ValueError):
        return False  # running it reports the error
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
        if name == "add_argument" and any(
            isinstance(a, ast.Constant) and a.value == "--seed" for a in node.args
        ):
            return True
    return False


def script_seed_argv(script: str | os.PathLike, argv: Sequence[str], seed: int | None) -> list:
    """The script's arguments with ``--seed N`` appended when the harness got ``--seed N``.

    Appended only when the script declares a ``--seed`` option with argparse
    (``parser.add_argument("--seed", ...)``, found by reading its source, not by running it)
    and its own arguments do not set ``--seed`` already (those win).  A script without the
    option is not given it (argparse would reject an unknown one); it still sees the seeded
    numpy global generator and :mod:`random` (:func:`robotarium_session`).
    """
    argv = [str(a) for a in argv]
    if seed is None or any(a == "--seed" or a.startswith("--seed=") for a in argv):
        return argv
    if not _declares_seed_option(Path(script)):
        return argv
    return [*argv, "--seed", str(int(seed))]


# ----------------------------------------------------------------------------------- rps guard


class RpsImportError(HarnessError, ModuleNotFoundError):
    """A script run without ``--as-rps`` imports the Robotarium's ``rps`` package."""


class _RpsGuard(importlib.abc.MetaPathFinder):
    """Refuses ``rps`` (and ``rps.*``) with a hint to use ``--as-rps``."""

    def __init__(self, script: Path) -> None:
        self.script = script

    def find_spec(self, fullname, path=None, target=None):
        if fullname == "rps" or fullname.startswith("rps."):
            raise RpsImportError(
                f"the script imports {fullname!r}, the Robotarium's own package; to run a "
                f"script written for rps on the harness, use `harness run --as-rps "
                f"{self.script.name}` (or import harness.robotarium and harness.utilities "
                "instead of rps)",
                name=fullname,
            )
        return None


@contextlib.contextmanager
def rps_guard(script: str | os.PathLike = "SCRIPT.py") -> Iterator[None]:
    """Inside the block, ``import rps...`` raises :class:`RpsImportError` (installed or not).

    ``rps`` modules imported before are hidden for the block and put back afterwards.
    """
    saved = {k: v for k, v in sys.modules.items() if k == "rps" or k.startswith("rps.")}
    for k in saved:
        del sys.modules[k]
    finder = _RpsGuard(Path(script))
    sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            sys.meta_path.remove(finder)
        for k in [k for k in sys.modules if k == "rps" or k.startswith("rps.")]:
            del sys.modules[k]
        sys.modules.update(saved)


# ----------------------------------------------------------------------------------- errors

_PROJECT_PACKAGES = ("harness", "formation", "robot_models", "experiments", "analysis")


def _library_dirs() -> tuple[str, ...]:
    """Folders whose files are not the user's: this project's packages, the standard library
    and site-packages (where runpy, importlib and numpy live)."""
    import sysconfig

    here = Path(__file__).resolve().parent.parent  # the folder holding the packages
    dirs = [str(here / name) + os.sep for name in _PROJECT_PACKAGES]
    for key in ("stdlib", "platstdlib", "purelib", "platlib"):
        with contextlib.suppress(KeyError):
            dirs.append(str(Path(sysconfig.get_paths()[key]).resolve()) + os.sep)
    return tuple(dirs)


def _is_user_file(filename: str, library: tuple[str, ...]) -> bool:
    if filename.startswith("<"):  # <frozen importlib._bootstrap>, <string>
        return False
    try:
        resolved = str(Path(filename).resolve())
    except OSError:  # pragma: no cover - an unresolvable path: not ours
        return True
    return not resolved.startswith(library)


def user_traceback(exc: BaseException) -> tuple[types.TracebackType | None, tuple | None]:
    """The traceback of ``exc`` from the first user frame on, and the innermost user frame.

    Leading frames of the harness, runpy and importlib (how the script was started) are
    dropped; frames below the user's call (numpy, the harness code that raised) are kept.
    Returns ``(None, None)`` when no frame is the user's (the error came before the script ran).
    The innermost user frame is ``(filename, lineno, function name)``.
    """
    library = _library_dirs()
    tb = exc.__traceback__
    first = None
    innermost = None
    while tb is not None:
        code = tb.tb_frame.f_code
        if _is_user_file(code.co_filename, library):
            if first is None:
                first = tb
            innermost = (code.co_filename, tb.tb_lineno, code.co_name)
        tb = tb.tb_next
    return first, innermost


def _display(filename: str) -> str:
    try:
        rel = os.path.relpath(filename)
    except ValueError:  # pragma: no cover - another drive on Windows
        return filename
    return filename if rel.startswith(os.pardir) else rel


def report_script_error(exc: Exception, script: str | os.PathLike) -> int:
    """Print an exception raised while running a user script; return the exit code.

    A harness error (:class:`~formation.errors.HarnessError`, e.g. an API call the Robotarium
    refuses) raised from the script's code is one line naming the script's ``file:line`` (the
    innermost user frame) and that line's source, exit code 2.  Any other exception prints its
    traceback trimmed to the user's frames (see :func:`user_traceback`), exit code 1.  An
    error raised before the script runs (no user frame) is re-raised unchanged.
    """
    first, innermost = user_traceback(exc)
    if first is None:
        raise exc
    if isinstance(exc, HarnessError):
        filename, lineno, func = innermost
        where = f"{_display(filename)}:{lineno}"
        if func != "<module>":
            where += f" (in {func})"
        line = linecache.getline(filename, lineno).strip()
        text = f"harness run: error: {where}: {exc}"
        if line:
            text += f"\n    {line}"
        print(text, file=sys.stderr)
        return 2
    lines = traceback.format_exception(type(exc), exc, first)
    print("".join(lines).rstrip("\n"), file=sys.stderr)
    print(
        f"harness run: the script {Path(script).name} raised {type(exc).__name__}", file=sys.stderr
    )
    return 1
