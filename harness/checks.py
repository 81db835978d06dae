"""The Robotarium's per-step checks (boundary, collision, actuator limits) and end-of-run report.

Two rule sets (robotarium-api.md §1.8):

``"master"`` (default, the current V1 line)
    collision when the centres shifted 0.025 m forward along each heading are ≤ 0.135 m apart;
    boundary and collision counted per robot, the report prints the largest per-robot count.
``"2020"`` (the PyPI package)
    collision when the centres are ≤ 0.11 m apart; one counter per check, +1 per robot outside
    (boundary) and +1 per colliding pair (collision) at every step.

Both count an actuator error once per step in which any wheel speed implied by the command
exceeds the limit, and both add a robot–obstacle check (not in the Robotarium) that uses the
same robot geometry as the collision test.  The V2 counters of ``debug()`` are kept as well.
Everything is vectorized over robots and pairs; index arrays are built once.
"""

from __future__ import annotations

import math

import numpy as np

from formation.validation import check_choice
from robot_models.unicycle import (
    BOUNDARIES,
    COLLISION_DIAMETER,
    COLLISION_OFFSET,
    MAX_WHEEL_VELOCITY,
    ROBOT_DIAMETER,
    TIME_STEP,
    uni_to_wheels,
)

__all__ = ["CHECK_RULES", "ErrorChecker"]

CHECK_RULES = ("master", "2020")

_BOUNDARY_STRING = "iteration(s) robots were outside the boundaries."
_COLLISION_STRING = "iteration(s) where robots collided."
_ACTUATOR_STRING = "iteration(s) where the actuator limits were exceeded."
_OBSTACLE_STRING = "iteration(s) where robots hit obstacles."


def _sqrt_limit(d: float) -> float:
    """The largest double ``s`` with ``np.sqrt(s) <= d`` (``d`` >= 0 finite).

    ``np.sqrt`` is correctly rounded, hence non-decreasing, so for every double ``s`` >= 0
    (and NaN) ``np.sqrt(s) <= d`` holds exactly when ``s <= _sqrt_limit(d)``.
    """
    s = float(d) * float(d)
    while np.sqrt(s) > d:
        s = float(np.nextafter(s, 0.0))
    while np.sqrt(np.nextafter(s, np.inf)) <= d:
        s = float(np.nextafter(s, np.inf))
    return s


def _fallbacks(n: int) -> str:
    return f"{n} safety-filter fallback{'' if n == 1 else 's'}"


class ErrorChecker:
    """Accumulates the per-step error counts of one run.

    Parameters
    ----------
    number_of_robots : int
        N.
    rules : {"master", "2020"}
        Which Robotarium version's geometry and counting to use.
    boundaries : (4,) sequence
        ``(x_min, y_min, width, height)`` [m].
    """

    def __init__(self, number_of_robots: int, rules: str = "master", boundaries=BOUNDARIES) -> None:
        self.rules = check_choice("checks", rules, CHECK_RULES)
        self.n = int(number_of_robots)
        x0, y0, w, h = (float(b) for b in boundaries)
        self._box = (x0, x0 + w, y0, y0 + h)
        if self.rules == "master":
            self.offset = COLLISION_OFFSET
            self.diameter = COLLISION_DIAMETER
        else:
            self.offset = 0.0
            self.diameter = ROBOT_DIAMETER
        self._lo = np.array([[self._box[0]], [self._box[2]]])  # (2, 1): x_min, y_min
        self._hi = np.array([[self._box[1]], [self._box[3]]])
        self._iu, self._ju = np.triu_indices(self.n, k=1)
        self._pair_limit = _sqrt_limit(self.diameter)
        self.boundary_counts = np.zeros(self.n, dtype=np.int64)
        self.collision_counts = np.zeros(self.n, dtype=np.int64)
        self.obstacle_counts = np.zeros(self.n, dtype=np.int64)
        self.boundary_total = 0  # robots outside, summed over steps (2020 counter)
        self.collision_total = 0  # colliding pairs, summed over steps (2020 / V2 counter)
        self.obstacle_total = 0  # (robot, obstacle) contacts, summed over steps
        self.actuator_steps = 0
        self.boundary_steps = 0  # steps with any robot outside (V2 counter)
        self.iterations = 0
        self._seen = {"boundary": False, "collision": False, "actuator": False, "obstacle": False}

    def _centres(
        self, poses: np.ndarray, trig: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        if self.offset == 0.0:
            return poses[0], poses[1]
        cos, sin = (np.cos(poses[2]), np.sin(poses[2])) if trig is None else trig
        return poses[0] + self.offset * cos, poses[1] + self.offset * sin

    def check(
        self,
        poses: np.ndarray,
        dxu: np.ndarray,
        obstacles: list | None = None,
        max_wheel_velocity: float = MAX_WHEEL_VELOCITY,
        *,
        wheels_over: np.ndarray | None = None,
        trig: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """Run the checks on poses ``(3, N)`` [m, m, rad] and the command ``(2, N)`` [m/s, rad/s].

        ``obstacles`` is a list of ``(center (2,), velocity (2,), radius)`` at the same time;
        ``wheels_over`` optionally gives the ``(2, N)`` mask |φ̇| > φ̇_max already computed and
        ``trig`` the headings' ``(np.cos(θ), np.sin(θ))`` (the Robotarium's step reuses them).

        Each test first asks whether anything is to be counted at all (one reduction), and
        forms the per-robot counts only then: a step without errors costs a few array
        operations, and the counts are those of the direct formulas.
        """
        self.iterations += 1
        xy = poses[:2]
        out2 = (xy < self._lo) | (xy > self._hi)  # (2, N): x or y outside the box
        if out2.any():
            outside = out2[0] | out2[1]
            self._seen["boundary"] = True
            self.boundary_counts += outside
            self.boundary_total += int(np.count_nonzero(outside))
            self.boundary_steps += 1

        cx, cy = self._centres(poses, trig)
        if self._iu.size:
            dx = cx[self._iu] - cx[self._ju]
            dy = cy[self._iu] - cy[self._ju]
            # sqrt(dx² + dy²) <= diameter, as the squared distance against the largest double
            # whose correctly rounded square root is <= diameter (the same decision)
            hit = dx * dx + dy * dy <= self._pair_limit
            if hit.any():
                self._seen["collision"] = True
                self.collision_total += int(np.count_nonzero(hit))
                np.add.at(self.collision_counts, self._iu[hit], 1)
                np.add.at(self.collision_counts, self._ju[hit], 1)

        if obstacles:
            centres = np.array([o[0] for o in obstacles], dtype=float)
            radii = np.array([o[2] for o in obstacles], dtype=float)
            d = np.hypot(cx[:, None] - centres[None, :, 0], cy[:, None] - centres[None, :, 1])
            touch = d <= radii[None, :] + self.diameter / 2
            if touch.any():
                self._seen["obstacle"] = True
                self.obstacle_total += int(np.count_nonzero(touch))
                self.obstacle_counts += np.count_nonzero(touch, axis=1)

        if wheels_over is None:
            wheels_over = np.abs(uni_to_wheels(dxu)) > max_wheel_velocity
        if wheels_over.any():
            self._seen["actuator"] = True
            self.actuator_steps += 1

    def counts(self) -> dict[str, int]:
        """The numbers the report prints: ``boundary``, ``collision``, ``actuator``, ``obstacle``.

        ``"master"``: the largest per-robot count for boundary, collision and obstacle;
        ``"2020"``: the summed counters.  Actuator: steps with a wheel over the limit.
        """
        if self.rules == "master":

            def peak(a):
                return int(a.max()) if a.size else 0

            return {
                "boundary": peak(self.boundary_counts),
                "collision": peak(self.collision_counts),
                "actuator": int(self.actuator_steps),
                "obstacle": peak(self.obstacle_counts),
            }
        return {
            "boundary": int(self.boundary_total),
            "collision": int(self.collision_total),
            "actuator": int(self.actuator_steps),
            "obstacle": int(self.obstacle_total),
        }

    def v2_counts(self) -> dict[str, int]:
        """The V2 ``debug()`` counters (robotarium-api.md §1.8)."""
        return {
            "robots_outside_boundaries": int(self.boundary_steps),
            "robots_too_close": int(self.collision_total),
            "exceeded_actuator_limits": int(self.actuator_steps),
            "robots_hit_obstacles": int(self.obstacle_total),
        }

    def report(self, time_step: float = TIME_STEP, *, fallbacks: int = 0) -> str:
        """The text ``call_at_scripts_end()`` prints (V1 wording and layout).

        ``fallbacks``: control cycles where a safety filter's fallback acted (the harness's
        experiment runs count them). With ``fallbacks > 0`` the report never says "No errors
        in your simulation!": it says ``No Robotarium errors; N safety-filter fallbacks``, or
        lists them after the errors. With 0 the text is the Robotarium's exactly.
        """
        c = self.counts()
        lines = [
            "##### DEBUG OUTPUT #####",
            "Your simulation will take approximately "
            f"{math.ceil(self.iterations * time_step)} real seconds when deployed on the "
            "Robotarium. \n",
        ]
        if any(self._seen.values()):
            if self._seen["boundary"]:
                lines.append(f"\t Simulation had {c['boundary']} {_BOUNDARY_STRING}\n")
            if self._seen["collision"]:
                lines.append(f"\t Simulation had {c['collision']} {_COLLISION_STRING}\n")
            if self._seen["obstacle"]:
                lines.append(f"\t Simulation had {c['obstacle']} {_OBSTACLE_STRING}\n")
            if self._seen["actuator"]:
                lines.append(f"\t Simulation had {c['actuator']} {_ACTUATOR_STRING}")
            if fallbacks:
                lines.append(f"\n\t {_fallbacks(fallbacks)} (harness check)")
        elif fallbacks:
            lines.append(f"No Robotarium errors; {_fallbacks(fallbacks)}")
        else:
            lines.append("No errors in your simulation! Acceptance of your experiment is likely!")
        return "\n".join(lines)

    def debug_report(self, time_step: float = TIME_STEP) -> str:
        """The text V2's ``debug()`` prints: duration, then the classification of the errors."""
        v2 = self.v2_counts()
        lines = [
            f"Your simulation will take approximately {self.iterations * time_step:.2f} real "
            "seconds when deployed on the Robotarium."
        ]
        hard = v2["robots_outside_boundaries"] + v2["robots_too_close"] + v2["robots_hit_obstacles"]
        if hard:
            lines.append("Errors detected, your script will NOT run on the Robotarium!")
            lines.append(
                f"\t{v2['robots_outside_boundaries']} iteration(s) with robots outside "
                "the boundaries."
            )
            lines.append(
                f"\t{v2['robots_too_close']} robot pair(s) too close (summed over iterations)."
            )
            if v2["robots_hit_obstacles"]:
                lines.append(
                    f"\t{v2['robots_hit_obstacles']} robot-obstacle contact(s) (harness "
                    "check, not on the Robotarium)."
                )
        elif v2["exceeded_actuator_limits"]:
            k = v2["exceeded_actuator_limits"]
            pct = 100.0 * k / max(self.iterations, 1)
            lines.append("No hard errors detected, your script will run on the Robotarium.")
            lines.append(
                f"Warning: the actuator limits were exceeded in {k} iteration(s) "
                f"({pct:.1f} % of the run); the commands were thresholded."
            )
        else:
            lines.append("No errors detected, your script will run on the Robotarium.")
        if hard and v2["exceeded_actuator_limits"]:
            lines.append(
                f"\t{v2['exceeded_actuator_limits']} iteration(s) over the actuator limits."
            )
        return "\n".join(lines)
