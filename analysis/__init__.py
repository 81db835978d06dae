"""Run logs, metrics, the paper's figures and golden-metric regression (from saved logs only)."""
