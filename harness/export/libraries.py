"""The Robotarium server's library list and the import names it allows.

The list is kept as data in ``harness/export/data/robotarium-server-libraries.txt`` (the
Robotarium simulator repository's ``libraries.txt``, 2026-03-08).  It names *distributions*
(``PyYAML``, ``scikit-learn``); scripts import *modules* (``yaml``, ``sklearn``), so a small table
maps the distributions whose import name differs from their normalised distribution name.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from formation.errors import ExportError

__all__ = [
    "SERVER_LIBRARIES_DATE",
    "SERVER_LIBRARIES_PATH",
    "SERVER_PYTHON",
    "ServerLibraries",
    "parse_server_libraries",
    "server_libraries",
    "stdlib_modules",
]

SERVER_LIBRARIES_PATH = Path(__file__).with_name("data") / "robotarium-server-libraries.txt"
SERVER_LIBRARIES_DATE = "2026-03-08"
#: The server's Python, inferred from its pins (numpy 2.2.6 and scipy 1.15.3 support 3.10 last).
SERVER_PYTHON = (3, 10)

# distribution (PEP 503-normalised) -> top-level import names, where they differ from the
# distribution name with '-' replaced by '_'.
_IMPORT_NAMES: dict[str, tuple[str, ...]] = {
    "pyyaml": ("yaml",),
    "scikit-learn": ("sklearn",),
    "opencv-python": ("cv2",),
    "pillow": ("PIL",),
    "python-dateutil": ("dateutil",),
    "gtsam-develop": ("gtsam",),
    "fonttools": ("fontTools",),
    "pyocclient": ("owncloud",),
    "pytest": ("pytest", "_pytest"),
    "cuda-bindings": ("cuda",),
    "cuda-pathfinder": ("cuda",),
    "jinja2": ("jinja2",),
    "markupsafe": ("markupsafe",),
    "pygments": ("pygments",),
}

# Top-level standard-library modules added after Python 3.10 (absent on the server).
_STDLIB_AFTER_310 = frozenset({"tomllib", "annotationlib", "compression"})


def _normalise(dist: str) -> str:
    return re.sub(r"[-_.]+", "-", dist).lower()


def _import_names(dist: str) -> tuple[str, ...]:
    norm = _normalise(dist)
    if norm in _IMPORT_NAMES:
        return _IMPORT_NAMES[norm]
    if norm.startswith("nvidia-"):
        return ("nvidia",)
    return (norm.replace("-", "_"),)


@dataclass(frozen=True)
class ServerLibraries:
    """The parsed server list.

    Attributes
    ----------
    versions : dict
        Distribution name (as written in the list) -> pinned version (``""`` if unpinned).
    modules : frozenset of str
        Top-level import names those distributions provide.
    """

    versions: dict[str, str]
    modules: frozenset[str]

    def provides(self, top_level: str) -> bool:
        """Whether the server has a distribution providing top-level module ``top_level``."""
        return top_level in self.modules


def parse_server_libraries(text: str, source: str = "<text>") -> ServerLibraries:
    """Parse a ``libraries.txt`` (one ``name==version`` or ``name`` per line, ``#`` comments)."""
    versions: dict[str, str] = {}
    modules: set[str] = set()
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)\s*(?:==\s*(\S+))?", line)
        if m is None:
            raise ExportError(
                f"{source}:{lineno}: cannot read the library line {raw!r}; "
                "expected 'name==version' or 'name'"
            )
        versions[m.group(1)] = m.group(2) or ""
        modules.update(_import_names(m.group(1)))
    return ServerLibraries(versions=versions, modules=frozenset(modules))


@lru_cache(maxsize=1)
def server_libraries() -> ServerLibraries:
    """The server list kept with the project (2026-03-08)."""
    path = SERVER_LIBRARIES_PATH
    return parse_server_libraries(path.read_text(encoding="utf-8"), source=str(path))


@lru_cache(maxsize=1)
def stdlib_modules() -> frozenset[str]:
    """Top-level standard-library modules of the server's Python 3.10.

    ``sys.stdlib_module_names`` of the running interpreter, minus the modules added after 3.10.
    """
    return frozenset(sys.stdlib_module_names) - _STDLIB_AFTER_310
