"""Files copied into every export (``cvxopt_qp.py``: the CVXOPT QP adapter).

Not imported by the exporter (so exporting does not need cvxopt); import
``harness.export.templates.cvxopt_qp`` directly to use the adapter locally.
"""

__all__: list[str] = []
