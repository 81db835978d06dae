"""One figure style for every panel: sizes, palette, fonts, and the caption line of a run.

- Sizes are for an IEEE single column (3.5 in = 88.9 mm) or a double column (7.16 in); fonts are
  8–9 pt at that size, so they stay readable when the PDF is placed at 100 %. PNGs are saved at
  :data:`DPI`.
- Colours: the Okabe–Ito palette (Okabe & Ito 2008, "Color Universal Design"), distinguishable
  with the common colour-vision deficiencies; sequential data use ``cividis``.
- PDFs embed TrueType fonts (``pdf.fonttype: 42``), as publishers ask.

The style is applied with :func:`rc` (a ``matplotlib.rc_context``) around each figure, never
globally, so importing this module changes nothing.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import matplotlib as mpl

__all__ = [
    "COL1",
    "COL2",
    "DPI",
    "OKABE_ITO",
    "RC",
    "STRETCH_CMAP",
    "caption",
    "colour",
    "rc",
    "run_info",
]

#: IEEE single- and double-column widths [in].
COL1, COL2 = 3.5, 7.16
#: Resolution of the PNG files [dots per inch].
DPI = 200

#: Okabe–Ito colours by name (hex sRGB).
OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky_blue": "#56B4E9",
    "green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "purple": "#CC79A7",
}
#: Cycle for per-robot lines (yellow last: weakest on white).
_CYCLE = ("blue", "orange", "green", "vermillion", "purple", "sky_blue", "black", "yellow")
#: Colour map of the sheet's edge stretch (perceptually uniform, colour-blind safe).
STRETCH_CMAP = "cividis"

#: Matplotlib settings of every figure.
RC: dict[str, Any] = {
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 7,
    "figure.titlesize": 8,
    "axes.prop_cycle": mpl.cycler(color=[OKABE_ITO[c] for c in _CYCLE]),
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "lines.linewidth": 1.0,
    "axes.linewidth": 0.6,
    "legend.frameon": True,
    "legend.framealpha": 0.85,
    "legend.borderaxespad": 0.3,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "savefig.dpi": DPI,
    "figure.dpi": 100,
}


def colour(i: int) -> str:
    """The ``i``-th colour of the per-robot cycle (wraps around)."""
    return OKABE_ITO[_CYCLE[i % len(_CYCLE)]]


@contextmanager
def rc(**extra: Any) -> Iterator[None]:
    """Apply :data:`RC` (updated with ``extra``) for the duration of the ``with`` block."""
    with mpl.rc_context({**RC, **extra}):
        yield


def run_info(log) -> dict[str, Any]:
    """Provenance of a run: ``id``, ``version``, ``seed``, ``noise``, ``physics``, ``overrides``,
    ``modified``.

    Read from ``log.meta["run"]`` (written by the runner); where a key is absent it falls back
    to the config: ``noise``/``physics`` from ``robotarium`` (False for double integrators),
    ``overrides`` ``None`` (unknown), ``modified`` true only when the run's seed differs from the
    config's (the one difference a log without metadata still shows).
    """
    run = dict(log.meta.get("run", {}) or {})
    cfg = log.config
    robo = cfg.get("robotarium", {}) or {}
    m = re.search(r"-v(\d+)$", log.experiment)
    return {
        "id": log.experiment,
        "version": f"v{m.group(1)}" if m else "unversioned",
        "seed": log.seed,
        "noise": bool(run.get("noise", robo.get("noise", False))),
        "physics": bool(run.get("physics", robo.get("physics", False))),
        "overrides": run.get("overrides"),
        "modified": bool(run.get("modified", log.seed != cfg.get("seed", log.seed))),
    }


def caption(log, what: str = "") -> str:
    """The provenance line of a figure title, e.g.
    ``"fig3-obstacles-v1 (v1) · seed 0 · noise off · no overrides — sheet–obstacle distance"``.

    ``modified`` is appended when the run's config differs from the registered one, and
    ``physics on`` when the physics model was enabled.
    """
    info = run_info(log)
    parts = [f"{info['id']} ({info['version']})", f"seed {info['seed']}"]
    parts.append(f"noise {'on' if info['noise'] else 'off'}")
    if info["physics"]:
        parts.append("physics on")
    ov = info["overrides"]
    if ov is None:
        parts.append("overrides n/a")
    elif ov:
        parts.append("overrides: " + ", ".join(str(o) for o in ov))
    else:
        parts.append("no overrides")
    if info["modified"]:
        parts.append("modified")
    text = " · ".join(parts)
    return f"{text}\n{what}" if what else text
