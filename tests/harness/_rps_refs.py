"""Locations of the reference rps code used by the side-by-side tests (skip when absent)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared" / "data" / "rps"
V1_MASTER = SHARED / "v1-master-5ec16db"
V2 = SHARED / "v2-master-b23069e"


def have_shared() -> bool:
    return V1_MASTER.is_dir() and V2.is_dir()


def have_pip_rps() -> bool:
    try:
        import importlib.util

        spec = importlib.util.find_spec("rps")
    except (ImportError, ValueError):
        return False
    return spec is not None and spec.origin is not None and "site-packages" in spec.origin


def _command(ref: str, code: str) -> list[str]:
    path = {"v1-master": V1_MASTER, "v2": V2, "0.0.0": None}[ref]
    prelude = "import sys\n"
    if path is not None:
        prelude += f"sys.path.insert(0, {str(path)!r})\n"
    prelude += "import matplotlib\nmatplotlib.use('Agg')\nimport numpy as np\n"
    prelude += "np.mat = getattr(np, 'asmatrix')\n"
    return [sys.executable, "-c", prelude + code]


def run_reference(ref: str, code: str, timeout: int = 600) -> str:
    """Run ``code`` in a fresh interpreter with reference ``ref`` first on sys.path; stdout."""
    out = subprocess.run(
        _command(ref, code), capture_output=True, text=True, timeout=timeout, cwd=str(REPO.parent)
    )
    if out.returncode != 0:
        raise RuntimeError(f"reference {ref} failed:\n{out.stderr[-3000:]}")
    return out.stdout


class Reference:
    """:func:`run_reference` started in the background: ``result(timeout)`` waits for stdout."""

    def __init__(self, ref: str, code: str) -> None:
        self.ref = ref
        self._proc = subprocess.Popen(
            _command(ref, code),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=str(REPO.parent),
        )

    def result(self, timeout: int = 600) -> str:
        try:
            out, err = self._proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.communicate()
            raise
        if self._proc.returncode != 0:
            raise RuntimeError(f"reference {self.ref} failed:\n{err[-3000:]}")
        return out

    def stop(self) -> None:
        """End the process if it still runs (a test that failed before waiting for it)."""
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.communicate()
