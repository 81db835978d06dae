import math

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from experiments.config import apply_overrides, load_config, parse_override, validate_config
from experiments.registry import EXPERIMENTS
from formation.errors import ConfigError, UnknownOptionError


@pytest.fixture
def fig1_raw():
    return yaml.safe_load(EXPERIMENTS["fig1-rotation-v1"].config.read_text())


def _write(tmp_path, raw, name="exp.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize("eid", list(EXPERIMENTS))
def test_registered_configs_validate(eid):
    cfg = load_config(EXPERIMENTS[eid].config)
    assert cfg.id == eid
    assert cfg["dt_s"] in (0.01, 0.033)
    assert len(cfg["gains"]) == 12


def test_defaults_filled_in(fig1_raw, tmp_path):
    fig1_raw.pop("log", None)
    cfg = load_config(_write(tmp_path, fig1_raw))
    assert cfg["log"] == {"every": 1}
    assert cfg["target"]["linear_map"] == [[1.0, 0.0], [0.0, 1.0]]


def test_unknown_key_names_file_and_suggests(fig1_raw, tmp_path):
    fig1_raw["gains"]["k1theat"] = 2.0
    path = _write(tmp_path, fig1_raw)
    with pytest.raises(
        UnknownOptionError,
        match=r"exp\.yaml: gains\.k1theat: unknown key "
        r"\(did you mean 'k1theta'\?\)",
    ):
        load_config(path)


def test_unknown_top_level_key(fig1_raw, tmp_path):
    fig1_raw["duraton_s"] = 3
    with pytest.raises(
        UnknownOptionError,
        match=r"duraton_s: unknown key \(did you mean "
        r"'duration_s'\?\)",
    ):
        load_config(_write(tmp_path, fig1_raw))


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        (("gains", "k1H"), -0.1, r"gains\.k1H: expected a value > 0.0, got -0.1"),
        (("gains", "alphaH"), 0.0, r"gains\.alphaH: expected a value > 0.0, got 0.0"),
        (("dt_s",), "fast", r"dt_s: expected a number, got 'fast'"),
        (("n_robots",), 6.5, r"n_robots: expected an integer, got 6.5"),
        (("coupled",), "yes", r"coupled: expected true or false, got 'yes'"),
        (
            ("integrator",),
            "semi-implicit",
            r"integrator: expected one of .* \(did you mean "
            r"'semi_implicit'\?\)",
        ),
        (("target", "g_d"), [0.0], r"target\.g_d: expected 2 numbers, got 1"),
        (("target", "g_d"), [0.0, float("nan")], r"target\.g_d\[1\]: expected a finite number"),
        (("sheet", "nx"), 1, r"sheet\.nx: expected a value >= 2, got 1"),
        (("sheet", "options"), [1], r"sheet\.options: expected a mapping"),
    ],
)
def test_bad_values_name_file_and_key(fig1_raw, tmp_path, key, value, message):
    node = fig1_raw
    for k in key[:-1]:
        node = node[k]
    node[key[-1]] = value
    with pytest.raises(ConfigError, match=r"exp\.yaml: " + message):
        load_config(_write(tmp_path, fig1_raw))


def test_missing_required_key(fig1_raw, tmp_path):
    del fig1_raw["duration_s"]
    with pytest.raises(ConfigError, match=r"exp\.yaml: duration_s: missing required key"):
        load_config(_write(tmp_path, fig1_raw))


def test_unknown_kind(fig1_raw, tmp_path):
    fig1_raw["kind"] = "robotarum"
    with pytest.raises(ConfigError, match=r"kind: .*did you mean 'robotarium'"):
        load_config(_write(tmp_path, fig1_raw))


def test_obstacle_waypoints_checked(tmp_path):
    raw = yaml.safe_load(EXPERIMENTS["fig3-obstacles-v1"].config.read_text())
    raw["obstacles"][1]["times_s"] = [0.0, 0.0]
    with pytest.raises(ConfigError, match=r"obstacles\[1\]\.times_s: must increase"):
        load_config(_write(tmp_path, raw))
    raw["obstacles"][1]["times_s"] = [0.0]
    with pytest.raises(ConfigError, match=r"obstacles\[1\]\.points: expected one point per time"):
        load_config(_write(tmp_path, raw))


def test_invalid_yaml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: invalid YAML"):
        load_config(bad)
    with pytest.raises(ConfigError, match=r"nope\.yaml: cannot read config"):
        load_config(tmp_path / "nope.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n")
    with pytest.raises(ConfigError, match="expected a mapping at the top level"):
        load_config(tmp_path / "list.yaml")


def test_set_overrides_use_yaml_scalars():
    assert parse_override("coupled=true") == (["coupled"], True)
    assert parse_override("gains.k1g=0.02") == (["gains", "k1g"], 0.02)
    assert parse_override("target.g_d=[0, 1.5]") == (["target", "g_d"], [0, 1.5])
    assert parse_override("description=hello world") == (["description"], "hello world")
    assert parse_override("script=") == (["script"], None)
    assert parse_override("gains.k1g=1e-3") == (["gains", "k1g"], 1e-3)  # YAML 1.1: a string
    assert parse_override("description=1st run") == (["description"], "1st run")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("coupled", r"expected KEY=VALUE"),
        ("=3", r"expected a dotted key"),
        ("a..b=3", r"expected a dotted key"),
        ("a=[1, 2", r"value is not valid YAML"),
    ],
)
def test_bad_set_syntax(text, message):
    with pytest.raises(ConfigError, match=message):
        parse_override(text)


def test_overrides_applied_before_validation():
    cfg = load_config(
        EXPERIMENTS["fig3-obstacles-v1"].config,
        ["gains.k1g=0.02", "obstacles.1.radius_m=0.1", "coupled=true"],
        seed=9,
    )
    assert cfg["gains"]["k1g"] == 0.02
    assert cfg["obstacles"][1]["radius_m"] == 0.1
    assert cfg["coupled"] is True and cfg["seed"] == 9
    assert cfg.overrides == ["gains.k1g=0.02", "obstacles.1.radius_m=0.1", "coupled=true"]


def test_override_errors():
    path = EXPERIMENTS["fig3-obstacles-v1"].config
    with pytest.raises(
        UnknownOptionError, match=r"^--set gains\.k1gg=1: unknown key \(did you mean"
    ):
        load_config(path, ["gains.k1gg=1"])
    with pytest.raises(ConfigError, match=r"obstacles: index 5 outside \[0, 1\]"):
        load_config(path, ["obstacles.5.radius_m=1"])
    with pytest.raises(ConfigError, match=r"obstacles is a list and needs an index, got 'x'"):
        load_config(path, ["obstacles.x.radius_m=1"])
    with pytest.raises(ConfigError, match=r"dt_s is not a section"):
        load_config(path, ["dt_s.x=1"])


def test_apply_overrides_does_not_mutate_input():
    raw = {"a": {"b": 1}}
    out = apply_overrides(raw, ["a.b=2", "c.d=3"])
    assert raw == {"a": {"b": 1}}
    assert out == {"a": {"b": 2}, "c": {"d": 3}}


@given(st.floats(allow_nan=False, allow_infinity=False, width=64))
def test_float_overrides_round_trip(x):
    _, value = parse_override(f"gains.k1g={x!r}")
    assert value == x or (math.isclose(value, x) and isinstance(value, float))


def test_validate_config_is_json_able():
    import json

    data = validate_config(yaml.safe_load(EXPERIMENTS["fig2-transport-v1"].config.read_text()))
    assert json.loads(json.dumps(data)) == data
