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
    "legacy_numpy_names",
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


class _RpsExamplesFinder(importlib.abc.MetaPathFinder):
    """``rps.examples.a.b.c`` → the file ``a/b/c.py`` next to the script (or in a parent folder).

    The reference's examples import their siblings through the package path
    (``from rps.examples.state_estimation.extended_kalman_filter.uni_ekf import ...``); run
    from their own folder, that path is found by walking up from the script's folder until
    ``a/b/c.py`` exists there, or, failing that, ``c.py`` in the script's folder.
    """

    def __init__(self, script_dir: Path) -> None:
        self.script_dir = Path(script_dir)

    def _locate(self, parts: list[str]) -> Path | None:
        for base in (self.script_dir, *self.script_dir.parents):
            cand = base.joinpath(*parts)
            if cand.with_suffix(".py").is_file():
                return cand.with_suffix(".py")
            if (cand / "__init__.py").is_file():
                return cand / "__init__.py"
        leaf = self.script_dir / f"{parts[-1]}.py"
        return leaf if leaf.is_file() else None

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "rps.examples" and not fullname.startswith("rps.examples."):
            return None
        parts = fullname.split(".")[2:]
        import importlib.machinery
        import importlib.util

        if not parts:
            spec = importlib.machinery.ModuleSpec(fullname, None, is_package=True)
            spec.submodule_search_locations = []
            return spec
        found = self._locate(parts)
        if found is not None:
            return importlib.util.spec_from_file_location(fullname, found)
        if any(b.joinpath(*parts).is_dir() for b in (self.script_dir, *self.script_dir.parents)):
            # an intermediate package folder without __init__.py: a namespace
            spec = importlib.machinery.ModuleSpec(fullname, None, is_package=True)
            spec.submodule_search_locations = []
            return spec
        return None  # not there: the next finder refuses it with a clear error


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
def rps_redirect(
    version: str | None = None, *, solver: str = "rps", script_dir=None
) -> Iterator[dict[str, types.ModuleType]]:
    """Make ``import rps...`` resolve to the harness inside the ``with`` block only.

    ``version`` (``"0.0.0"``, ``"v1-master"``, ``"v2"``) gives the modules of that reference's
    rule set, with exactly its public names (:func:`harness.utilities.versions.rps_modules`);
    None: the harness's own modules (V1 and V2 names together).  ``script_dir``: where
    ``rps.examples.*`` imports are looked up (:class:`_RpsExamplesFinder`).
    """
    if version is None:
        table = _alias_table()
    else:
        from harness.utilities.versions import rps_modules

        table = rps_modules(version, solver)
    saved = {k: v for k, v in sys.modules.items() if k == "rps" or k.startswith("rps.")}
    for k in saved:
        del sys.modules[k]
    finders: list = []
    if script_dir is not None:
        finders.append(_RpsExamplesFinder(Path(script_dir)))
    finders.append(_RpsFinder(table))
    sys.modules.update(table)
    for f in reversed(finders):
        sys.meta_path.insert(0, f)
    try:
        yield table
    finally:
        for f in finders:
            with contextlib.suppress(ValueError):
                sys.meta_path.remove(f)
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


#: NumPy names removed in NumPy 1.24 / 2.0 that old Robotarium scripts use, and stand-ins.
_LEGACY_NUMPY = {
    "mat": lambda: np.asmatrix,
    "float": lambda: float,
    "int": lambda: int,
    "bool": lambda: bool,
    "object": lambda: object,
    "str": lambda: str,
    "complex": lambda: complex,
    "float_": lambda: np.float64,
    "complex_": lambda: np.complex128,
    "NaN": lambda: np.nan,
    "Inf": lambda: np.inf,
    "Infinity": lambda: np.inf,
    "infty": lambda: np.inf,
    "NINF": lambda: -np.inf,
    "PINF": lambda: np.inf,
    "product": lambda: np.prod,
    "cumproduct": lambda: np.cumprod,
    "alltrue": lambda: np.all,
    "sometrue": lambda: np.any,
    "asscalar": lambda: lambda a: np.asarray(a).item(),
    "row_stack": lambda: np.vstack,
}


@contextlib.contextmanager
def legacy_numpy_names() -> Iterator[list[str]]:
    """Inside the block, NumPy names removed in NumPy 2 (``np.mat`` …) exist again.

    Only missing names are added (and removed afterwards).  The first use of any of them emits
    one :class:`formation.errors.HarnessWarning` naming it and its stand-in.
    """
    import warnings

    from formation.errors import HarnessWarning

    added: list[str] = []
    announced: list[bool] = []

    def wrap(name, value):
        if not callable(value) or isinstance(value, type):
            return value

        def legacy(*args, **kwargs):
            if not announced:
                announced.append(True)
                warnings.warn(
                    f"np.{name} was removed from NumPy {np.__version__.split('.')[0]}; "
                    f"--as-rps stands in {getattr(value, '__name__', value)!s} for it (and for "
                    "the other removed names old Robotarium scripts use)",
                    HarnessWarning,
                    stacklevel=2,
                )
            return value(*args, **kwargs)

        legacy.__name__ = name
        return legacy

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, make in _LEGACY_NUMPY.items():
            try:
                present = hasattr(np, name)
            except Exception:
                present = False
            if not present:
                setattr(np, name, wrap(name, make()))
                added.append(name)
    try:
        yield added
    finally:
        for name in added:
            with contextlib.suppress(AttributeError):
                delattr(np, name)


def _rps_version_for(script: Path, requested: str | None) -> tuple[str, str]:
    """``(version, how it was chosen)`` for an ``--as-rps`` run."""
    if requested is not None:
        from harness.utilities.versions import rule_set

        rule_set(requested)
        return requested, "--rps-version"
    from harness.utilities.versions import infer_rps_version

    try:
        source = script.read_text(encoding="utf-8", errors="replace")
    except OSError:  # pragma: no cover - checked before
        source = ""
    version, reason = infer_rps_version(source)
    return version, f"inferred: {reason}"


def run_script(
    path: str | os.PathLike,
    argv: Sequence[str] = (),
    *,
    as_rps: bool = False,
    physics: bool = False,
    noise: bool = False,
    seed: int | None = None,
    show: bool = False,
    rps_version: str | None = None,
    skip_startup: bool = False,
    rps_solver: str = "rps",
    max_steps: int | None = None,
) -> dict:
    """Run a Robotarium script as ``__main__``; return its global namespace.

    Without ``as_rps``, importing ``rps`` raises :class:`RpsImportError` (whether or not the real
    package is installed): the harness never runs a script on another simulator unasked.
    ``seed`` seeds numpy's global generator and :mod:`random` before the script starts, and is
    passed on as ``--seed N`` when the script declares that option (:func:`script_seed_argv`).

    With ``as_rps`` the script runs under a reference's rule set: ``rps_version`` (or the one
    inferred from the names it uses, reported on stderr), V2's start-up phase unless
    ``skip_startup``, the barrier QPs of ``rps_solver`` (``"rps"``: the reference's cvxopt
    QP; ``"harness"``: the harness's solver), NumPy's removed names, ``rps.examples.*``
    imports from the script's folder.  ``max_steps`` ends the run (cleanly) after that many
    steps; a headless ``--as-rps`` run defaults to 20 000 (11 simulated minutes) so that a
    ``while True`` loop ends.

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
    rps_options: dict = {}
    if as_rps:
        version, how = _rps_version_for(script, rps_version)
        from harness.utilities.versions import rule_set

        rules = rule_set(version)
        print(
            f"harness run --as-rps: rule set {version} ({rules.description}); {how}",
            file=sys.stderr,
        )
        rps_options = {
            "rps_version": version,
            "checks": rules.checks,
            "saturation": rules.saturation,
            "skip_startup": bool(skip_startup),
            "rps_solver": rps_solver,
        }
        if max_steps is None and not show:
            max_steps = 20_000
        redirect = _as_rps_context(version, rps_solver, script.parent)
    else:
        redirect = rps_guard(script)
    if max_steps is not None:
        rps_options["max_steps"] = int(max_steps)
    from harness import robotarium as _r

    try:
        with (
            robotarium_session(physics=physics, noise=noise, seed=seed, headless=not show),
            redirect,
        ):
            _r._session["options"].update(rps_options)
            try:
                return runpy.run_path(str(script), run_name="__main__")
            except _r.StepLimitReached as exc:
                print(f"harness run: {exc}", file=sys.stderr)
                return {}
    finally:
        sys.argv, sys.path[:] = old_argv, old_path


@contextlib.contextmanager
def _as_rps_context(version: str, solver: str, script_dir: Path):
    with rps_redirect(version, solver=solver, script_dir=script_dir), legacy_numpy_names():
        yield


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
            rps_version=getattr(args, "rps_version", None),
            skip_startup=bool(getattr(args, "skip_startup", False)),
            max_steps=getattr(args, "max_steps", None),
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
