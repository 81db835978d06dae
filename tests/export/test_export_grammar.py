"""Python 3.10 grammar and newer-stdlib checks of generated files."""

from __future__ import annotations

import pytest

from formation.errors import ExportError
from harness.export import check_python310


def test_valid_310_code_passes():
    src = (
        "from __future__ import annotations\n"
        "def f(x: int | None) -> list[int]:\n"
        "    match x:\n"
        "        case None:\n"
        "            return []\n"
        "    with (open('a') as a, open('b') as b):\n"
        "        pass\n"
        "    return [x]\n"
    )
    check_python310({"main.py": src})


@pytest.mark.parametrize(
    "src, line, what",
    [
        ("try:\n    pass\nexcept* ValueError:\n    pass\n", 4, "not valid Python 3.10 syntax"),
        ("def f[T](x: T) -> T:\n    return x\n", 1, "not valid Python 3.10 syntax"),
        ("from typing import Self\n", 1, "'typing.Self' needs Python 3.11"),
        ("import datetime\nnow = datetime.UTC\n", 2, "'datetime.UTC' needs Python 3.11"),
        (
            "import itertools as it\nb = it.batched([1], 1)\n",
            2,
            "'itertools.batched' needs Python 3.12",
        ),
        ("raise ExceptionGroup('x', [ValueError()])\n", 1, "'builtins.ExceptionGroup' needs"),
    ],
)
def test_newer_python_is_refused(src, line, what):
    with pytest.raises(ExportError, match=rf"main\.py:{line}: {what}"):
        check_python310({"main.py": src})


def test_local_name_shadowing_a_builtin_is_not_flagged():
    check_python310({"m.py": "from mylib import ExceptionGroup\nExceptionGroup()\n"})
