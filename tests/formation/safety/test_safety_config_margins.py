"""Obstacle margins follow each obstacle's radius in the experiment configs; explicit D_min values
not above a radius are refused at config load; the discrete form gets the experiment's step."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.config import load_config
from experiments.registry import resolve_target
from experiments.resolve import build_sheet, resolve_config
from formation.errors import ConfigError
from formation.safety import Obstacle, SafetyFilter


def _resolved(overrides=()):
    config = load_config(resolve_target("fig3-obstacles-v1"), list(overrides))
    data = dict(config.data)
    data["_source"] = config.source
    return resolve_config(data, build_sheet(data))


def test_fig3_filter_margins_follow_the_obstacle_radius():
    base = _resolved()
    opts = base["safety"]["options"]
    assert "obstacle_d_min" not in opts and "sheet_d_min" not in opts
    assert opts["sample_time"] == pytest.approx(base["dt_s"])
    big = _resolved(["obstacles.1.radius_m=0.2"])
    assert big["obstacles"][1]["radius_m"] == 0.2
    # the filter's robot–obstacle D_min for each obstacle: r + robot_radius + obstacle_margin
    f = SafetyFilter(**big["safety"]["options"])
    P = np.array([[1.0, 1.4, 1.4, 1.0], [0.0, 0.0, 0.4, 0.4]])
    far = Obstacle((-1.0, 0.0), (0.0, 0.0), 0.16)
    near = (Obstacle((1.2, -0.6), (0.0, 0.0), 0.16), Obstacle((1.2, -0.6), (0.0, 0.0), 0.2))
    h = [f.build(P, np.zeros((2, 4)), np.zeros((2, 4)), [far, ob]).barrier for ob in near]
    # the same centre, radius 0.04 m larger: every robot–obstacle barrier drops by 0.04 m
    rows = f.build(P, np.zeros((2, 4)), np.zeros((2, 4)), [far, near[0]]).rows
    k = rows.of("obstacle")
    sel = k[rows.other[k] == 1]
    np.testing.assert_allclose(h[0][sel] - h[1][sel], 0.04, atol=1e-12)
    assert opts["robot_radius"] + opts["obstacle_margin"] == pytest.approx(0.17)


@pytest.mark.parametrize("name", ["obstacle_d_min", "sheet_d_min"])
def test_explicit_obstacle_d_min_below_a_radius_is_refused_at_load(name):
    with pytest.raises(ConfigError, match=rf"safety.options.{name}: 0.15 m is not above"):
        _resolved([f"safety.options.{name}=0.15"])


def test_obstacle_accel_bound_in_config():
    cfg = _resolved(["obstacles.1.accel_max_mps2=0.05"])
    assert cfg["obstacles"][1]["accel_max_mps2"] == 0.05
    with pytest.raises(ConfigError):
        _resolved(["obstacles.1.accel_max_mps2=-1"])
