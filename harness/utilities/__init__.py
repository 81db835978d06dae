"""Same module and function names as ``rps.utilities`` (V1 names, V2 names as aliases).

Modules: :mod:`~harness.utilities.transformations`, :mod:`~harness.utilities.barrier_certificates`,
:mod:`~harness.utilities.controllers`, :mod:`~harness.utilities.graph`,
:mod:`~harness.utilities.misc`.  :func:`v2_names` returns the V1 → V2 name map
(``v2_names.json``).  Deliberate differences from rps are listed in docs/utilities.md.
"""

from harness.utilities import barrier_certificates, controllers, graph, misc, transformations
from harness.utilities._names import v2_names

__all__ = [
    "barrier_certificates",
    "controllers",
    "graph",
    "misc",
    "transformations",
    "v2_names",
]
