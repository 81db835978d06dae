"""What Fig. 1 must show: in each scenario only the commanded variable moves."""

import numpy as np
import pytest

from analysis.metrics import compute_metrics
from experiments.runner import run_experiment

ROUND_OFF = 1e-9


@pytest.fixture(scope="module")
def runs():
    out = {}
    for eid in ("fig1-shape-v1", "fig1-translation-v1", "fig1-scale-v1", "fig1-rotation-v1"):
        out[eid] = compute_metrics(run_experiment(eid).log)
    out["rotation-coupled"] = compute_metrics(
        run_experiment("fig1-rotation-v1", overrides=["coupled=true"]).log
    )
    return out


@pytest.mark.slow
@pytest.mark.parametrize("eid", ["fig1-shape-v1", "fig1-translation-v1", "fig1-scale-v1"])
def test_only_the_commanded_variable_moves(runs, eid):
    m = runs[eid]
    drifts = {k: v for k, v in m.items() if k.startswith("max_drift") and v is not None}
    assert len(drifts) == 3
    assert all(v < ROUND_OFF for v in drifts.values()), drifts


def test_rotation_drift_is_the_discrete_time_e_s_drift(runs):
    m = runs["fig1-rotation-v1"]
    assert m["max_drift_gamma"] < ROUND_OFF and m["max_drift_e_g_m"] < ROUND_OFF
    # semi-implicit Euler: negative, of order 1e-3 (paper: -2.3e-3 at 10 s; method-notes E.1)
    assert -3e-3 < m["e_s_min"] < -1e-3
    assert -2e-3 < m["e_s_at_10s"] < -5e-4


def test_commanded_variables_converge(runs):
    assert runs["fig1-translation-v1"]["e_g_final_m"] < 0.2 * np.hypot(1.5, 1.0)
    assert abs(runs["fig1-scale-v1"]["e_s_final"]) < 0.2 * 0.4
    assert abs(runs["fig1-rotation-v1"]["e_theta_final_rad"]) < 0.15 * 0.9 * np.pi


def test_coupled_law_drifts_clearly_more(runs):
    with_uu, without = runs["fig1-rotation-v1"], runs["rotation-coupled"]
    assert without["max_drift_e_s"] > 5 * with_uu["max_drift_e_s"]
    assert without["max_drift_e_s"] > 1e-2


@pytest.mark.slow
@pytest.mark.parametrize(("method", "sign"), [("euler", 1.0), ("semi_implicit", -1.0)])
def test_integrator_sets_the_sign_of_the_drift(method, sign):
    log = run_experiment("fig1-rotation-v1", overrides=[f"integrator={method}", "duration_s=3"]).log
    e_s = log["e_s"]
    extreme = e_s[np.argmax(np.abs(e_s))]
    assert np.sign(extreme) == sign and abs(extreme) > 1e-4


@pytest.mark.slow
def test_zoh_drift_is_much_smaller():
    def peak(method):
        over = [f"integrator={method}", "duration_s=3"]
        return np.max(np.abs(run_experiment("fig1-rotation-v1", overrides=over).log["e_s"]))

    assert peak("zoh") < 0.2 * peak("semi_implicit")


def test_continuous_time_rotation_has_no_e_s_drift():
    """The e_s drift is the discretisation's: an accurate ODE solution of the same start keeps
    e_s at zero (method-notes E.1), and the coupled law drifts even in continuous time."""
    from scipy.integrate import solve_ivp

    from experiments.config import load_config
    from experiments.registry import EXPERIMENTS
    from experiments.resolve import resolve_config
    from formation import FormationController, Gains

    cfg = resolve_config(load_config(EXPERIMENTS["fig1-rotation-v1"].config).data)
    P0 = np.array(cfg["initial"]["positions"])
    n = P0.shape[1]

    def peak_e_s(coupled):
        ctrl = FormationController(
            np.array(cfg["target"]["points"]), Gains.from_dict(cfg["gains"]), coupled=coupled
        )

        def rhs(_t, y):
            P, V = y[: 2 * n].reshape(2, n), y[2 * n :].reshape(2, n)
            return np.concatenate([V.ravel(), ctrl(P, V).ravel()])

        y0 = np.concatenate([P0.ravel(), np.zeros(2 * n)])
        sol = solve_ivp(
            rhs, (0, 5), y0, method="DOP853", rtol=1e-11, atol=1e-12, t_eval=np.linspace(0, 5, 51)
        )
        e_s = [ctrl.errors(y[: 2 * n].reshape(2, n), y[2 * n :].reshape(2, n)).e_s for y in sol.y.T]
        return np.max(np.abs(e_s))

    assert peak_e_s(False) < 1e-8
    assert peak_e_s(True) > 1e-2
