"""Formation controller evaluation time (eq. 21) for N = 4 … 100 robots.

Each case cycles through recorded states of a closed-loop run (paper simulation gains, exact ZOH
at 0.01 s from a random start), so the inputs are realistic and not cached. Timed calls:

- ``controller(P, V)`` — the law U (target: <= 30 µs at N = 6, <= 150 µs at N = 100);
- ``controller.evaluate(P, V)`` — U and the logged errors (γ, e_g, e_s, e_θ and rates) together;
- ``controller.errors(P, V)`` — the errors alone;
- ``formation.variables(P, V, shape)`` — every variable of eqs. (3)–(19) as arrays (analysis path);
- ``DoubleIntegrator.step`` (ZOH) — the model step, for scale.

Validation of P and V is included in every timing.
"""

from __future__ import annotations

import itertools

import numpy as np

from benchmarks._timing import measure, row

SIZES = (4, 6, 10, 20, 50, 100)
TARGETS_US = {6: 30.0, 100: 150.0}


def _states(N: int, steps: int, seed: int) -> tuple[object, list[tuple[np.ndarray, np.ndarray]]]:
    from formation import FormationController, Gains
    from robot_models.double_integrator import integrate

    rng = np.random.default_rng(seed)
    P_d = rng.normal(size=(2, N))
    ctrl = FormationController(P_d, Gains.paper_simulation(), g_d=(0.5, -0.2), theta_d=0.7)
    P = 1.4 * rng.normal(size=(2, N))
    V = np.zeros_like(P)
    out = []
    for _ in range(steps):
        out.append((P, V))
        P, V = integrate(P, V, ctrl(P, V), 0.01, "zoh")
    return ctrl, out


def _cycle(fn, samples):
    it = itertools.cycle(samples)

    def call():
        P, V = next(it)
        fn(P, V)

    return call


def run(quick: bool = False) -> list[dict]:
    import formation
    from robot_models.double_integrator import DoubleIntegrator

    rows = []
    repeat = 300 if quick else 5000
    warmup = 20 if quick else 200
    sizes = (6, 100) if quick else SIZES
    for N in sizes:
        ctrl, samples = _states(N, 50 if quick else 200, seed=N)
        case = f"N={N}"
        group = "formation controller"
        stats = measure(_cycle(ctrl, samples), repeat=repeat, warmup=warmup)
        rows.append(row(group, case, "controller(P, V)", stats, target_us=TARGETS_US.get(N)))
        if quick:
            continue
        stats = measure(_cycle(ctrl.evaluate, samples), repeat=repeat, warmup=warmup)
        rows.append(row(group, case, "controller.evaluate (U + errors)", stats))
        stats = measure(_cycle(ctrl.errors, samples), repeat=repeat, warmup=warmup)
        rows.append(row(group, case, "controller.errors", stats))
        shape = ctrl.shape
        stats = measure(
            _cycle(lambda P, V, shape=shape: formation.variables(P, V, shape), samples),
            repeat=repeat,
            warmup=warmup,
        )
        rows.append(row(group, case, "formation.variables", stats))
        sim = DoubleIntegrator(samples[0][0])
        U = ctrl(*samples[0])
        stats = measure(lambda sim=sim, U=U: sim.step(U, 1e-6), repeat=repeat, warmup=warmup)
        rows.append(row(group, case, "DoubleIntegrator.step (zoh)", stats))
    return rows


if __name__ == "__main__":  # pragma: no cover
    from benchmarks.run import format_table

    print(format_table(run()))
