"""Submit-ready Robotarium export (V1 and V2 targets).

:func:`export_experiment` turns a resolved experiment config and its script into a folder and a
zip the real Robotarium accepts: ``main.py`` on ``rps``, the ``formation`` modules as flat files,
the config as a literal, a CVXOPT QP adapter and ``MANIFEST.json``.  The checks it applies are
public too: :func:`check_imports`, :func:`check_python310`, :func:`check_testbed`.
"""

from harness.export.exporter import (
    ADAPTER_FILE,
    MAIN_FILE,
    TARGETS,
    ExportResult,
    export_experiment,
    export_script,
    static_robot_setup,
)
from harness.export.grammar import NEWER_THAN_310, check_python310
from harness.export.imports import ImportRecord, check_imports, collect_imports, import_origin
from harness.export.libraries import (
    SERVER_LIBRARIES_DATE,
    SERVER_LIBRARIES_PATH,
    SERVER_PYTHON,
    ServerLibraries,
    parse_server_libraries,
    server_libraries,
    stdlib_modules,
)
from harness.export.manifest import canonical_config_json, config_sha256
from harness.export.signatures import check_rps_calls, rps_available
from harness.export.testbed import MAX_TESTBED_ROBOTS, check_robot_count, check_testbed
from harness.export.v2names import load_v2_renames, v2_name_sets

__all__ = [
    "ADAPTER_FILE",
    "MAIN_FILE",
    "MAX_TESTBED_ROBOTS",
    "NEWER_THAN_310",
    "SERVER_LIBRARIES_DATE",
    "SERVER_LIBRARIES_PATH",
    "SERVER_PYTHON",
    "TARGETS",
    "ExportResult",
    "ImportRecord",
    "ServerLibraries",
    "canonical_config_json",
    "check_imports",
    "check_python310",
    "check_robot_count",
    "check_rps_calls",
    "check_testbed",
    "collect_imports",
    "config_sha256",
    "export_experiment",
    "export_script",
    "import_origin",
    "load_v2_renames",
    "parse_server_libraries",
    "rps_available",
    "server_libraries",
    "static_robot_setup",
    "stdlib_modules",
    "v2_name_sets",
]
