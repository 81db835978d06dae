"""``Robotarium.step()`` of the harness (physics off and on) beside the reference rps's step.

Each timed call is ``get_poses()`` + ``step()`` (the Robotarium's call order requires both; the
harness's ``get_poses`` returns a copy, rps's returns its own array), with constant commands
within the wheel limits (v = 0.1 m/s, ω = 1 rad/s: circles of 0.1 m radius, so the robots stay
in the arena).  Headless, no real-time pacing.
"""

from __future__ import annotations

import numpy as np

from benchmarks._timing import measure, row
from harness.robotarium import Robotarium

GROUP = "step"


def _poses(n: int) -> np.ndarray:
    # a grid with 0.3 m pitch, centred: no contacts, no boundary errors
    cols = int(np.ceil(np.sqrt(n * 1.6)))
    i = np.arange(n)
    return np.vstack(((i % cols - (cols - 1) / 2) * 0.3, (i // cols - 1.5) * 0.3, np.zeros(n)))


def _stepper(r, n: int):
    dxu = np.vstack((np.full(n, 0.1), np.full(n, 1.0)))
    r.set_velocities(np.arange(n), dxu)

    def call():
        r.get_poses()
        r.step()

    return call


def _rps_robotarium(n: int):
    try:
        import rps.robotarium as rr
    except ImportError:  # pragma: no cover - the reference is a test extra
        return None
    return rr.Robotarium(n, False, False, _poses(n))


def run(quick: bool = False) -> list[dict]:
    """Rows for N = 6 and 20: harness physics off, harness physics on, rps (2020)."""
    repeat, warmup = (200, 20) if quick else (2000, 100)
    rows: list[dict] = []
    for n in (6, 20):
        case = f"N={n}"
        ref = _rps_robotarium(n)
        ref_stats = None
        if ref is not None:
            ref_stats = measure(_stepper(ref, n), repeat=repeat, warmup=warmup)
        off = Robotarium(n, False, False, _poses(n))
        off_stats = measure(_stepper(off, n), repeat=repeat, warmup=warmup)
        on = Robotarium(n, False, False, _poses(n), physics=True)
        on_stats = measure(_stepper(on, n), repeat=repeat, warmup=warmup)
        target_off = ref_stats["median_us"] if ref_stats else None
        rows.append(row(GROUP, case, "harness physics=False", off_stats, target_off))
        rows.append(row(GROUP, case, "harness physics=True", on_stats, 500.0 if n == 20 else None))
        if ref_stats is not None:
            rows.append(row(GROUP, case, "rps 0.0.0 (reference)", ref_stats))
    # 20 robots pressed together (every robot driving at full speed to the centre): the
    # physics step with many persistent contacts
    ang = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    ring = np.vstack((0.5 * np.cos(ang), 0.5 * np.sin(ang), ang + np.pi))
    crowd = Robotarium(20, False, False, ring, physics=True)
    crowd.set_velocities(np.arange(20), np.vstack((np.full(20, 0.2), np.zeros(20))))

    def pressed():
        crowd.get_poses()
        crowd.step()

    for _ in range(150):  # let them meet first
        pressed()
    stats = measure(pressed, repeat=repeat, warmup=warmup)
    rows.append(row(GROUP, "N=20 in contact", "harness physics=True", stats, 500.0))
    return rows


if __name__ == "__main__":  # pragma: no cover
    from benchmarks.run import format_table

    print(format_table(run()))
