"""The project's exceptions, re-exported from :mod:`formation.errors` (one hierarchy)."""

from formation.errors import *  # noqa: F403
from formation.errors import __all__  # noqa: F401
