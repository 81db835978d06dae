"""Control gains of the uncoupled double-integrator formation law and the Remark 2 helper.

:class:`Gains` holds the twelve gains of eqs. (9), (10), (14)–(17) under the paper's names. It is
frozen, validated on construction (finite; strictly positive except ``alphaG``, which may be 0 to
drop U_G as method-notes §F.11 and reference [4] allow), and round-trips through ``to_dict`` /
``from_dict``.

:meth:`Gains.overdamping_report` lists the closed-loop modes of Theorem 1 — the two factors of
eq. (53) for the shape (E_γ and E_GH), eq. (54) for e_g, eqs. (55)–(56) for e_s and e_θ, with the
shared damping k2f = k2g + k2s + k2θ — and says which are overdamped (method-notes §F.10).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from formation.errors import ConfigError, UnknownOptionError
from formation.validation import check_scalar, reject_unknown

__all__ = ["Gains", "ModeReport", "OverdampingReport"]

_NAMES = (
    "k1H",
    "k2H",
    "k1G",
    "k2G",
    "alphaH",
    "alphaG",
    "k1s",
    "k2s",
    "k1g",
    "k2g",
    "k1theta",
    "k2theta",
)


@dataclass(frozen=True)
class Gains:
    """Gains of the formation law (eqs. 9–17, 21).

    Attributes
    ----------
    k1H, k2H : float
        Proportional [1/s²] and derivative [1/s] gains of the shape term U_H, eq. (9).
    k1G, k2G : float
        Proportional [1/s²] and derivative [1/s] gains of the affine term U_G, eq. (10).
    alphaH, alphaG : float
        Weights of U_H and U_G in U_γ, eq. (14) [-]; ``alphaG = 0`` drops U_G.
    k1s, k2s : float
        Scale gains of U_s, eq. (15) [1/s², 1/s].
    k1g, k2g : float
        Translation gains of U_g, eq. (16) [1/s², 1/s].
    k1theta, k2theta : float
        Rotation gains of U_θ, eq. (17) [1/s², 1/s].
    """

    k1H: float
    k2H: float
    k1G: float
    k2G: float
    alphaH: float
    alphaG: float
    k1s: float
    k2s: float
    k1g: float
    k2g: float
    k1theta: float
    k2theta: float

    def __post_init__(self) -> None:
        for name in _NAMES:
            value = getattr(self, name)
            low_open = name != "alphaG"
            checked = check_scalar(f"Gains.{name}", value, low=0.0, low_open=low_open)
            object.__setattr__(self, name, checked)

    # ------------------------------------------------------------------ presets
    @classmethod
    def paper_simulation(cls) -> Gains:
        """The gains of the paper's simulations, Fig. 1 (Sect. V-A; method-notes §E.1)."""
        return cls(
            k1H=0.2,
            k2H=0.5,
            k1G=0.2,
            k2G=0.5,
            alphaH=1.0,
            alphaG=10.0,
            k1s=2.0,
            k2s=4.0,
            k1g=0.2,
            k2g=1.0,
            k1theta=2.0,
            k2theta=4.0,
        )

    @classmethod
    def paper_robotarium(cls) -> Gains:
        """The gains of the Robotarium test 1, Fig. 2 (Sect. V-B; method-notes §E.2).

        Test 2 (Fig. 3) uses the same values except ``k1g = 0.01``:
        ``Gains.paper_robotarium().replace(k1g=0.01)``.
        """
        return cls(
            k1H=0.1,
            k2H=0.65,
            k1G=0.1,
            k2G=0.65,
            alphaH=4.0,
            alphaG=2.0,
            k1s=0.1,
            k2s=0.3,
            k1g=0.02,
            k2g=0.3,
            k1theta=0.1,
            k2theta=0.3,
        )

    # ------------------------------------------------------------------ conversions
    def replace(self, **changes: float) -> Gains:
        """Return a copy with ``changes`` applied (unknown names are rejected with a hint)."""
        _reject_unknown_gains("Gains.replace", changes)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        """The gains as a plain ``{name: float}`` dict (JSON-serialisable)."""
        return {name: float(getattr(self, name)) for name in _NAMES}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base: Gains | None = None) -> Gains:
        """Build gains from a mapping; keys missing from ``data`` are taken from ``base``.

        Raises
        ------
        UnknownOptionError
            For a key that is not a gain name (the message suggests the closest one).
        ConfigError
            If ``data`` is not a mapping, or a gain is missing and no ``base`` is given.
        """
        if not isinstance(data, Mapping):
            raise ConfigError(f"Gains.from_dict: data must be a mapping, got {type(data).__name__}")
        _reject_unknown_gains("Gains", data)
        if base is None:
            missing = [name for name in _NAMES if name not in data]
            if missing:
                raise ConfigError(
                    f"Gains.from_dict: missing gain(s) {', '.join(missing)}; give all of "
                    f"{', '.join(_NAMES)} or pass base=Gains.paper_simulation() (or another preset)"
                )
            return cls(**{name: data[name] for name in _NAMES})
        if not isinstance(base, Gains):
            raise ConfigError(f"Gains.from_dict: base must be a Gains, got {type(base).__name__}")
        return base.replace(**dict(data))

    # ------------------------------------------------------------------ Remark 2
    @property
    def k2f(self) -> float:
        """Shared damping of s and θ, k2f = k2g + k2s + k2θ (Theorem 1, before eq. 43) [1/s]."""
        return self.k2g + self.k2s + self.k2theta

    def overdamping_report(self, *, uses_UG: bool = True) -> OverdampingReport:
        """Poles, time constants and overdamping of each mode of Theorem 1 (Remark 2).

        Parameters
        ----------
        uses_UG : bool
            ``False`` when U_G is switched off (``alphaG = 0`` or a straight-line desired shape):
            then E_GH is not a state and the E_γ factor of eq. (53) loses its α_G terms.

        Returns
        -------
        OverdampingReport
            ``modes`` (``gamma_E``, ``gamma_EGH``, ``e_g``, ``e_s``, ``e_theta``) and the paper's
            printed rule per gain group (``paper_rule``), which for H and G is a heuristic only.
        """
        aG = self.alphaG if uses_UG else 0.0
        k2f = self.k2f
        modes = {
            "gamma_E": ModeReport.from_polynomial(
                "gamma_E",
                "eq. (53), first factor (E_gamma)",
                self.alphaH * self.k2H + aG * self.k2G + k2f,
                self.alphaH * self.k1H + aG * self.k1G,
            ),
        }
        if uses_UG and self.alphaG > 0.0:
            modes["gamma_EGH"] = ModeReport.from_polynomial(
                "gamma_EGH",
                "eq. (53), second factor (E_GH)",
                self.alphaH * self.k2H + k2f,
                self.alphaH * self.k1H,
            )
        modes["e_g"] = ModeReport.from_polynomial("e_g", "eq. (54)", self.k2g, self.k1g)
        modes["e_s"] = ModeReport.from_polynomial("e_s", "eq. (55)", k2f, self.k1s)
        modes["e_theta"] = ModeReport.from_polynomial("e_theta", "eq. (56)", k2f, self.k1theta)
        paper_rule = {
            "H": self.k2H >= 2.0 * math.sqrt(self.k1H),
            "G": self.k2G >= 2.0 * math.sqrt(self.k1G),
            "g": self.k2g >= 2.0 * math.sqrt(self.k1g),
            "s": self.k1s <= k2f * k2f / 4.0,
            "theta": self.k1theta <= k2f * k2f / 4.0,
        }
        return OverdampingReport(modes=modes, paper_rule=paper_rule)


def _reject_unknown_gains(where: str, given: Mapping[str, Any]) -> None:
    for key in given:
        if key in _PAPER_TYPOS:
            raise UnknownOptionError(
                f"{where}: unknown option {key!r} (did you mean {_PAPER_TYPOS[key]!r}? the "
                "paper's extracted text prints k1q/k2q for the translation gains k1g/k2g)"
            )
    reject_unknown(where, given, _NAMES)


_PAPER_TYPOS = {"k1q": "k1g", "k2q": "k2g"}


@dataclass(frozen=True)
class ModeReport:
    """One second-order mode λ² + a1 λ + a0 of the closed loop.

    Attributes
    ----------
    name, equation : str
        Mode id and the equation it comes from.
    a1, a0 : float
        Damping [1/s] and stiffness [1/s²] coefficients.
    poles : tuple of complex
        The two roots, slowest (largest real part) first [1/s].
    time_constants : tuple of float
        1/|Re(pole)| for each pole [s].
    damping_ratio : float
        ζ = a1 / (2 √a0) [-].
    overdamped : bool
        True when the poles are real (ζ >= 1, critically damped included): no overshoot.
    """

    name: str
    equation: str
    a1: float
    a0: float
    poles: tuple[complex, complex]
    time_constants: tuple[float, float]
    damping_ratio: float
    overdamped: bool

    @classmethod
    def from_polynomial(cls, name: str, equation: str, a1: float, a0: float) -> ModeReport:
        disc = a1 * a1 - 4.0 * a0
        if disc >= 0.0:
            root = math.sqrt(disc)
            # Stable pairing avoids cancellation in the slow root: λ_slow = a0 / λ_fast.
            fast = -(a1 + root) / 2.0
            slow = a0 / fast
            poles = (complex(slow), complex(fast))
        else:
            im = math.sqrt(-disc) / 2.0
            poles = (complex(-a1 / 2.0, im), complex(-a1 / 2.0, -im))
        taus = tuple(1.0 / abs(p.real) for p in poles)
        return cls(
            name=name,
            equation=equation,
            a1=float(a1),
            a0=float(a0),
            poles=poles,
            time_constants=taus,  # type: ignore[arg-type]
            damping_ratio=a1 / (2.0 * math.sqrt(a0)),
            overdamped=disc >= 0.0,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "equation": self.equation,
            "a1": self.a1,
            "a0": self.a0,
            "poles": [[p.real, p.imag] for p in self.poles],
            "time_constants_s": list(self.time_constants),
            "damping_ratio": self.damping_ratio,
            "overdamped": self.overdamped,
        }


@dataclass(frozen=True)
class OverdampingReport:
    """The Remark 2 check: each mode of Theorem 1 and the paper's printed rule.

    ``overdamped`` is True when every true mode has real poles. ``paper_rule`` holds the printed
    conditions k2j >= 2√k1j (j = H, G, g) and k1s, k1θ <= k2f²/4; for H and G that rule is only a
    heuristic (method-notes §F.10), the ``modes`` are what the dynamics actually do.
    """

    modes: dict[str, ModeReport]
    paper_rule: dict[str, bool]

    @property
    def overdamped(self) -> bool:
        return all(m.overdamped for m in self.modes.values())

    def to_dict(self) -> dict[str, Any]:
        return {
            "overdamped": self.overdamped,
            "modes": {k: m.to_dict() for k, m in self.modes.items()},
            "paper_rule": dict(self.paper_rule),
        }

    def table(self) -> str:
        """A Markdown table of the modes."""
        lines = [
            "| mode | polynomial | poles [1/s] | time constants [s] | ζ | overdamped |",
            "|---|---|---|---|---:|---|",
        ]
        for m in self.modes.values():
            poles = ", ".join(_fmt_pole(p) for p in m.poles)
            taus = ", ".join(f"{t:.3g}" for t in m.time_constants)
            lines.append(
                f"| {m.name} | λ² + {m.a1:.4g} λ + {m.a0:.4g} ({m.equation}) | {poles} | "
                f"{taus} | {m.damping_ratio:.3f} | {'yes' if m.overdamped else 'no'} |"
            )
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.table()


def _fmt_pole(p: complex) -> str:
    if p.imag == 0.0:
        return f"{p.real:.4g}"
    return f"{p.real:.4g}{p.imag:+.4g}j"
