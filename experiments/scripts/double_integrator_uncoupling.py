"""Fig. 1: the uncoupling scenarios on N pure double integrators (no unicycles, no CBFs).

``main(config, hooks)`` runs the formation law U of eq. (21) (or the coupled law without U_u) on
robots integrated by ``robot_models.double_integrator.integrate`` with ``config["integrator"]``,
from the resolved start ``initial.positions`` at rest, for ``duration_s`` at ``dt_s``. The sheet
is not part of the loop: the harness updates it from the logged positions in ``hooks.on_step``.
"""

from __future__ import annotations

import time

import numpy as np

from formation import FormationController, Gains
from robot_models.double_integrator import integrate

__all__ = ["main"]


def main(config: dict, hooks=None) -> dict:
    """Run the scenario; ``hooks.on_step(k, t, data)`` receives every step's state.

    Parameters
    ----------
    config
        Resolved experiment config (``target.points`` (2, N), ``initial.positions`` (2, N)).
    hooks
        Optional object with ``on_step(k, t, data)``.

    Returns
    -------
    dict
        Final errors ``gamma``, ``e_g`` [m], ``e_s``, ``e_theta`` [rad] and ``steps``.
    """
    target = config["target"]
    controller = FormationController(
        np.asarray(target["points"], float),
        Gains.from_dict(config["gains"]),
        coupled=bool(config["coupled"]),
        g_d=target["g_d"],
        s_d=target["s_d"],
        theta_d=target["theta_d"],
    )
    dt = float(config["dt_s"])
    n_steps = round(config["duration_s"] / dt)
    method = config["integrator"]
    on_step = getattr(hooks, "on_step", None)
    P = np.array(config["initial"]["positions"], dtype=float)
    V = np.zeros_like(P)
    errors = None
    for k in range(n_steps + 1):
        t = k * dt
        t0 = time.perf_counter()
        U = controller(P, V)
        cycle_s = time.perf_counter() - t0
        errors = controller.errors(P, V)
        if on_step is not None:
            on_step(
                k,
                t,
                {
                    "P": P,
                    "V": V,
                    "u_nom": U,
                    "u": U,
                    "gamma": errors.gamma,
                    "e_g": errors.e_g,
                    "e_s": errors.e_s,
                    "e_theta": errors.e_theta,
                    "timing_cycle_s": cycle_s,
                },
            )
        if k < n_steps:
            P, V = integrate(P, V, U, dt, method)
    return {
        "gamma": float(errors.gamma),
        "e_g": [float(x) for x in errors.e_g],
        "e_s": float(errors.e_s),
        "e_theta": float(errors.e_theta),
        "steps": n_steps,
    }
