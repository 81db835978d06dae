"""Run folders: every output folder is written whole, in one rename, by one writer at a time.

The mechanism (:class:`RunFolder`), used by ``harness run``, ``harness reproduce`` and meant for
``harness sweep`` (each of its runs in ``SWEEP/runs/<key>/``):

1. **Lock.** ``.<name>.lock`` beside the target ``<name>`` is opened and locked with
   :func:`fcntl.flock` (exclusive, non-blocking). A second writer fails at once with
   :class:`OutputLockedError` naming the lock and the PID holding it. The kernel drops the lock
   when its process dies, so a killed run never leaves a stale lock; the file is removed when
   the lock is released.
2. **Check.** A target that holds files is refused with :class:`OutputExistsError` unless
   ``overwrite`` is given; a target that is a file is a :class:`~formation.errors.ConfigError`.
3. **Stage.** Everything is written into a fresh hidden sibling ``.<name>.run-<hex>.tmp``.
4. **Publish.** When the run is complete: ``rename(stage, target)``; when overwriting, the old
   folder is first renamed aside to ``.<name>.old-<hex>``, the stage renamed in, and the old one
   deleted. SIGINT and SIGTERM are held back during these renames.

A run interrupted (Ctrl-C, an exception while saving) before step 4 removes its stage and leaves
the target as it was. A process killed between the two renames of step 4 leaves the old folder
aside; the next writer of that target (under the lock) puts it back (no target) or deletes it
(new target present), and deletes stale stages. So a target folder only ever holds the complete
files of one run.

Files get the usual modes under the user's umask (folders ``0o777 & ~umask``; files written by
:mod:`analysis.atomic` ``0o666 & ~umask``, and every file of a stage is given that mode before
it is published, whichever library wrote it).

Python API: :func:`run_to_folder` (one experiment into one folder, the unit a sweep reuses),
:func:`write_run` (a finished or failed :class:`~experiments.runner.RunResult` into a folder),
:func:`run_document` (the ``metrics.json`` document with the run metadata and the verdict) and
:func:`default_run_dir` (``runs/<id>/<UTC time>-seed<k>/``).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import re
import secrets
import shutil
import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from analysis.atomic import current_umask, write_text
from formation.errors import ConfigError, HarnessError

try:  # POSIX; the lock needs it
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "OutputExistsError",
    "OutputLockedError",
    "RunFolder",
    "default_run_dir",
    "locked",
    "run_document",
    "run_to_folder",
    "utc_stamp",
    "write_run",
]


class OutputExistsError(ConfigError):
    """The output folder already holds files and ``--overwrite`` was not given."""


class OutputLockedError(HarnessError, RuntimeError):
    """Another process is writing the same output folder (its lock file is held)."""


#: Test hook: ``HARNESS_TEST_PAUSE_AT="point[,point...]:FOLDER"`` makes a writer create
#: ``FOLDER/<point>.reached`` at each named point and wait (up to 120 s) for ``FOLDER/<point>.go``.
#: Points: ``locked``, ``staged``, ``written`` (all files in the stage, before the renames) and
#: ``swapped`` (old folder aside, new not yet in: SIGINT/SIGTERM are held back there). Used by the
#: tests that interrupt or race writers; unset, it costs one environment lookup per point.
_PAUSE_ENV = "HARNESS_TEST_PAUSE_AT"


def _pause(point: str) -> None:
    spec = os.environ.get(_PAUSE_ENV)
    if not spec:
        return
    points, _, folder = spec.partition(":")
    if point not in points.split(",") or not folder:
        return
    import time

    Path(folder, f"{point}.reached").write_text(str(os.getpid()))
    go = Path(folder, f"{point}.go")
    deadline = time.monotonic() + 120.0
    while not go.exists() and time.monotonic() < deadline:
        time.sleep(0.01)


def utc_stamp(now: _dt.datetime | None = None) -> str:
    """``YYYYmmddTHHMMSSZ`` of ``now`` (default: the current UTC time); safe in any file name."""
    now = now or _dt.datetime.now(_dt.timezone.utc)
    return now.astimezone(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")


def default_run_dir(
    experiment_id: str, seed: int, *, root: str | os.PathLike = "runs", stamp: str | None = None
) -> Path:
    """Claim and return a new empty folder ``<root>/<id>/<UTC time>-seed<k>/``.

    The folder is created here (``os.mkdir`` is the atomic claim), so two runs started in the
    same second with the same seed get ``...-seed<k>`` and ``...-seed<k>-2``.
    """
    base = Path(root) / str(experiment_id)
    base.mkdir(parents=True, exist_ok=True)
    name = f"{stamp or utc_stamp()}-seed{int(seed)}"
    for i in range(1, 1000):
        path = base / (name if i == 1 else f"{name}-{i}")
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise ConfigError(f"{base}: 999 run folders named {name}*; remove some")  # pragma: no cover


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Defer SIGINT/SIGTERM to the end of the block (main thread only; a no-op elsewhere).

    Python-level handlers that only record the signal are installed for the block (a signal
    mask would not do: the kernel may deliver a process signal to another thread, e.g. a
    progress bar's monitor); afterwards the previous handlers are restored and a recorded
    signal is re-delivered to them.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    names = [s for s in ("SIGINT", "SIGTERM") if hasattr(signal, s)]
    previous = {}
    for name in names:
        signum = getattr(signal, name)
        if signal.getsignal(signum) is None:  # a handler not set from Python: leave it
            continue
        previous[signum] = signal.signal(signum, lambda n, _frame: received.append(n))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(received):
            os.kill(os.getpid(), signum)  # now handled as it would have been


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _remove(path: Path) -> None:
    """Delete a folder tree, or just the link when ``path`` is a symbolic link."""
    if path.is_symlink():
        path.unlink()
    else:
        shutil.rmtree(path, ignore_errors=True)


def _is_empty_dir(path: Path) -> bool:
    return path.is_dir() and not any(path.iterdir())


class RunFolder:
    """Write one output folder whole: lock, stage, publish (see the module docstring).

    Use as a context manager; write into :attr:`path` (the stage) inside the block::

        with RunFolder("results/x", overwrite=True) as folder:
            write_text(folder.path / "metrics.json", text)
        # published at results/x on normal exit; nothing changed if the block raised

    Parameters
    ----------
    target
        The output folder (its parent is created if needed).
    overwrite
        Replace a folder that holds files (refused otherwise: :class:`OutputExistsError`).
    what
        How errors name the target (e.g. ``"--out"``).

    Attributes
    ----------
    path
        The stage folder to write into (inside the block).
    had_files
        Whether the target held files when the block started (a run being replaced).
    published
        Where the folder was published (after the block), ``None`` if it was not.
    """

    def __init__(
        self, target: str | os.PathLike, *, overwrite: bool = False, what: str = "--out"
    ) -> None:
        self.target = Path(os.path.abspath(target))
        self._shown = str(target)  # the path as the user gave it, for messages
        self.overwrite = bool(overwrite)
        self.what = what
        self.path: Path | None = None
        self.had_files = False
        self.published: Path | None = None
        self._destination: Path | None = None
        self._lock_fd: int | None = None
        name = self.target.name
        if not name:
            raise ConfigError(f"{what} {str(target)!r}: not a folder name")
        self._lock_path = self.target.with_name(f".{name}.lock")
        self._stage_re = re.compile(rf"^\.{re.escape(name)}\.run-[0-9a-f]{{8}}\.tmp$")
        self._old_re = re.compile(rf"^\.{re.escape(name)}\.old-[0-9a-f]{{8}}$")

    # ------------------------------------------------------------------ lock
    def _lock(self) -> None:
        if fcntl is None:  # pragma: no cover - not POSIX
            raise OutputLockedError("run folders need fcntl.flock (a POSIX system)")
        while True:
            try:
                fd = os.open(self._lock_path, os.O_RDWR | os.O_CREAT, 0o666)
            except OSError as exc:
                raise ConfigError(
                    f"{self.what} {self._shown!r}: cannot create the lock file "
                    f"{str(self._lock_path)!r} ({exc.strerror})"
                ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                try:
                    holder = os.read(fd, 64).decode("ascii", "replace").strip() or "?"
                finally:
                    os.close(fd)
                raise OutputLockedError(
                    f"{self.what} {self._shown!r} is being written by another run "
                    f"(PID {holder}, lock {self._lock_path}); wait for it to finish or choose "
                    "another folder"
                ) from None
            # the holder before us may have removed the file after we opened it: lock the
            # file that is at the path now, or another writer could lock a new one beside us
            try:
                same = os.stat(self._lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode("ascii"))
                self._lock_fd = fd
                return
            os.close(fd)

    def _unlock(self) -> None:
        if self._lock_fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self._lock_path)  # while still holding it (see _lock)
        os.close(self._lock_fd)
        self._lock_fd = None

    # ------------------------------------------------------------------ leftovers
    def _recover(self) -> None:
        """Under the lock: finish what a killed writer of this target left (module docstring)."""
        parent = self.target.parent
        for entry in parent.iterdir():
            if self._stage_re.match(entry.name):
                _remove(entry)
            elif self._old_re.match(entry.name):
                if not self.target.exists() and not self.target.is_symlink():
                    os.rename(entry, self.target)  # the previous results, put back
                else:
                    _remove(entry)

    # ------------------------------------------------------------------ context
    def __enter__(self) -> RunFolder:
        parent = self.target.parent
        for p in (self.target, *self.target.parents):
            if p.exists():
                if not p.is_dir():
                    raise ConfigError(
                        f"{self.what} {self._shown!r}: {str(p)!r} exists and is not a folder"
                    )
                break
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(
                f"{self.what} {self._shown!r}: cannot create {str(parent)!r} ({exc.strerror})"
            ) from None
        self._lock()
        try:
            _pause("locked")
            self._recover()
            self.had_files = self.target.is_dir() and not _is_empty_dir(self.target)
            if self.had_files and not self.overwrite:
                raise OutputExistsError(
                    f"{self.what} {self._shown!r} is not empty; pass --overwrite to replace "
                    "it whole, or choose a new folder"
                )
            if self.had_files:
                self._check_replaceable()
            while True:
                stage = parent / f".{self.target.name}.run-{secrets.token_hex(4)}.tmp"
                try:
                    stage.mkdir(0o777)  # the umask applies
                except FileExistsError:  # pragma: no cover - 1 in 4e9
                    continue
                except OSError as exc:
                    raise ConfigError(
                        f"{self.what} {self._shown!r}: cannot create a folder in "
                        f"{str(parent)!r} ({exc.strerror})"
                    ) from None
                break
            self.path = stage
            _pause("staged")
        except BaseException:
            self._discard()
            self._unlock()
            raise
        return self

    def _check_replaceable(self) -> None:
        """Refuse to replace the folder the user works in, their home, or a filesystem root."""
        target = self.target.resolve()
        cwd = Path.cwd().resolve()
        home = Path.home().resolve()
        reason = None
        if target == cwd or target in cwd.parents:
            reason = "it contains the current directory"
        elif target == home:
            reason = "it is the home directory"
        elif target.parent == target:
            reason = "it is a filesystem root"
        if reason:
            raise OutputExistsError(
                f"{self.what} {self._shown!r}: refusing to replace this folder ({reason}); "
                "choose a folder of its own"
            )

    def divert(self, destination: str | os.PathLike) -> None:
        """Publish at ``destination`` (a new folder) instead of the target."""
        self._destination = Path(destination)

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                try:
                    self._publish()
                except OutputExistsError:  # the complete run stays in its stage (see message)
                    raise
                except BaseException:
                    self._discard()
                    raise
            else:
                self._discard()
        finally:
            self._unlock()

    def _discard(self) -> None:
        if self.path is not None:
            shutil.rmtree(self.path, ignore_errors=True)
            self.path = None

    def _publish(self) -> None:
        stage = self.path
        assert stage is not None
        mode = 0o666 & ~current_umask()
        for root, _dirs, files in os.walk(stage):
            for f in files:
                p = os.path.join(root, f)
                if not os.path.islink(p):
                    os.chmod(p, mode)
        dest = self._destination or self.target
        _pause("written")
        with _signals_held():
            if dest.is_dir() and not _is_empty_dir(dest):
                if dest != self.target or not self.overwrite:
                    raise OutputExistsError(
                        f"{self.what} {str(dest)!r} was filled by another program during the "
                        f"run; the complete run is kept in {str(stage)!r}"
                    )
                old = dest.with_name(f".{dest.name}.old-{secrets.token_hex(4)}")
                os.rename(dest, old)
                _pause("swapped")
                os.rename(stage, dest)
                self.path, self.published = None, dest
                _fsync_dir(dest.parent)
                _remove(old)
            else:
                os.rename(stage, dest)  # onto nothing, or onto an empty folder
                self.path, self.published = None, dest
                _fsync_dir(dest.parent)


# ---------------------------------------------------------------------- documents and runs


def run_document(log, failure: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``metrics.json`` document of a run log: metrics, run metadata, failure, verdict.

    The metadata keys of ``log.meta["run"]`` (``modified``, ``config_sha256``, ``overrides``,
    ``noise``, ``physics``) are copied to the top level; ``failure`` (what
    :class:`~experiments.runner.RunFailedError` carries, without its traceback) is kept under
    ``"failure"``; ``"verdict"`` is :func:`analysis.verdict.verdict` of the document. For a
    failed run whose partial log has too few samples for the metrics, ``metrics`` is ``{}``
    and ``metrics_error`` says why.
    """
    from analysis.metrics import metrics_document
    from analysis.verdict import verdict

    try:
        doc = metrics_document(log)
    except Exception as exc:  # only for a failed run's partial log
        if failure is None:
            raise
        doc = {
            "experiment": log.experiment,
            "seed": log.seed,
            "solver": log.solver,
            "config": log.config,
            "metrics": {},
            "timing": {"wall_s": log.summary.get("timing_wall_s")},
            "metrics_error": f"{type(exc).__name__}: {exc}",
        }
    for key, value in (log.meta.get("run") or {}).items():
        doc.setdefault(key, value)
    if failure is not None:
        doc["failure"] = {k: v for k, v in failure.items() if k != "traceback"}
    doc["verdict"] = verdict(doc)
    return doc


def write_run(
    result,
    folder: str | os.PathLike,
    *,
    figures: bool = True,
    gif: bool = False,
    pdf: bool = False,
) -> dict[str, Any]:
    """Write a :class:`~experiments.runner.RunResult` into ``folder`` (a stage); return its doc.

    ``run.npz`` + ``run.json``, the figures (PNG; PDF too with ``pdf``), ``error.txt`` (the
    traceback) for a failed run, and ``metrics.json`` last. Figures of a failed run are best
    effort: if drawing the partial log fails, the document's ``figures_error`` says why.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    failure = result.failure
    result.log.save(folder)
    doc = run_document(result.log, failure)
    if failure is not None and failure.get("traceback"):
        write_text(folder / "error.txt", failure["traceback"])
    if figures:
        from analysis.figures import formats_for, make_figures

        try:
            make_figures(result.log, folder, gif=gif, formats=formats_for(pdf))
        except Exception as exc:
            if failure is None:
                raise
            doc["figures_error"] = f"{type(exc).__name__}: {exc}"
    write_text(folder / "metrics.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    return doc


def _flags(overrides: Iterable[str], noise: bool, physics: bool, coupled: bool) -> list[str]:
    out = list(overrides)
    if coupled:
        out.append("coupled=true")
    if physics:
        out.append("robotarium.physics=true")
    if noise:
        out.append("robotarium.noise=true")
    return out


def run_to_folder(
    target: str | os.PathLike,
    out: str | os.PathLike,
    *,
    seed: int | None = None,
    overrides: Iterable[str] = (),
    noise: bool = False,
    physics: bool = False,
    coupled: bool = False,
    overwrite: bool = False,
    figures: bool = True,
    gif: bool = False,
    pdf: bool = False,
    show: bool = False,
    solver: Any = None,
    progress: Callable[[int], object] | None = None,
) -> dict[str, Any]:
    """Run one experiment (id or YAML path) into the folder ``out``; return its metrics document.

    ``out`` is written whole through :class:`RunFolder` (lock, stage, one rename). A run that
    raises mid-run is still saved (partial log, ``metrics.json`` with verdict ``"failed"`` and
    the ``failure``: type, message, step, time): at ``out`` when ``out`` held no earlier run,
    otherwise beside it in ``<out>.failed-<UTC time>`` so the earlier results stay intact. The
    returned document is ``metrics.json``'s plus ``"out"``, the folder it was written to.
    ``noise``/``physics``/``coupled`` are the ``--noise``/``--physics``/``--coupled`` overrides;
    ``pdf`` adds PDF files of the figures (``--pdf``); ``progress(k)`` is called after each step.

    Raises
    ------
    OutputExistsError, OutputLockedError, ConfigError
        Before the run starts (the target is not touched).
    KeyboardInterrupt
        Propagated; nothing is published.
    """
    from experiments.runner import RunFailedError, run_experiment

    flags = _flags(overrides, noise, physics, coupled)
    with RunFolder(out, overwrite=overwrite) as folder:
        try:
            result = run_experiment(
                target, seed=seed, overrides=flags, show=show, solver=solver, progress=progress
            )
        except RunFailedError as exc:
            result = exc.result
        assert folder.path is not None
        doc = write_run(result, folder.path, figures=figures, gif=gif, pdf=pdf)
        if result.failure is not None and folder.had_files:
            aside = folder.target.with_name(f"{folder.target.name}.failed-{utc_stamp()}")
            n = 2
            while aside.exists():
                aside = aside.with_name(f"{folder.target.name}.failed-{utc_stamp()}-{n}")
                n += 1
            folder.divert(aside)
    doc["out"] = str(folder.published)
    return doc


@contextlib.contextmanager
def locked(target: str | os.PathLike, *, what: str = "--out") -> Iterator[Path]:
    """Hold the writer lock of the folder ``target`` (:class:`RunFolder`'s), without staging.

    For a writer that updates a folder in place under its own rules (``harness sweep`` adds
    run folders to ``SWEEP/runs/``): a second sweep, or a ``harness run --out`` of the same
    folder, fails at once with :class:`OutputLockedError`.
    """
    folder = RunFolder(target, what=what)
    folder.target.parent.mkdir(parents=True, exist_ok=True)
    folder._lock()
    try:
        yield folder.target
    finally:
        folder._unlock()
