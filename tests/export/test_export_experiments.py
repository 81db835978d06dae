"""Exports of the registered Robotarium experiments: files, manifest, V2 names, refusals, speed."""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from experiments.registry import CONFIG_DIR
from formation.errors import ExportError
from harness.cli import main as cli_main
from harness.export import check_imports, export_experiment, server_libraries, stdlib_modules
from harness.export.commands import resolved_config
from harness.utilities import v2_names

# fig3's config is written by the experiments part; skip it only while it is not in the tree
IDS = [
    "fig2-transport-v1",
    pytest.param(
        "fig3-obstacles-v1",
        marks=pytest.mark.skipif(
            not (CONFIG_DIR / "fig3-obstacles-v1.yaml").is_file(),
            reason="experiments/configs/fig3-obstacles-v1.yaml is not in the tree yet",
        ),
    ),
]


@pytest.fixture(scope="module", params=IDS)
def exported(request, tmp_path_factory):
    config = resolved_config(request.param)
    out = {}
    for target in ("v1", "v2"):
        d = tmp_path_factory.mktemp(f"{request.param}-{target}")
        out[target] = export_experiment(config, target=target, out_dir=d)
    return request.param, config, out


@pytest.mark.slow
def _py310():
    spec = importlib.util.spec_from_file_location(
        "py310_syntax", Path(__file__).with_name("py310_syntax.py")
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_file_is_valid_python_310(exported):
    """Every generated .py file compiles under Python 3.10: in a real 3.10 interpreter when
    one is installed, else by the independent scan of tests/export/py310_syntax.py (which
    tests/export/test_export_grammar.py shows refuses each newer construct)."""
    _, _, out = exported
    py = _py310()
    exe = py.find_python310()
    for target in ("v1", "v2"):
        files = {n: t for n, t in out[target].files.items() if n.endswith(".py")}
        assert len(files) >= 2, sorted(out[target].files)
        assert py.scan(files) == [], target
        if exe is not None:
            assert py.compile_with_python310(files, exe) == [], target


@pytest.mark.slow
def test_imports_are_only_server_stdlib_rps_or_local(exported):
    _, _, out = exported
    for target in ("v1", "v2"):
        files = {n: t for n, t in out[target].files.items() if n.endswith(".py")}
        local = {n[:-3] for n in files}
        allowed = stdlib_modules() | server_libraries().modules | {"rps"} | local
        for rec in check_imports(files):
            if not rec.optional:
                assert rec.top_level in allowed, rec
            if not rec.optional:
                assert rec.top_level not in ("harness", "experiments", "analysis", "piqp", "pymunk")
        # the only imports the server lacks are the safety filter's QP back ends, each lazy and
        # guarded by `except ImportError` (never reached: the export plugs in the cvxopt solver),
        # and its compiled kernels' numba (kernels="auto" falls back to numpy without it)
        absent = [r for r in check_imports(files) if r.top_level not in allowed]
        assert all(r.optional for r in absent), [r for r in absent if not r.optional]
        optional = {"piqp", "qpsolvers", "proxsuite", "daqp", "numba"}
        assert {r.top_level for r in absent} <= optional


def test_manifest_and_zip(exported):
    exp_id, config, out = exported
    res = out["v1"]
    m = json.loads((res.out_dir / "MANIFEST.json").read_text())
    assert m["experiment"] == exp_id and m["target"] == "v1" and m["main"] == "main.py"
    canon = json.dumps(config, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    assert m["config_sha256"] == hashlib.sha256(canon.encode()).hexdigest()
    names = sorted(p.name for p in res.out_dir.iterdir() if p.suffix == ".py")
    assert [f["name"] for f in m["files"]] == names
    for f in m["files"]:
        data = (res.out_dir / f["name"]).read_bytes()
        assert f["sha256"] == hashlib.sha256(data).hexdigest() and f["bytes"] == len(data)
    main_imports = {i["module"] for i in m["imports"] if i["file"] == "main.py"}
    assert {"numpy", "rps.robotarium", "rps.utilities.transformations", "cvxopt_qp"} <= main_imports
    assert {i["file"] for i in m["imports"]} == set(names)
    with zipfile.ZipFile(res.zip_path) as zf:
        assert sorted(zf.namelist()) == sorted([*names, "MANIFEST.json"])
        assert zf.read("main.py") == (res.out_dir / "main.py").read_bytes()


def test_embedded_config_is_the_config(exported):
    _, config, out = exported
    tree = ast.parse(out["v1"].files["main.py"])
    (value,) = [
        n.value
        for n in tree.body
        if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "CONFIG"
    ]
    assert ast.literal_eval(value) == config


def test_v1_main_uses_rps_and_ends_with_call_at_scripts_end(exported):
    _, _, out = exported
    text = out["v1"].files["main.py"]
    assert "import rps.robotarium as robotarium" in text
    assert "r.call_at_scripts_end()" in text and "harness" not in _code_names(text)


def _code_names(text):
    names = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Name):
            names.add(node.id)
        elif isinstance(node, ast.Attribute):
            names.add(node.attr)
        elif isinstance(node, ast.alias):
            names.update(node.name.split("."))
    return names


def test_v2_export_uses_only_v2_names(exported):
    _, _, out = exported
    table = v2_names()
    v2_sets = {}
    v1_only = set()
    for mod, entry in table["utilities"].items():
        v2_sets[f"rps.utilities.{mod}"] = (
            {v for v in entry["renamed"].values() if v}
            | set(entry["unchanged"])
            | set(entry["v2_only"])
        )
        v1_only |= {k for k, v in entry["renamed"].items() if k != v}
    rob = table["robotarium"]
    v1_attrs = {k for k, v in rob["renamed"].items() if k != v}
    for name, text in out["v2"].files.items():
        if not name.endswith(".py"):
            continue
        tree = ast.parse(text)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "") in v2_sets:
                for a in node.names:
                    assert a.name in v2_sets[node.module], (name, a.name)
        if name == "main.py":
            used = _code_names(text)
            assert not (used & v1_only), used & v1_only
            # the script's Robotarium is `r`: no V1-only attribute or method on it
            on_r = {
                n.attr
                for n in ast.walk(tree)
                if isinstance(n, ast.Attribute) and getattr(n.value, "id", "") == "r"
            }
            assert not (on_r & v1_attrs), on_r & v1_attrs
            assert "debug" in on_r
    main = out["v2"].files["main.py"]
    assert "angular_velocity_limit=" not in main.split("CONFIG = ")[0]
    assert any("angular_velocity_limit" in n for n in out["v2"].manifest["notes"])


@pytest.mark.slow
@pytest.mark.skipif(
    not (CONFIG_DIR / "fig3-obstacles-v1.yaml").is_file(),
    reason="experiments/configs/fig3-obstacles-v1.yaml is not in the tree yet",
)
def test_cli_reports_a_refusal_with_exit_code_2(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    rc = cli_main(["export", "fig2-transport-v1", "--target", "v1", "--out", str(tmp_path)])
    assert rc == 2
    assert "harness export: error: out: folder" in capsys.readouterr().err


def test_twenty_one_robots_are_refused(tmp_path):
    config = resolved_config("fig2-transport-v1")
    config["n_robots"] = 21
    x = np.linspace(-1.4, 1.4, 7)
    xs, ys = np.meshgrid(x, [-0.6, 0.0, 0.6])
    config["initial"]["poses"] = np.vstack([xs.ravel(), ys.ravel(), np.zeros(21)]).tolist()
    with pytest.raises(
        ExportError,
        match=r"^refusing to export: N = 21 robots, the Robotarium testbed runs 1 to 20$",
    ):
        export_experiment(config, target="v1", out_dir=tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_forbidden_import_is_refused(tmp_path):
    script = tmp_path / "needs_piqp.py"
    script.write_text(
        "import numpy as np\nimport piqp\nimport harness.robotarium as robotarium\n\n"
        "def main(config, hooks=None):\n"
        "    r = robotarium.Robotarium(number_of_robots=config['n_robots'])\n"
        "    r.call_at_scripts_end()\n"
    )
    config = resolved_config("fig2-transport-v1")
    with pytest.raises(
        ExportError,
        match=r"main\.py:2: import of 'piqp' is not available on the Robotarium server",
    ):
        export_experiment(config, target="v1", out_dir=tmp_path / "o", script=script)
    assert not (tmp_path / "o").exists()


def test_start_collision_is_refused(tmp_path):
    config = resolved_config("fig2-transport-v1")
    poses = np.array(config["initial"]["poses"])
    poses[:, 1] = poses[:, 0] + [0.05, 0.0, 0.0]
    config["initial"]["poses"] = poses.tolist()
    with pytest.raises(ExportError, match=r"robots 0 and 1 \(0\.050 m\) start closer than"):
        export_experiment(config, target="v1", out_dir=tmp_path / "o")


@pytest.mark.slow
def test_out_dir_with_foreign_files_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ExportError, match=r"is not empty and holds no previous export"):
        export_experiment(resolved_config("fig2-transport-v1"), target="v1", out_dir=tmp_path)
    assert (tmp_path / "notes.txt").read_text() == "mine"


@pytest.mark.slow
def test_re_export_into_the_same_folder_replaces_it(tmp_path):
    config = resolved_config("fig2-transport-v1")
    a = export_experiment(config, target="v1", out_dir=tmp_path)
    b = export_experiment(config, target="v2", out_dir=tmp_path)
    assert not a.zip_path.exists() and b.zip_path.exists()
    assert json.loads((tmp_path / "MANIFEST.json").read_text())["target"] == "v2"


@pytest.mark.slow
def test_v2_export_runs_on_the_harness_standing_in_for_v2_rps(tmp_path):
    # `harness run --as-rps` resolves rps.* to the harness, which accepts the V2 names and debug()
    import os
    import subprocess
    import sys
    from pathlib import Path

    config = resolved_config("fig3-obstacles-v1", ["duration_s=3.3"])
    res = export_experiment(config, target="v2", out_dir=tmp_path / "v2")
    root = str(Path(__file__).resolve().parents[2])
    run_dir = tmp_path / "returned"  # the script saves its data files in its working directory
    run_dir.mkdir()
    proc = subprocess.run(
        [sys.executable, "-m", "harness", "run", "--as-rps", str(res.out_dir / "main.py")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=run_dir,
        env={**os.environ, "PYTHONPATH": root, "MPLBACKEND": "Agg"},
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "No errors detected, your script will run on the Robotarium." in proc.stdout
    assert "robotarium run summary: " in proc.stdout
    assert sorted(p.name for p in run_dir.iterdir()) == [
        "robotarium_run_meta.npy",
        "robotarium_run_robots.npy",
        "robotarium_run_signals.npy",
    ]


@pytest.mark.slow
def test_export_is_deterministic(tmp_path):
    config = resolved_config("fig2-transport-v1")
    a = export_experiment(config, target="v1", out_dir=tmp_path / "a")
    b = export_experiment(config, target="v1", out_dir=tmp_path / "b")
    assert a.zip_path.read_bytes() == b.zip_path.read_bytes()


@pytest.mark.slow
def test_qp_options_are_embedded_and_validated(tmp_path):
    from harness.export.templates.cvxopt_qp import DEFAULT_OPTIONS

    config = resolved_config("fig3-obstacles-v1")
    res = export_experiment(
        config, target="v1", out_dir=tmp_path / "a", qp_options={"maxiters": 50}
    )
    assert res.manifest["qp_solver"]["options"] == {**DEFAULT_OPTIONS, "maxiters": 50}
    assert "'maxiters': 50" in res.files["main.py"]
    with pytest.raises(ExportError, match=r"qp_options: unknown CVXOPT option 'max_iter'"):
        export_experiment(config, target="v1", out_dir=tmp_path / "b", qp_options={"max_iter": 5})
