"""Config errors that name their real source: the file, the key, or the ``--set`` argument;
degenerate target shapes; the identity (registered or modified) of a run's config."""

import hashlib
import json

import numpy as np
import pytest
import yaml

from experiments.config import blame_override, load_config, run_identity, shape_degeneracy
from experiments.registry import EXPERIMENTS
from experiments.resolve import desired_shape, resolve_config
from formation.errors import ConfigError, HarnessError, UnknownOptionError

FIG2 = EXPERIMENTS["fig2-transport-v1"].config
FIG1 = EXPERIMENTS["fig1-rotation-v1"].config
# six points, two-dimensional, distinct (2 x 3 grid) [m]
GRID6 = [[-0.2, -0.2], [0.0, -0.2], [0.2, -0.2], [0.2, 0.2], [0.0, 0.2], [-0.2, 0.2]]


def _copy(tmp_path, src, edit=None, name="exp.yaml"):
    raw = yaml.safe_load(src.read_text())
    if edit:
        edit(raw)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(raw))
    return path


# ----------------------------------------------------------------------------- file encoding


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"id: x\n\xff\xfe: 1\n", r"not UTF-8 text \(byte 0xff at offset 6\)"),
        (b"id: caf\xe9\n", r"not UTF-8 text \(byte 0xe9 at offset 7\)"),  # latin-1
        (b"\x7fELF\x02\x01\x01\x00\x00", r"not UTF-8 text \(NUL byte at offset 7"),
        ("id: x\n".encode("utf-16"), r"not UTF-8 text"),
    ],
)
def test_non_utf8_or_binary_config_is_a_config_error_naming_the_file(tmp_path, data, message):
    path = tmp_path / "bad.yaml"
    path.write_bytes(data)
    with pytest.raises(ConfigError, match=r"bad\.yaml: " + message) as info:
        load_config(path)
    assert isinstance(info.value, ValueError)


def test_utf8_text_with_non_ascii_is_fine(tmp_path):
    path = _copy(tmp_path, FIG1, lambda raw: raw.update(description="θ only — ✓"))
    assert load_config(path)["description"] == "θ only — ✓"


def test_a_folder_named_like_a_config_is_a_clear_error(tmp_path):
    (tmp_path / "dir.yaml").mkdir()
    with pytest.raises(ConfigError, match=r"is a folder"):
        from experiments.registry import resolve_target

        resolve_target(str(tmp_path / "dir.yaml"))
    with pytest.raises(ConfigError, match=r"dir\.yaml: cannot read config"):
        load_config(tmp_path / "dir.yaml")


# ----------------------------------------------------------------------------- --set blame


@pytest.mark.parametrize(
    ("overrides", "cls", "message"),
    [
        (["gains.k1g=abc"], ConfigError, r"^--set gains\.k1g=abc: expected a number, got 'abc'$"),
        (["gains.k1g=-1"], ConfigError, r"^--set gains\.k1g=-1: expected a value > 0\.0"),
        (
            ["gains.k1gg=1"],
            UnknownOptionError,
            r"^--set gains\.k1gg=1: unknown key \(did you mean 'k1g'\?\)",
        ),
        (
            ["target.g_d=[a, 1]"],
            ConfigError,
            r"^--set target\.g_d=\[a, 1\]: target\.g_d\[0\]: expected a number, got 'a'$",
        ),
        (["gains={k1g: 1}"], ConfigError, r"^--set gains=\{k1g: 1\}: gains\.k1H: missing"),
        # the later of two overrides of one key is the one applied, and the one blamed
        (["gains.k1g=0.1", "gains.k1g=x"], ConfigError, r"^--set gains\.k1g=x: "),
        (["n_robots=2"], ConfigError, r"^--set n_robots=2: expected a value >= 3"),
    ],
)
def test_set_errors_name_the_set_argument_not_the_file(overrides, cls, message):
    with pytest.raises(cls, match=message) as info:
        load_config(FIG2, overrides)
    assert str(FIG2) not in str(info.value)
    assert "fig2-transport-v1.yaml" not in str(info.value)


def test_a_later_valid_override_fixes_an_earlier_bad_one():
    assert load_config(FIG2, ["gains.k1g=x", "gains.k1g=0.1"])["gains"]["k1g"] == 0.1


def test_file_errors_still_name_the_file_when_other_keys_are_overridden(tmp_path):
    path = _copy(tmp_path, FIG2, lambda raw: raw["gains"].update(k1s="soft"))
    with pytest.raises(ConfigError, match=r"exp\.yaml: gains\.k1s: expected a number") as info:
        load_config(path, ["gains.k1g=0.1", "gains.k2g=0.2"])
    assert "--set" not in str(info.value)


def test_only_whole_dotted_parts_match_an_override():
    from experiments.config import _err

    exc = _err("f.yaml", "gains.k1s", "expected a number")
    assert blame_override(exc, ["gains.k1=1"]) is None  # a string prefix, not a parent
    assert blame_override(exc, ["gains.k1s.x=1"]) is None  # a child does not set the parent
    blamed = blame_override(exc, ["gains=1", "gains.k1g=2"])
    assert str(blamed) == "--set gains=1: gains.k1s: expected a number"
    lst = _err("f.yaml", "obstacles[1].radius_m", "expected a number")
    assert str(blame_override(lst, ["obstacles.1.radius_m=a"])) == (
        "--set obstacles.1.radius_m=a: expected a number"
    )
    assert blame_override(lst, ["obstacles.0.radius_m=a"]) is None


def test_blame_override_without_a_key_is_none():
    assert blame_override(ConfigError("no key"), ["a=1"]) is None


# ----------------------------------------------------------------------------- target shape


def _shape(tmp_path, shape=None, linear_map=None, taper=None):
    def edit(raw):
        t = raw.setdefault("target", {})
        if shape is not None:
            t["shape"] = shape
        if linear_map is not None:
            t["linear_map"] = linear_map
        if taper is not None:
            t["taper"] = taper

    return _copy(tmp_path, FIG2, edit)


@pytest.mark.parametrize(
    ("shape", "message"),
    [
        ([[0.1 * i, 0.0] for i in range(6)], r"the points are collinear"),
        ([[0.1 * i, 0.05 * i] for i in range(6)], r"the points are collinear"),  # oblique
        ([[0.3, 0.1]] * 6, r"all points coincide"),
        ([GRID6[0], *GRID6[:5]], r"points 0 and 1 coincide \(both at \[-0\.2, -0\.2\]\)"),
    ],
)
def test_degenerate_shape_names_file_and_target_shape(tmp_path, shape, message):
    path = _shape(tmp_path, shape=shape, taper=0.3)  # a taper must not take the blame
    with pytest.raises(ConfigError, match=r"exp\.yaml: target\.shape: degenerate target shape: "):
        load_config(path)
    with pytest.raises(ConfigError, match=message) as info:
        load_config(path)
    assert "taper" not in str(info.value)


def test_a_proper_shape_is_accepted(tmp_path):
    assert load_config(_shape(tmp_path, shape=GRID6))["target"]["shape"] == GRID6


@pytest.mark.parametrize("A", [[[1, 1], [1, 1]], [[0, 0], [0, 0]], [[1, 0], [0, 1e-12]]])
def test_singular_linear_map_names_file_and_key(tmp_path, A):
    with pytest.raises(ConfigError, match=r"exp\.yaml: target\.linear_map: singular matrix"):
        load_config(_shape(tmp_path, linear_map=A))


def test_degenerate_shape_from_set_names_the_set_argument():
    text = "target.shape=[[0,0],[1,0],[2,0],[3,0],[4,0],[5,0]]"
    with pytest.raises(ConfigError, match=r"^--set target\.shape=\[\[0,0\].*: degenerate .*coll"):
        load_config(FIG2, [text])
    with pytest.raises(ConfigError, match=r"^--set target\.linear_map=\[\[1,2\],\[2,4\]\]: sing"):
        load_config(FIG2, ["target.linear_map=[[1,2],[2,4]]"])


def test_desired_shape_names_where_and_the_key():
    rest = np.array([[-0.3, 0.0, 0.3, 0.3, 0.0, -0.3], [-0.2, -0.2, -0.2, 0.2, 0.2, 0.2]])
    target = {"shape": None, "linear_map": [[1, 0], [0, 1]], "taper": 0.5}
    assert desired_shape(target, rest, "f.yaml").shape == (2, 6)
    line = np.array([[-0.3, 0.0, 0.3, 0.6], [0.0, 0.0, 0.0, 0.0]])
    with pytest.raises(ConfigError, match=r"^f\.yaml: the sheet's grasp layout .*collinear"):
        desired_shape(target, line, "f.yaml")
    explicit = dict(target, shape=line.T.tolist())
    with pytest.raises(ConfigError, match=r"^f\.yaml: target\.shape: degenerate .*collinear"):
        desired_shape(explicit, rest, "f.yaml")


def test_shape_degeneracy_tolerances_match_the_controller():
    from formation.variables import DesiredShape

    rng = np.random.default_rng(0)
    P = rng.normal(size=(2, 6))
    assert shape_degeneracy(P) is None and not DesiredShape(P).collinear
    Q = np.vstack([P[0], 2.0 * P[0] + 1.0])  # on the line y = 2x + 1
    assert "collinear" in shape_degeneracy(Q)
    assert DesiredShape(Q).collinear  # the controller would switch U_G off


def test_degenerate_shape_is_a_cli_error(tmp_path, capsys):
    from harness.cli import main

    path = _shape(tmp_path, shape=[[0.1 * i, 0.0] for i in range(6)], taper=0.2)
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "exp.yaml: target.shape: degenerate target shape: the points are collinear" in err
    assert "taper" not in err
    assert not (tmp_path / "o" / "metrics.json").exists()


# ----------------------------------------------------------------------------- run identity


def _independent_sha(resolved):
    text = json.dumps(resolved, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def test_registered_config_is_unmodified_and_hashed():
    cfg = load_config(FIG1)
    ident = run_identity(cfg)
    assert ident["modified"] is False
    assert ident["overrides"] == [] and ident["noise"] is False and ident["physics"] is False
    assert ident["config_sha256"] == _independent_sha(resolve_config(cfg.data))
    # the resolved config (as a run log stores it) gives the same identity
    assert run_identity(resolve_config(cfg.data), []) == ident


def test_seed_changes_the_hash_but_not_modified():
    a, b = run_identity(load_config(FIG2, seed=0)), run_identity(load_config(FIG2, seed=3))
    assert a["modified"] is False and b["modified"] is False
    assert a["config_sha256"] != b["config_sha256"]


def test_overrides_and_flags_mark_the_run_modified():
    cfg = load_config(FIG2, ["gains.k1g=0.05", "robotarium.noise=true"], seed=3)
    ident = run_identity(cfg)
    assert ident["modified"] is True and ident["noise"] is True and ident["physics"] is False
    assert ident["overrides"] == ["gains.k1g=0.05", "robotarium.noise=true"]
    assert ident["config_sha256"] == _independent_sha(resolve_config(cfg.data))


def test_an_override_to_the_registered_value_is_not_a_modification():
    k1g = load_config(FIG2)["gains"]["k1g"]
    ident = run_identity(load_config(FIG2, [f"gains.k1g={k1g}"]))
    assert ident["modified"] is False and ident["overrides"] == [f"gains.k1g={k1g}"]


def test_a_yaml_copy_declaring_a_registered_id(tmp_path):
    same = _copy(tmp_path, FIG2, name="same.yaml")
    assert run_identity(load_config(same))["modified"] is False
    changed = _copy(tmp_path, FIG2, lambda raw: raw["gains"].update(k1g=0.5), name="chg.yaml")
    ident = run_identity(load_config(changed))
    assert ident["modified"] is True and ident["overrides"] == []
    assert ident["config_sha256"] != run_identity(load_config(same))["config_sha256"]


def test_an_unregistered_id_is_modified(tmp_path):
    path = _copy(tmp_path, FIG2, lambda raw: raw.update(id="my-transport-v1"))
    assert run_identity(load_config(path))["modified"] is True


def test_errors_are_harness_errors():
    assert issubclass(ConfigError, HarnessError)


def test_a_deformation_without_similarity_part_names_file_and_key(tmp_path):
    from experiments.runner import run_config

    def edit(raw):
        raw["initial"]["scenario"] = "shape"
        raw["initial"]["deformation"] = [[0.0, 0.0], [0.0, 0.0]]

    path = _copy(tmp_path, FIG1, edit)
    with pytest.raises(ConfigError, match=r"exp\.yaml: initial\.deformation: .*no similarity"):
        run_config(load_config(path))
