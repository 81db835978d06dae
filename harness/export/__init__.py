"""Submit-ready Robotarium export (V1 and V2 targets)."""
