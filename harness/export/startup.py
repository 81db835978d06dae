"""The V2 start-up warning: start poses that V2's start-up phase would take long to reach.

V2's ``Robotarium`` constructor first drives the robots from the chargers to the initial
conditions (its ``initialize``: a hybrid pose controller through the unicycle barrier
certificate, random detour waypoints when robots deadlock), and the testbed's verifier always
runs that phase: an experiment whose start poses are not reached reliably "will likely be
rejected".  Start poses in a tight row (``examples/leader_follower.py``: 0.3 m apart) make the
barrier hold robots back for minutes.

:func:`startup_time` measures the phase with the harness's start-up simulation,
``harness.startup.simulate_startup(initial_conditions, *, seed) -> duration_s``, when the
harness has it, and otherwise falls back on :func:`estimate_startup_time` (a simple bound, said
so in the warning).  :func:`startup_warning` turns it into the export's note.
"""

from __future__ import annotations

import numpy as np

from formation.errors import ShapeError

__all__ = [
    "CROWDED_M",
    "STARTUP_MAX_S",
    "STARTUP_WARN_S",
    "estimate_startup_time",
    "startup_time",
    "startup_warning",
]

#: Warn when the start-up phase takes longer than this [s]: "minutes" (the testbed's queue
#: assumes at most 15 min per experiment).  On the V2 code (seed 0) fig2 took 50 s, fig3 30 s,
#: go_to_goal_barrier (10 robots 0.5 m apart) 79 s; a row 0.3 m apart 344 s.
STARTUP_WARN_S = 120.0

#: Start positions closer than this [m] hold each other back through V2's start-up barrier:
#: its certificate keeps the projected points (0.05 m ahead) 0.12 m + 2 x 0.05 m apart, and
#: robots arriving from the chargers have to pass between their neighbours' goals.  (fig2's
#: start, 0.35 m apart, is reached in 41-56 s; leader_follower's row 0.3 m apart in 344 s.)
CROWDED_M = 0.33

#: The start-up simulation gives up after this simulated time [s] ("longer than ...").
STARTUP_MAX_S = 300.0

# V2's start-up in numbers (rps b23069e, facts): chargers at 11 x positions over the arena's
# width less a robot diameter, on y = ±(2 − 0.11)/2; nominal speed of the pose controller
# 0.2 m/s at most (the linear velocity limit), turning at most π/3 rad/s.
_CHARGER_X = np.linspace(-(3.2 - 0.11) / 2, (3.2 - 0.11) / 2, 11)
_CHARGER_Y = (2.0 - 0.11) / 2
_V_MAX = 0.2
_W_MAX = np.pi / 3


def _poses(initial_conditions) -> np.ndarray:
    poses = np.asarray(initial_conditions, dtype=float)
    if poses.ndim != 2 or poses.shape[0] != 3 or poses.shape[1] < 1:
        raise ShapeError(
            f"initial_conditions must have shape (3, N) with N >= 1, got {poses.shape}"
        )
    if not np.all(np.isfinite(poses)):
        raise ShapeError("initial_conditions must be finite")
    return poses


def estimate_startup_time(initial_conditions) -> tuple[float, float]:
    """A lower bound on the start-up time [s] and the smallest gap between start positions [m].

    The bound: each robot drives from its nearest charger straight to its start position at
    the highest speed and turns twice at the highest turn rate (out of the charger, onto its
    heading); the phase lasts at least as long as the slowest robot.  It ignores the barrier,
    so crowded start poses take far longer than this (see :data:`CROWDED_M`).
    """
    poses = _poses(initial_conditions)
    x, y = poses[0], poses[1]
    dy = _CHARGER_Y - np.abs(y)
    dx = np.min(np.abs(x[:, None] - _CHARGER_X[None, :]), axis=1)
    drive = np.hypot(dx, dy) / _V_MAX + 2 * (np.pi / 2) / _W_MAX
    n = poses.shape[1]
    if n > 1:
        i, j = np.triu_indices(n, k=1)
        gap = float(np.min(np.hypot(x[i] - x[j], y[i] - y[j])))
    else:
        gap = float("inf")
    return float(np.max(drive)), gap


def startup_time(initial_conditions, *, seed: int = 0) -> tuple[float, str]:
    """Start-up duration [s] and how it was obtained (``"simulated"`` or ``"estimated"``).

    Simulated with ``harness.startup.simulate_startup`` (up to :data:`STARTUP_MAX_S`; ``inf``
    when the robots have not all arrived by then) when the harness has it, else the lower bound
    of :func:`estimate_startup_time`.
    """
    poses = _poses(initial_conditions)
    try:
        from harness.startup import simulate_startup
    except ImportError:
        simulate_startup = None
    if simulate_startup is None:
        return estimate_startup_time(poses)[0], "estimated"
    try:  # the harness's own QP back end: several times faster than rps's cvxopt settings
        d = simulate_startup(poses, seed=seed, solver="harness", max_time=STARTUP_MAX_S)
    except TypeError:  # a simulate_startup(initial_conditions, *, seed) without the options
        d = simulate_startup(poses, seed=seed)
    return float(d), "simulated"


def startup_warning(initial_conditions, *, target: str, seed: int = 0) -> str | None:
    """The export note for start poses V2's start-up struggles with, or ``None``.

    Only for the V2 target (V1 places the robots at the initial conditions).  Start poses that
    are neither crowded (:data:`CROWDED_M`) nor far from the chargers (lower bound over
    :data:`STARTUP_WARN_S`) pass at once; the others are measured with the harness's start-up
    simulation (seed ``seed``), and the note gives the measured duration.  Without that
    simulation the note gives the lower bound and says it is an estimate.
    """
    if target != "v2":
        return None
    poses = _poses(initial_conditions)
    bound, gap = estimate_startup_time(poses)
    crowded = gap < CROWDED_M
    if bound <= STARTUP_WARN_S and not crowded:
        return None
    duration, how = startup_time(poses, seed=seed)
    if how == "simulated":
        if duration <= STARTUP_WARN_S:
            return None
        took = (
            f"takes {duration:.0f} s"
            if np.isfinite(duration)
            else f"has not reached them after {STARTUP_MAX_S:.0f} s"
        )
        return (
            f"warning: V2's start-up phase {took} to reach these start poses (measured with "
            f"the harness's simulation of it, seed {seed}; closest start positions {gap:.2f} m "
            "apart); the testbed's verifier runs it and may reject start poses it cannot reach "
            "reliably: spread them out"
        )
    why = (
        f"start positions {gap:.2f} m apart (< {CROWDED_M} m) block each other in the "
        "start-up's barrier certificate"
        if crowded
        else "the robots have far to drive"
    )
    return (
        f"warning: V2's start-up phase may take long to reach these start poses: {why}; "
        f"at least {bound:.0f} s (an estimate: this harness has no start-up simulation); "
        "the testbed's verifier runs it and may reject start poses it cannot reach reliably"
    )
