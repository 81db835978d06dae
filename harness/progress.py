"""Terminal output helpers: a progress bar (tqdm) shown on a terminal only, and display checks.

:func:`progress_bar` is what ``harness run`` (steps), ``reproduce`` and ``regress`` (runs) use,
and what any other long command (the export dry run, sweeps) should use: a :class:`tqdm.tqdm`
on stderr with a rate and an ETA, or, when stderr is not a terminal or ``quiet`` is set, a
disabled one (``update()`` and ``write()`` cost nothing and print nothing; check ``bar.disable``
to decide where other messages go).

:func:`display_available` tells whether ``--show`` can open a window.
"""

from __future__ import annotations

import os
import sys
from typing import Any, TextIO

__all__ = ["display_available", "progress_bar", "stream_is_terminal"]


def stream_is_terminal(stream: TextIO | None = None) -> bool:
    """Whether ``stream`` (default ``sys.stderr``) is an interactive terminal."""
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def progress_bar(
    total: int | None,
    desc: str,
    *,
    unit: str = "it",
    quiet: bool = False,
    stream: TextIO | None = None,
    force: bool = False,
) -> Any:
    """A tqdm bar of ``total`` ``unit``\\s on ``stream`` (default stderr), or a disabled one.

    Shown only when ``stream`` is a terminal (or ``force``) and not ``quiet``. Use it as a
    context manager (it closes, and clears its line, at the end) and call ``update(n)``.
    ``total=None``: the count is not known beforehand (a count and a rate, no ETA).
    """
    from tqdm.auto import tqdm

    stream = sys.stderr if stream is None else stream
    show = not quiet and (force or stream_is_terminal(stream))
    return tqdm(
        total=None if total is None else int(total),
        desc=desc,
        unit=unit,
        file=stream,
        disable=not show,
        leave=False,
        dynamic_ncols=True,
        mininterval=0.25,
        smoothing=0.1,
    )


_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


def display_available(
    env: dict[str, str] | None = None, platform: str | None = None, backend: str | None = None
) -> tuple[bool, str]:
    """``(available, reason)``: whether a Matplotlib window can be shown.

    Not available when matplotlib's backend is a non-interactive one (Agg, PDF ...; e.g.
    ``MPLBACKEND=Agg``), or on Linux/BSD when neither ``DISPLAY`` nor ``WAYLAND_DISPLAY`` is set.
    ``env``, ``platform`` and ``backend`` default to the process's (for tests).
    """
    env = dict(os.environ) if env is None else env
    platform = sys.platform if platform is None else platform
    if backend is None:
        backend = env.get("MPLBACKEND") or ""
        if not backend and "matplotlib" in sys.modules:
            import matplotlib

            backend = str(matplotlib.get_backend())
    if backend.lower().removeprefix("module://") in _NON_INTERACTIVE:
        return False, f"matplotlib backend {backend!r} cannot open a window"
    if (
        platform.startswith(("linux", "freebsd", "openbsd"))
        and not env.get("DISPLAY")
        and not env.get("WAYLAND_DISPLAY")
    ):
        return False, "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    return True, ""
