"""Static import checking of generated files."""

from __future__ import annotations

import pytest

from formation.errors import ExportError
from harness.export import check_imports, collect_imports


def test_allowed_imports_pass_and_are_all_recorded():
    files = {
        "main.py": (
            "import os\nimport numpy as np\nfrom scipy import linalg\nimport rps.robotarium as r\n"
            "from rps.utilities.transformations import create_si_to_uni_mapping\n"
            "import helper\n"
            "def f():\n    import cvxopt\n    return importlib.import_module('json')\n"
        ),
        "helper.py": "from __future__ import annotations\nimport yaml\n",
    }
    recs = check_imports(files)
    got = [(r.file, r.lineno, r.module, r.scope, r.kind) for r in recs]
    assert got == [
        ("helper.py", 1, "__future__", "module", "from"),
        ("helper.py", 2, "yaml", "module", "import"),
        ("main.py", 1, "os", "module", "import"),
        ("main.py", 2, "numpy", "module", "import"),
        ("main.py", 3, "scipy", "module", "from"),
        ("main.py", 4, "rps.robotarium", "module", "import"),
        ("main.py", 5, "rps.utilities.transformations", "module", "from"),
        ("main.py", 6, "helper", "module", "import"),
        ("main.py", 8, "cvxopt", "function", "import"),
        ("main.py", 9, "json", "function", "dynamic"),
    ]


@pytest.mark.parametrize(
    "source, line, name",
    [
        ("import numpy\nimport piqp\n", 2, "piqp"),
        ("from qpsolvers import solve_qp\n", 1, "qpsolvers"),
        ("def f():\n    import pymunk\n", 2, "pymunk"),  # lazy but unguarded
        ("try:\n    import daqp\nexcept ImportError:\n    daqp = None\n", 2, "daqp"),  # module
        ("import importlib\nm = importlib.import_module('quadprog')\n", 2, "quadprog"),
        ("import harness.robotarium\n", 1, "harness.robotarium"),
        ("import tomllib\n", 1, "tomllib"),
    ],
)
def test_forbidden_import_is_refused_naming_file_line_and_import(source, line, name):
    with pytest.raises(ExportError, match=rf"main\.py:{line}: import of '{name}' is not available"):
        check_imports({"main.py": source})


def test_every_problem_is_listed():
    with pytest.raises(ExportError) as info:
        check_imports({"a.py": "import piqp\n", "b.py": "import pymunk\n"})
    msg = str(info.value)
    assert "a.py:1: import of 'piqp'" in msg and "b.py:1: import of 'pymunk'" in msg


def test_optional_lazy_backend_import_is_allowed_and_marked():
    src = (
        "def backend():\n"
        "    try:\n"
        "        import piqp\n"
        "    except ImportError as exc:\n"
        "        raise RuntimeError('no piqp') from exc\n"
    )
    (rec,) = check_imports({"solvers.py": src})
    assert rec.module == "piqp" and rec.optional and rec.scope == "function"


def test_import_in_except_branch_is_not_optional():
    src = "def f():\n    try:\n        pass\n    except ImportError:\n        import piqp\n"
    with pytest.raises(ExportError, match=r"solvers\.py:5: import of 'piqp'"):
        check_imports({"solvers.py": src})


def test_relative_and_computed_imports_are_refused():
    with pytest.raises(ExportError, match=r"m\.py:1: relative import 'from \.x import \.\.\.'"):
        check_imports({"m.py": "from .x import y\n"})
    with pytest.raises(ExportError, match=r"m\.py:3: dynamic import .* computed module name"):
        check_imports({"m.py": "import importlib\nname = 'piqp'\nimportlib.import_module(name)\n"})


def test_local_module_names_are_the_export_files():
    with pytest.raises(ExportError, match=r"import of 'helper'"):
        check_imports({"main.py": "import helper\n"})
    check_imports({"main.py": "import helper\n"}, local_modules=["helper"])


def test_unparsable_file_is_reported():
    with pytest.raises(ExportError, match=r"bad\.py:1: cannot parse the generated file"):
        collect_imports("bad.py", "import (\n")
