"""The ``harness`` command line (also ``python -m harness``).

This module is the composition root: it parses arguments and hands each sub-command to the part
that implements it, importing that part only when the command runs (so ``harness --help`` is
fast and no library module has to import ``experiments``).

Sub-command handlers take the parsed :class:`argparse.Namespace` and return an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from formation.errors import HarnessError

# sub-command -> "module:function" implementing it
_HANDLERS = {
    "run-script": "harness.scripts:cmd_run_script",
    "run": "experiments.commands:cmd_run",
    "list": "experiments.commands:cmd_list",
    "reproduce": "experiments.commands:cmd_reproduce",
    "regress": "experiments.commands:cmd_regress",
    "export": "harness.export.commands:cmd_export",
    "analyze": "analysis.testbed:cmd_analyze",
    "bench": "benchmarks.run:cmd_bench",
    "sweep": "experiments.sweep:cmd_sweep",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="harness",
        description="Robotarium-style harness for deformable-object transport with the "
        "uncoupled double-integrator formation controller.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser(
        "run",
        help="run a registered experiment (ID or YAML config) or a Robotarium script (.py)",
    )
    p.add_argument("target", metavar="ID_OR_PATH", help="experiment id, YAML config or .py script")
    p.add_argument(
        "--out", default=None, help="output folder (default: a new runs/<id>/<UTC time>-seed<k>)"
    )
    _add_output_options(p)
    _add_pdf_option(p)
    p.add_argument("--seed", type=int, default=None, help="random seed (overrides the config)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set gains.k1g=0.02 (repeatable)",
    )
    p.add_argument("--show", action="store_true", help="show the live figure")
    p.add_argument(
        "--as-rps",
        action="store_true",
        help="run an unmodified script written for the real `rps` package on the harness",
    )
    p.add_argument("--physics", action="store_true", help="pymunk contacts between robots")
    p.add_argument("--noise", action="store_true", help="seeded pose and actuation noise")
    p.add_argument("--coupled", action="store_true", help="drop U_u (the coupled controller)")
    p.add_argument(
        "--rps-version",
        choices=["0.0.0", "v1-master", "v2"],
        default=None,
        help="with --as-rps: the reference's rule set (default: inferred from the script)",
    )
    p.add_argument(
        "--skip-startup", action="store_true", help="with --as-rps v2: no start-up phase"
    )
    p.add_argument("--max-steps", type=int, default=None, help="end a script after N steps")
    p.epilog = (
        "A .py script gets the arguments the harness does not know, and all after `--`: "
        "harness run s.py --physics -- -n 5"
    )

    sub.add_parser("list", help="list the registered experiments")

    p = sub.add_parser("reproduce", help="run every paper experiment, write figures and report.md")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    _add_output_options(p)
    _add_pdf_option(p)
    p.add_argument("--no-gif", action="store_true", help="skip the animations")
    p.add_argument(
        "--no-coupled", action="store_true", help="skip the coupled-controller comparison runs"
    )
    p.add_argument(
        "--coupled-figures", action="store_true", help="also draw the comparison runs' panels"
    )
    p.add_argument("--jobs", type=int, default=None, help="parallel processes (default: cores)")

    p = sub.add_parser("regress", help="compare every experiment's metrics with analysis/golden")
    p.add_argument("--update", action="store_true", help="regenerate the golden metrics")
    p.add_argument("--only", action="append", default=[], metavar="ID", help="limit to these ids")
    p.add_argument("--jobs", type=int, default=None, help="parallel processes (default: cores)")
    p.add_argument("--quiet", action="store_true", help="no progress output")

    p = sub.add_parser("export", help="write a submit-ready Robotarium folder and zip")
    p.add_argument("target", metavar="ID_OR_PATH", help="experiment id, YAML config or .py script")
    p.add_argument(
        "--target",
        dest="api",
        choices=["v1", "v2"],
        default="v2",
        help="Robotarium API (default v2, what the live testbed runs)",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="then run the export headless (on the harness, or on --rps-path) into OUT.dry-run",
    )
    p.add_argument(
        "--rps-path", default=None, help="dry-run on the rps code in this folder (holds rps/)"
    )
    p.add_argument("--skip-startup", action="store_true", help="dry run: no V2 start-up phase")
    p.add_argument("--quiet", action="store_true", help="no progress bar for the dry run")

    p = sub.add_parser(
        "analyze",
        help="metrics, figures and report of a real Robotarium run of an exported experiment",
    )
    p.add_argument("dir", metavar="DIR", help="what the testbed returned: data files, log.txt")
    p.add_argument("--out", default=None, help="output folder (default: DIR/analysis)")
    p.add_argument(
        "--compare", default=None, metavar="RUN_DIR", help="a harness run to compare with"
    )
    p.add_argument("--no-figures", action="store_true", help="metrics and report only")

    p = sub.add_parser(
        "sweep",
        help="run one experiment over a grid / zip / random set of overrides and seeds",
        epilog="SPEC: an experiment id, a YAML config, or a sweep file (experiments/sweeps/*.yaml "
        "or its name). Example: harness sweep fig3-obstacles-v1 --grid gains.k1g=0.01,0.02 "
        "--seeds 0:10 --noise",
    )
    p.add_argument("spec", metavar="SPEC", help="experiment id, YAML config or sweep file")
    for flag, what in (
        ("--grid", "KEY=V1,V2,...: values of a Cartesian product (repeatable)"),
        ("--zip", "KEY=V1,V2,...: values varied together (repeatable, equal lengths)"),
        ("--random", "KEY=uniform(a,b) | loguniform(a,b) | randint(a,b) | choice(v,...)"),
        ("--set", "KEY=VALUE: a fixed override of every run (repeatable)"),
    ):
        p.add_argument(flag, action="append", default=[], metavar="SPEC", help=what)
    p.add_argument("--count", type=int, default=None, help="number of random draws")
    p.add_argument("--random-seed", type=int, default=None, help="seed of the random draws")
    p.add_argument("--seeds", default=None, help="run seeds: A:B (A <= k < B), 3 or 1,4,7")
    p.add_argument("--noise", action="store_true", help="seeded pose and actuation noise")
    p.add_argument("--physics", action="store_true", help="pymunk contacts between robots")
    p.add_argument("--figures", action="store_true", help="write each run's figures too")
    p.add_argument("--out", default=None, help="output folder (default: sweeps/<name>)")
    p.add_argument("--jobs", type=int, default=None, help="local processes (default: cores)")
    p.add_argument("--scheduler", default=None, help="tcp://HOST:PORT of a Dask scheduler")
    p.add_argument(
        "--dask-local", type=int, default=None, metavar="N", help="start a Dask LocalCluster"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("bench", help="run the performance benchmarks (table with targets + JSON)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument(
        "--out", default=None, help="output folder (default: a new ./bench-results/<UTC time>)"
    )
    _add_output_options(p)
    p.add_argument("--check", action="store_true", help="exit 1 when a target is missed")
    p.add_argument("--only", action="append", default=[], metavar="NAME", help="limit to these")
    return parser


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("deformable-transport-harness")
    except metadata.PackageNotFoundError:  # pragma: no cover - run from a source tree
        return "(not installed)"


def _add_output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--overwrite", action="store_true", help="replace a non-empty --out folder (whole)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_pdf_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--pdf", action="store_true", help="also write every figure as PDF (fonts embedded)"
    )


def _check_show(args: argparse.Namespace) -> None:
    """``--show`` without a display: warn and run headless (no window, no real-time pacing)."""
    if not getattr(args, "show", False):
        return
    from harness.progress import display_available

    ok, reason = display_available()
    if not ok:
        print(
            f"harness {args.command}: warning: --show: {reason}; running headless", file=sys.stderr
        )
        args.show = False


def _handler(name: str):
    module_name, func = _HANDLERS[name].split(":")
    return getattr(importlib.import_module(module_name), func)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # everything after the first `--` belongs to a script run by `harness run SCRIPT.py`
    script_args: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, script_args = argv[:cut], argv[cut + 1 :]
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    command = args.command
    if command == "run" and (args.target.endswith(".py") or args.as_rps):
        command = "run-script"
        script_args = extra + script_args  # `harness run s.py a b` passes a, b to the script
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    args.script_args = script_args
    try:
        _check_show(args)
        return int(_handler(command)(args) or 0)
    except HarnessError as exc:
        print(f"harness {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into a reader that stopped (`harness list | head`)
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print(f"harness {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
