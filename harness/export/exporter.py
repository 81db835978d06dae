"""Turn a resolved experiment config and its script into a submit-ready Robotarium folder + zip.

The export of ``export_experiment(config, target="v1", out_dir=DIR)`` is::

    DIR/main.py                 the script, imports rewritten to rps (and V2 names for "v2"),
                                CONFIG embedded as a Python literal, a __main__ block that runs
                                main(CONFIG, hooks=<CVXOPT solver>)
    DIR/cvxopt_qp.py            the QP adapter on cvxopt.solvers.qp (options passed per call)
    DIR/formation*.py           the formation modules it needs, as flat files
    DIR/MANIFEST.json           files + sha256, every import, target, experiment id, config hash
    DIR/<id>-<target>.zip       the same files, flat, for upload

Refusals (:class:`~formation.errors.ExportError`, nothing written): more than 20 robots, initial
poses outside the arena or colliding, a forbidden or unknown import, Python newer than 3.10, and
(V1, when the reference rps is installed) a call of an rps function with arguments rps does not
accept, such as the harness's extra keywords.
"""

from __future__ import annotations

import ast
import json
import os
import pprint
import re
import tempfile
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from formation.errors import ExportError
from formation.validation import check_choice
from harness.export.bundle import _project_path, bundle_modules
from harness.export.grammar import check_python310
from harness.export.imports import check_imports, import_origin
from harness.export.libraries import SERVER_LIBRARIES_DATE, SERVER_PYTHON
from harness.export.manifest import canonical_config_json, config_sha256, sha256_text
from harness.export.signatures import check_rps_calls, rps_available
from harness.export.startup import startup_warning
from harness.export.testbed import MAX_TESTBED_ROBOTS, check_robot_count, check_testbed
from harness.export.v2names import HELPERS_FILE, load_v2_renames

__all__ = [
    "ADAPTER_FILE",
    "MAIN_FILE",
    "RECORD_FILE",
    "TARGETS",
    "ExportResult",
    "export_experiment",
    "export_script",
    "static_robot_setup",
]

TARGETS = ("v1", "v2")
MAIN_FILE = "main.py"
ADAPTER_FILE = "cvxopt_qp.py"
_ADAPTER_TEMPLATE = Path(__file__).with_name("templates") / "cvxopt_qp.py"
RECORD_FILE = "testbed_record.py"
_RECORD_TEMPLATE = Path(__file__).with_name("templates") / RECORD_FILE
_HELPERS_TEMPLATE = Path(__file__).with_name("templates") / "v1_helpers.py"
_MANIFEST = "MANIFEST.json"
_ZIP_DATE = (2026, 1, 1, 0, 0, 0)  # fixed timestamp: identical inputs give an identical zip


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_experiment` wrote.

    Attributes
    ----------
    out_dir : Path
        The export folder.
    zip_path : Path
        The zip of the files (inside ``out_dir``).
    files : dict
        File name -> text of every generated file (``MANIFEST.json`` included).
    manifest : dict
        The parsed ``MANIFEST.json``.
    """

    out_dir: Path
    zip_path: Path
    files: dict[str, str]
    manifest: dict[str, Any]


def _script_path(script: str | Path) -> Path:
    path = Path(script)
    if path.suffix == ".py":
        if not path.is_file():
            raise ExportError(f"script: file {str(path)!r} does not exist")
        return path
    import importlib.util

    try:
        spec = importlib.util.find_spec(str(script))
    except (ImportError, ValueError) as exc:
        raise ExportError(f"script: cannot locate module {script!r} ({exc})") from None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        raise ExportError(f"script: module {script!r} has no Python source file")
    return Path(spec.origin)


def _strip_main_block(source: str, file: str) -> str:
    """Drop a trailing ``if __name__ == "__main__":`` block (the export writes its own)."""
    tree = ast.parse(source, filename=file)
    lines = source.splitlines(keepends=True)
    for node in reversed(tree.body):
        test = getattr(node, "test", None)
        if (
            isinstance(node, ast.If)
            and isinstance(test, ast.Compare)
            and isinstance(test.left, ast.Name)
            and test.left.id == "__name__"
        ):
            return "".join(lines[: node.lineno - 1] + lines[node.end_lineno :])
    return source


def _has_main(source: str) -> bool:
    tree = ast.parse(source)
    return any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in tree.body)


def _config_literal(config: Mapping[str, Any]) -> str:
    text = pprint.pformat(dict(config), width=96, sort_dicts=True, compact=True)
    if ast.literal_eval(text) != json.loads(canonical_config_json(config)):
        raise ExportError("config: cannot be written as an exact Python literal")
    return text


def _tail(config: Mapping[str, Any], target: str, options: Mapping[str, Any], meta: dict) -> str:
    end_call = "r.debug()" if target == "v2" else "r.call_at_scripts_end()"
    return (
        "\n\n# ----------------------------------------------------------------------------\n"
        f"# Added by `harness export` (target {target}). The experiment's config, resolved\n"
        "# and embedded as a literal (the Robotarium accepts .py/.npy/.mat/image files only),\n"
        "# and the testbed hooks: the CBF QP is solved by CVXOPT with its options passed per\n"
        "# call (cvxopt_qp.py), and every step is recorded (testbed_record.py). main() ends\n"
        f"# with {end_call}; then the run is saved (robotarium_run_*.npy, returned by the\n"
        "# testbed as data files) and summarised in one line of the log.\n"
        "# ----------------------------------------------------------------------------\n"
        "import cvxopt_qp  # noqa: E402\n"
        "import testbed_record  # noqa: E402\n\n"
        f"CONFIG = {_config_literal(config)}\n\n\n"
        "class _TestbedHooks:\n"
        '    """Testbed hooks: the QP solver and the step recorder (the real Robotarium)."""\n\n'
        f"    solver = cvxopt_qp.CvxoptQP({dict(options)!r})\n"
        "    on_step = testbed_record.recorder.on_step\n\n\n"
        'if __name__ == "__main__":\n'
        f"    testbed_record.recorder.meta.update({meta!r})\n"
        '    testbed_record.recorder.meta["config"] = CONFIG\n'
        "    testbed_record.recorder.auto_finish = False\n"
        "    testbed_record.finish(main(CONFIG, hooks=_TestbedHooks()))\n"
    )


def _adapter_defaults() -> dict[str, Any]:
    """``DEFAULT_OPTIONS`` of the adapter template, read without importing it (or cvxopt)."""
    tree = ast.parse(_ADAPTER_TEMPLATE.read_text(encoding="utf-8"))
    for node in tree.body:
        if (
            isinstance(node, ast.Assign)
            and isinstance(node.targets[0], ast.Name)
            and node.targets[0].id == "DEFAULT_OPTIONS"
        ):
            return dict(ast.literal_eval(node.value))
    raise ExportError(f"{_ADAPTER_TEMPLATE}: DEFAULT_OPTIONS not found")  # pragma: no cover


def _prepare_out_dir(out_dir: Path) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise ExportError(f"out: {str(out_dir)!r} exists and is not a folder")
    if not out_dir.exists():
        return
    present = {p.name for p in out_dir.iterdir()}
    if not present:
        return
    manifest = out_dir / _MANIFEST
    if not manifest.is_file():
        raise ExportError(
            f"out: folder {str(out_dir)!r} is not empty and holds no previous export "
            "(MANIFEST.json); choose an empty or new folder"
        )
    try:
        old = json.loads(manifest.read_text(encoding="utf-8"))
        owned = {f["name"] for f in old["files"]} | {_MANIFEST, old.get("zip", "")}
    except (ValueError, KeyError, TypeError):
        raise ExportError(f"out: {str(manifest)!r} is not a MANIFEST.json of an export") from None
    foreign = sorted(present - owned)
    if foreign:
        raise ExportError(
            f"out: folder {str(out_dir)!r} holds files that are not from an export: "
            f"{', '.join(foreign)}"
        )
    manifest.unlink()  # first: a half-cleared folder must not look like a complete export
    for name in present - {_MANIFEST}:
        (out_dir / name).unlink()


def export_experiment(
    config: Mapping[str, Any],
    *,
    target: str,
    out_dir: str | Path,
    script: str | Path | None = None,
    experiment_id: str | None = None,
    qp_options: Mapping[str, Any] | None = None,
    startup_seed: int = 0,
) -> ExportResult:
    """Write a submit-ready Robotarium export of one experiment.

    Parameters
    ----------
    config : mapping
        The resolved experiment config (plain JSON data) passed to the script's ``main``:
        ``n_robots``, ``initial.poses`` (3, N) [m, m, rad], ...
    target : {"v1", "v2"}
        Robotarium API: V1 (``call_at_scripts_end``) or V2 (keyword construction, ``debug()``,
        renamed utilities).
    out_dir : path
        Output folder (created; must be empty or hold a previous export).
    script : path or module name, optional
        The experiment script (default ``config["script"]``); it must define ``main(config,
        hooks=None)``.
    experiment_id : str, optional
        Default ``config["id"]``.
    qp_options : mapping, optional
        CVXOPT options for the adapter (default: the template's ``DEFAULT_OPTIONS``).
    startup_seed : int
        Seed of the start-up simulation behind the V2 start-up warning
        (:func:`harness.export.startup.startup_warning`).

    Returns
    -------
    ExportResult

    Raises
    ------
    ExportError
        For every refusal; the message names the reason (and the file and import).
    """
    target = check_choice("target", target, TARGETS)
    if not isinstance(config, Mapping):
        raise ExportError(f"config must be a mapping, got {type(config).__name__}")
    exp_id = experiment_id or config.get("id")
    if not isinstance(exp_id, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", exp_id):
        raise ExportError(
            f"experiment_id must be a simple name like 'fig3-obstacles-v1', got {exp_id!r}"
        )
    if "n_robots" not in config:
        raise ExportError("config: missing 'n_robots'")
    kind = config.get("kind")
    if kind is not None and kind != "robotarium":
        raise ExportError(
            f"refusing to export {exp_id}: it is a {str(kind).replace('_', '-')} experiment "
            f"(script {config.get('script')!r} integrates point masses directly and builds no "
            "Robotarium), so it has no Robotarium script to run on the testbed; the Robotarium "
            "experiments are the kind 'robotarium' ones (fig2, fig3)"
        )
    poses = (config.get("initial") or {}).get("poses")
    if poses is None:
        raise ExportError(
            "config: missing 'initial.poses' (3, N); pass the resolved config "
            "(experiments.resolve.resolve_config)"
        )
    check_testbed(config["n_robots"], poses)
    config_hash = config_sha256(config)

    script = script if script is not None else config.get("script")
    if not script:
        raise ExportError("script: none given and config has no 'script'")
    script_path = _script_path(script)
    source = script_path.read_text(encoding="utf-8")
    if not _has_main(source):
        raise ExportError(
            f"{script_path}: the script must define main(config, hooks=None) to be exported"
        )
    if not _builds_robotarium(source):
        raise ExportError(
            f"refusing to export {exp_id}: its script {script_path.name} builds no Robotarium "
            "(nothing would run on the testbed)"
        )
    source = _strip_main_block(source, str(script_path))

    options = _adapter_defaults()
    for key in qp_options or {}:
        if key not in options:
            raise ExportError(
                f"qp_options: unknown CVXOPT option {key!r}; expected one of {sorted(options)}"
            )
    options.update(qp_options or {})

    v2 = load_v2_renames() if target == "v2" else None
    notes: list[str] = []
    startup = startup_warning(poses, target=target, seed=startup_seed)
    if startup is not None:
        notes.append(startup)
    main_text, extra, modules = bundle_modules(
        source,
        MAIN_FILE,
        extra={ADAPTER_FILE: _ADAPTER_TEMPLATE.read_text(encoding="utf-8")},
        v2=v2,
        notes=notes,
    )
    meta = {"experiment": exp_id, "target": target, "config_sha256": config_hash}
    main_text = main_text.rstrip("\n") + "\n" + _tail(config, target, options, meta)
    files: dict[str, str] = {MAIN_FILE: main_text, ADAPTER_FILE: extra[ADAPTER_FILE]}
    sources = {
        MAIN_FILE: _project_path(script_path),
        ADAPTER_FILE: "harness/export/templates/cvxopt_qp.py",
    }
    _add_modules(files, sources, modules)
    _add_templates(files, sources)

    return _finish(
        files,
        sources,
        notes,
        exp_id=exp_id,
        target=target,
        out_dir=out_dir,
        n_robots=int(config["n_robots"]),
        config_hash=config_hash,
        qp={"name": "cvxopt", "options": options, "file": ADAPTER_FILE},
    )


def static_robot_setup(source: str, file: str = "<script>") -> tuple[int | None, Any]:
    """``number_of_robots`` and ``initial_conditions`` of a script's ``Robotarium(...)`` call.

    Read statically: an int literal (or a module-level name bound to one) for N, and
    ``np.array(<literal>)`` (or ``numpy.array``) for the initial conditions.  Each is ``None``
    when it is not a literal (or there is no call).

    Raises
    ------
    ExportError
        If the script builds more than one Robotarium.
    """
    tree = ast.parse(source, filename=file)
    ints: dict[str, int] = {}
    for node in tree.body:
        if (
            isinstance(node, ast.Assign)
            and len(node.targets) == 1
            and isinstance(node.targets[0], ast.Name)
            and isinstance(node.value, ast.Constant)
            and type(node.value.value) is int
        ):
            ints[node.targets[0].id] = node.value.value
    calls = [
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.Call)
        and (getattr(n.func, "attr", None) or getattr(n.func, "id", None)) == "Robotarium"
    ]
    if len(calls) > 1:
        raise ExportError(f"{file}: the script builds {len(calls)} Robotarium objects, expected 1")
    if not calls:
        return None, None
    call = calls[0]
    args = dict(
        zip(
            ("number_of_robots", "show_figure", "sim_in_real_time", "initial_conditions"), call.args
        )
    )
    args.update({kw.arg: kw.value for kw in call.keywords if kw.arg})
    n = None
    node = args.get("number_of_robots")
    if isinstance(node, ast.Constant) and type(node.value) is int:
        n = node.value
    elif isinstance(node, ast.Name) and node.id in ints:
        n = ints[node.id]
    poses = None
    node = args.get("initial_conditions")
    if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "array" and node.args:
        try:
            poses = ast.literal_eval(node.args[0])
        except ValueError:
            poses = None
    return n, poses


def export_script(
    script: str | Path,
    *,
    target: str,
    out_dir: str | Path,
    experiment_id: str | None = None,
    startup_seed: int = 0,
) -> ExportResult:
    """Export a plain Robotarium script (written for the harness) as it is.

    The script keeps its own ``__main__`` code; its imports are rewritten and the project modules
    it uses are bundled exactly as for :func:`export_experiment`, and every check applies.
    ``number_of_robots`` and ``initial_conditions`` are checked against the testbed when they are
    literals in the ``Robotarium(...)`` call (:func:`static_robot_setup`); otherwise the manifest
    says they were not checked.  A script that uses ``formation.safety`` must choose a solver the
    server has (``SafetyFilter(solver="cvxopt")``), since piqp is not there.
    """
    target = check_choice("target", target, TARGETS)
    path = Path(script)
    if path.suffix != ".py" or not path.is_file():
        raise ExportError(f"script: {str(script)!r} is not an existing .py file")
    exp_id = experiment_id or re.sub(r"[^A-Za-z0-9._-]", "-", path.stem)
    source = path.read_text(encoding="utf-8")
    n, poses = static_robot_setup(source, str(path))
    notes: list[str] = []
    if (n is None or poses is None) and _builds_robotarium(source):
        probed = probe_robot_setup(path)
        if probed is not None:
            n, poses = probed
            notes.append(
                f"{MAIN_FILE}: number_of_robots and initial_conditions checked as the script "
                "computes them with its default arguments (run up to its Robotarium(...) call)"
            )
    if n is not None and poses is not None:
        check_testbed(n, poses)
        startup = startup_warning(poses, target=target, seed=startup_seed)
        if startup is not None:
            notes.append(startup)
    elif n is not None:
        check_robot_count(n)
        notes.append(f"{MAIN_FILE}: initial_conditions are not a literal: not checked")
    else:
        notes.append(
            f"{MAIN_FILE}: number_of_robots / initial_conditions are not literals: not checked"
        )
    v2 = load_v2_renames() if target == "v2" else None
    main_text, _, modules = bundle_modules(source, MAIN_FILE, v2=v2, notes=notes)
    main_text = _with_recorder(main_text, {"experiment": exp_id, "target": target})
    files = {MAIN_FILE: main_text}
    sources = {MAIN_FILE: _project_path(path)}
    _add_modules(files, sources, modules)
    _add_templates(files, sources)
    return _finish(
        files,
        sources,
        notes,
        exp_id=exp_id,
        target=target,
        out_dir=out_dir,
        n_robots=n,
        config_hash=None,
        qp=None,
    )


class _Probed(Exception):
    """Raised by the probing Robotarium constructor to stop the script there."""


def probe_robot_setup(script: str | Path) -> tuple[int, list] | None:
    """``(number_of_robots, initial_conditions)`` of a harness script, by running it up to its
    ``Robotarium(...)`` call (default arguments, headless, numpy's global state restored).

    Returns ``None`` when the script fails before that call or passes no initial conditions.
    """
    import contextlib
    import io

    import numpy as np

    import harness.robotarium
    from harness.scripts import run_script

    cls = harness.robotarium.Robotarium
    init = cls.__init__
    seen: dict[str, Any] = {}

    def probing_init(
        self,
        number_of_robots=-1,
        show_figure=True,
        sim_in_real_time=True,
        initial_conditions=None,
        **options,
    ):
        seen["n"] = number_of_robots
        seen["poses"] = initial_conditions
        raise _Probed

    cls.__init__ = probing_init
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            run_script(script, [])
    except _Probed:
        pass
    except (Exception, SystemExit):
        return None
    finally:
        cls.__init__ = init
    poses = seen.get("poses")
    if "n" not in seen or not isinstance(poses, np.ndarray) or poses.size == 0:
        return None
    return seen["n"], poses.tolist()


def _builds_robotarium(source: str) -> bool:
    """Whether ``source`` calls a ``Robotarium(...)`` or ``x.Robotarium(...)``."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call):
            name = getattr(node.func, "attr", None) or getattr(node.func, "id", None)
            if name == "Robotarium":
                return True
    return False


def _with_recorder(text: str, meta: Mapping[str, Any]) -> str:
    """Import ``testbed_record`` (and set its meta) before the script's first statement.

    The recorder must be imported before the script builds its Robotarium; it then saves the run
    and prints the summary right after the script's ``debug()`` / ``call_at_scripts_end()``.
    The import goes on the line of the docstring or of the last ``from __future__`` import,
    after a ``;``, so every line of the script keeps its number (refusals and tracebacks name
    the lines of the original); a script with neither gets a new first line.
    """
    tree = ast.parse(text)
    body = tree.body
    k = 0
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        k = 1
    while k < len(body) and isinstance(body[k], ast.ImportFrom) and body[k].module == "__future__":
        k += 1
    stmt = f"import testbed_record; testbed_record.recorder.meta.update({dict(meta)!r})"
    lines = text.splitlines(keepends=True)
    if k == 0:
        return f"{stmt}  # added by `harness export`: saves the run\n" + text
    end = body[k - 1]
    line = lines[end.end_lineno - 1]
    col = end.end_col_offset  # ast offsets count UTF-8 bytes
    raw = line.encode("utf-8")
    head, tail = raw[:col].decode("utf-8"), raw[col:].decode("utf-8")
    lines[end.end_lineno - 1] = f"{head}; {stmt}{tail}"
    return "".join(lines)


def _add_templates(files: dict, sources: dict) -> None:
    """Add the recorder, and the V1 helpers when a file imports them (V2 target)."""
    files[RECORD_FILE] = _RECORD_TEMPLATE.read_text(encoding="utf-8")
    sources[RECORD_FILE] = f"harness/export/templates/{RECORD_FILE}"
    helpers = f"{HELPERS_FILE}.py"
    stmt = f"from {HELPERS_FILE} import "  # what the rewriter writes; parsed only if present
    uses = any(
        isinstance(node, ast.ImportFrom) and node.module == HELPERS_FILE
        for text in files.values()
        if stmt in text
        for node in ast.walk(ast.parse(text))
    )
    if uses:
        files[helpers] = _HELPERS_TEMPLATE.read_text(encoding="utf-8")
        sources[helpers] = f"harness/export/templates/{helpers}"


def _add_modules(files: dict, sources: dict, modules) -> None:
    """Add the bundled modules to ``files``/``sources``, refusing two files of one name."""
    for f in modules:
        if f.name in files:
            raise ExportError(f"cannot export: two files would be named {f.name}")
        files[f.name] = f.text
        sources[f.name] = f.source or ""


def _finish(
    files: dict[str, str],
    sources: dict[str, str],
    notes: list[str],
    *,
    exp_id: str,
    target: str,
    out_dir: str | Path,
    n_robots: int | None,
    config_hash: str | None,
    qp: dict | None,
) -> ExportResult:
    """Check the generated files, then write them, ``MANIFEST.json`` and the zip."""
    local = [name[:-3] for name in files]
    records = check_imports(files, local)
    check_python310(files)
    rps_calls = None
    if target == "v1" and rps_available():
        rps_calls = check_rps_calls(files)
    else:
        why = "V2 rps is not installed" if target == "v2" else "rps is not installed"
        notes = [*notes, f"calls of rps functions not checked against their signatures ({why})"]

    zip_name = f"{exp_id}-{target}.zip"
    manifest = {
        "format": 1,
        "experiment": exp_id,
        "target": target,
        "main": MAIN_FILE,
        "zip": zip_name,
        "config_sha256": config_hash,
        "config_hash_of": (
            "UTF-8 canonical JSON of the embedded CONFIG (sorted keys, no spaces)"
            if config_hash
            else None
        ),
        "n_robots": n_robots,
        "max_testbed_robots": MAX_TESTBED_ROBOTS,
        "python": f"{SERVER_PYTHON[0]}.{SERVER_PYTHON[1]}",
        "server_libraries": {
            "file": "harness/export/data/robotarium-server-libraries.txt",
            "date": SERVER_LIBRARIES_DATE,
        },
        "qp_solver": qp,
        "rps_calls_checked": rps_calls,
        "files": [
            {
                "name": name,
                "sha256": sha256_text(text),
                "bytes": len(text.encode("utf-8")),
                "from": sources[name],
            }
            for name, text in sorted(files.items())
        ],
        "imports": [
            {**rec.to_dict(), "origin": import_origin(rec.top_level, local)} for rec in records
        ],
        "notes": notes,
    }
    manifest_text = json.dumps(manifest, indent=2, sort_keys=False) + "\n"

    out = Path(out_dir)
    _prepare_out_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    all_files = {**files, _MANIFEST: manifest_text}
    # Every file goes through a temporary and os.replace; MANIFEST.json comes last, after the
    # zip, so an interrupted export never leaves a folder that looks complete (the manifest
    # names the zip and the files) beside a truncated zip or script.
    for name, text in files.items():
        _write_atomic(out / name, lambda fh, text=text: fh.write(text.encode("utf-8")))
    zip_path = out / zip_name

    def write_zip(fh) -> None:
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name in sorted(all_files):
                info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, all_files[name])

    _write_atomic(zip_path, write_zip)
    _write_atomic(out / _MANIFEST, lambda fh: fh.write(manifest_text.encode("utf-8")))
    return ExportResult(out_dir=out, zip_path=zip_path, files=all_files, manifest=manifest)


def _umask() -> int:
    """The process's umask (read by setting it and putting it back at once)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _write_atomic(path: Path, write) -> None:
    """``write(fh)`` into a hidden temporary beside ``path``, fsync, then ``os.replace`` it.

    The file gets the usual mode under the user's umask (``0o666 & ~umask``, 0644 with umask
    022), as ``open(path, "w")`` would give; :func:`tempfile.mkstemp` alone makes it 0600.
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), 0o666 & ~_umask())
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
