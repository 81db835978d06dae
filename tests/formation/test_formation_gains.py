"""Gains: presets (typed in from the paper, Sect. V), validation, conversions, Remark 2 report."""

from __future__ import annotations

import json
import math

import pytest

from formation import Gains
from formation.errors import ConfigError, NonFiniteError, RangeError, UnknownOptionError

SIM = dict(
    k1H=0.2,
    k2H=0.5,
    k1G=0.2,
    k2G=0.5,
    alphaH=1,
    alphaG=10,
    k1s=2,
    k2s=4,
    k1g=0.2,
    k2g=1,
    k1theta=2,
    k2theta=4,
)
ROBOTARIUM = dict(
    k1H=0.1,
    k2H=0.65,
    k1G=0.1,
    k2G=0.65,
    alphaH=4,
    alphaG=2,
    k1s=0.1,
    k2s=0.3,
    k1g=0.02,
    k2g=0.3,
    k1theta=0.1,
    k2theta=0.3,
)


def test_presets_match_the_paper_values():
    assert Gains.paper_simulation().to_dict() == pytest.approx(SIM)
    assert Gains.paper_robotarium().to_dict() == pytest.approx(ROBOTARIUM)


def test_k2f_is_the_sum_of_the_velocity_gains():
    assert Gains.paper_simulation().k2f == pytest.approx(1 + 4 + 4)
    assert Gains.paper_robotarium().k2f == pytest.approx(0.3 + 0.3 + 0.3)


def test_round_trip_through_json():
    g = Gains.paper_robotarium().replace(k1g=0.01)
    back = Gains.from_dict(json.loads(json.dumps(g.to_dict())))
    assert back == g
    assert back.k1g == 0.01


def test_from_dict_with_base_fills_missing_keys():
    g = Gains.from_dict({"k1g": 0.01}, base=Gains.paper_robotarium())
    assert g.k1g == 0.01
    assert g.k2H == 0.65


def test_frozen():
    g = Gains.paper_simulation()
    with pytest.raises(AttributeError):
        g.k1H = 3.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("name", "value", "exc", "match"),
    [
        ("k1H", -0.1, RangeError, r"Gains\.k1H must be > 0.0, got -0\.1"),
        ("k2theta", 0.0, RangeError, r"Gains\.k2theta must be > 0.0, got 0\.0"),
        ("alphaG", -1.0, RangeError, r"Gains\.alphaG must be >= 0.0, got -1\.0"),
        ("k1s", float("nan"), NonFiniteError, r"Gains\.k1s must be finite, got nan"),
        ("k2g", float("inf"), NonFiniteError, r"Gains\.k2g must be finite"),
        ("k1g", "0.2", RangeError, r"Gains\.k1g must be a real number, got '0\.2'"),
        ("k1G", True, RangeError, r"Gains\.k1G must be a real number, got True"),
    ],
)
def test_bad_gains_are_named(name, value, exc, match):
    with pytest.raises(exc, match=match):
        Gains.paper_simulation().replace(**{name: value})


def test_alphaG_zero_is_allowed():
    assert Gains.paper_simulation().replace(alphaG=0).alphaG == 0.0


def test_unknown_keys_get_a_hint():
    with pytest.raises(UnknownOptionError, match=r"'k1q'.*did you mean 'k1g'"):
        Gains.from_dict({**SIM, "k1q": 0.02})
    with pytest.raises(UnknownOptionError, match=r"'k1theta_'.*did you mean 'k1theta'"):
        Gains.paper_simulation().replace(k1theta_=1.0)


def test_missing_keys_are_listed():
    data = dict(SIM)
    del data["k2g"]
    del data["alphaH"]
    with pytest.raises(ConfigError, match=r"missing gain\(s\) alphaH, k2g"):
        Gains.from_dict(data)
    with pytest.raises(ConfigError, match="must be a mapping"):
        Gains.from_dict([1, 2])  # type: ignore[arg-type]


def _roots(a1, a0):
    """Roots of λ² + a1 λ + a0 by the textbook formula (independent of the code)."""
    d = math.sqrt(a1 * a1 - 4 * a0)
    return sorted([(-a1 + d) / 2, (-a1 - d) / 2], reverse=True)


def test_overdamping_report_simulation_poles_match_method_notes():
    # method-notes, "Poles implied by the published gains": simulation, k2f = 9.
    rep = Gains.paper_simulation().overdamping_report()
    expected = {
        "gamma_E": (-0.153, -14.35),
        "gamma_EGH": (-0.0211, -9.48),
        "e_g": (-0.276, -0.724),
        "e_s": (-0.228, -8.77),
        "e_theta": (-0.228, -8.77),
    }
    assert set(rep.modes) == set(expected)
    for name, poles in expected.items():
        got = [p.real for p in rep.modes[name].poles]
        assert got == pytest.approx(poles, rel=3e-3), name
        assert all(p.imag == 0 for p in rep.modes[name].poles)
    assert rep.modes["gamma_EGH"].time_constants[0] == pytest.approx(47.4, rel=1e-2)
    assert rep.overdamped
    # the printed per-term rule fails for H and G with these gains (0.5 < 2√0.2) — §F.10
    assert rep.paper_rule == {"H": False, "G": False, "g": True, "s": True, "theta": True}


def test_overdamping_report_robotarium_poles():
    rep = Gains.paper_robotarium().overdamping_report()
    assert [p.real for p in rep.modes["gamma_E"].poles] == pytest.approx(_roots(4.8, 0.6))
    assert [p.real for p in rep.modes["gamma_EGH"].poles] == pytest.approx(_roots(3.5, 0.4))
    assert [p.real for p in rep.modes["e_g"].poles] == pytest.approx([-0.1, -0.2])
    assert [p.real for p in rep.modes["e_s"].poles] == pytest.approx([-0.1298, -0.7702], rel=1e-3)
    test2 = Gains.paper_robotarium().replace(k1g=0.01).overdamping_report()
    assert [p.real for p in test2.modes["e_g"].poles] == pytest.approx([-0.0382, -0.262], rel=3e-3)
    assert rep.overdamped and test2.overdamped
    assert all(rep.paper_rule.values())


def test_underdamped_mode_is_reported():
    rep = Gains.paper_simulation().replace(k1g=1.0, k2g=0.5).overdamping_report()
    mode = rep.modes["e_g"]
    assert not mode.overdamped
    assert not rep.overdamped
    assert mode.damping_ratio == pytest.approx(0.25)
    assert mode.poles[0] == pytest.approx(complex(-0.25, math.sqrt(0.9375)))
    assert mode.time_constants == pytest.approx((4.0, 4.0))
    assert rep.paper_rule["g"] is False
    assert "| e_g |" in rep.table() and "| no |" in rep.table()


def test_report_without_UG_drops_the_EGH_mode():
    rep = Gains.paper_simulation().overdamping_report(uses_UG=False)
    assert "gamma_EGH" not in rep.modes
    # λ² + (α_H k2H + k2f) λ + α_H k1H
    got = [p.real for p in rep.modes["gamma_E"].poles]
    assert got == pytest.approx(_roots(0.5 + 9, 0.2))
    d = rep.to_dict()
    assert d["modes"]["e_s"]["overdamped"] is True
    json.dumps(d)
