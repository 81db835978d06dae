"""The server library list kept as data, and the import names it provides."""

from __future__ import annotations

import pytest

from formation.errors import ExportError
from harness.export import (
    SERVER_LIBRARIES_DATE,
    SERVER_LIBRARIES_PATH,
    parse_server_libraries,
    server_libraries,
    stdlib_modules,
)


def test_data_file_has_date_and_source_header():
    head = SERVER_LIBRARIES_PATH.read_text(encoding="utf-8").splitlines()[:6]
    text = "\n".join(head)
    assert all(line.startswith("#") for line in head)
    assert "2026-03-08" in text and "libraries.txt" in text
    assert SERVER_LIBRARIES_DATE == "2026-03-08"


def test_data_matches_the_shared_list_verbatim():
    body = [
        line
        for line in SERVER_LIBRARIES_PATH.read_text(encoding="utf-8").splitlines()
        if line and not line.startswith("#")
    ]
    assert len(body) == 83  # robotarium-api.md §5: "83 lines"
    assert "cvxopt==1.3.2" in body and "numpy==2.2.6" in body and "scipy==1.15.3" in body


@pytest.mark.parametrize(
    "module", ["numpy", "scipy", "matplotlib", "cvxopt", "yaml", "sklearn", "cv2", "PIL", "torch"]
)
def test_server_provides(module):
    assert server_libraries().provides(module)


@pytest.mark.parametrize(
    "module", ["piqp", "qpsolvers", "pymunk", "daqp", "quadprog", "osqp", "cvxpy", "jax", "pandas"]
)
def test_server_lacks(module):
    assert not server_libraries().provides(module)


def test_versions_are_read():
    assert server_libraries().versions["PyYAML"] == "6.0.3"
    assert server_libraries().versions["matplotlib"] == "3.10.8"


def test_stdlib_is_the_310_one():
    mods = stdlib_modules()
    assert {"os", "json", "time", "__future__", "importlib"} <= mods
    assert "tomllib" not in mods  # added in Python 3.11


def test_parse_rejects_a_malformed_line():
    with pytest.raises(ExportError, match=r"list.txt:2: cannot read the library line 'numpy >= 2'"):
        parse_server_libraries("# c\nnumpy >= 2\n", source="list.txt")


def test_parse_unpinned_and_comments():
    libs = parse_server_libraries("# header\nfoo-bar\nPyYAML==6.0  # trailing\n")
    assert libs.versions == {"foo-bar": "", "PyYAML": "6.0"}
    assert libs.modules == frozenset({"foo_bar", "yaml"})
