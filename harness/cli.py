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
    "bench": "benchmarks.run:cmd_bench",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="harness",
        description="Robotarium-style harness for deformable-object transport with the "
        "uncoupled double-integrator formation controller.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser(
        "run",
        help="run a registered experiment (ID or YAML config) or a Robotarium script (.py)",
    )
    p.add_argument("target", metavar="ID_OR_PATH", help="experiment id, YAML config or .py script")
    p.add_argument("--out", default=None, help="output folder (default: results/<id>)")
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
    p.add_argument("--no-gif", action="store_true", help="skip the animations")
    p.add_argument(
        "--no-coupled", action="store_true", help="skip the coupled-controller comparison runs"
    )
    p.add_argument("--jobs", type=int, default=None, help="parallel processes (default: cores)")

    p = sub.add_parser("regress", help="compare every experiment's metrics with analysis/golden")
    p.add_argument("--update", action="store_true", help="regenerate the golden metrics")
    p.add_argument("--only", action="append", default=[], metavar="ID", help="limit to these ids")
    p.add_argument("--jobs", type=int, default=None, help="parallel processes (default: cores)")

    p = sub.add_parser("export", help="write a submit-ready Robotarium folder and zip")
    p.add_argument("target", metavar="ID_OR_PATH", help="experiment id, YAML config or .py script")
    p.add_argument("--target", dest="api", choices=["v1", "v2"], required=True)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")

    p = sub.add_parser("bench", help="run the performance benchmarks (table + JSON)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--out", default="benchmarks/results.json", help="JSON output file")
    p.add_argument("--only", action="append", default=[], metavar="NAME", help="limit to these")
    return parser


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
        return int(_handler(command)(args) or 0)
    except HarnessError as exc:
        print(f"harness {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"harness {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
