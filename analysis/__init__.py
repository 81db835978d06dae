"""Run logs, metrics, the paper's figures and golden-metric regression (from saved logs only)."""

from analysis.metrics import compute_metrics, metrics_document
from analysis.regress import TOLERANCES, Mismatch, Tolerance, compare, load_golden, write_golden
from analysis.report import build_report
from analysis.runlog import Recorder, RunLog

__all__ = [
    "TOLERANCES",
    "Mismatch",
    "Recorder",
    "RunLog",
    "Tolerance",
    "build_report",
    "compare",
    "compute_metrics",
    "load_golden",
    "metrics_document",
    "write_golden",
]
