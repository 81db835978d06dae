"""Every selectable QP solver against daqp on a recorded corpus of safety-filter QPs (issue 13).

The fixture ``data/qp_corpus.npz`` holds QPs recorded from real runs (the issue-10 conflict
scenarios, the bench ring N = 6–200, Fig. 3) with the default filter form and the legacy
``exact``/``sampled`` forms, exactly as the filter hands them to its solver::

    minimize ½ xᵀPx + qᵀx   subject to   G x ≤ h,   A x = b (empty),   lb ≤ x ≤ ub.

It is written by (see that script's docstring for the sources and the selection)::

    python tools/record_qp_corpus.py

Each problem's label was established there without the solvers under test and is re-checked
here from the stored certificates: ``inactive`` (the box minimizer ``clip(-q/diag P, lb, ub)``
satisfies every row, so it is the solution), ``active`` (it violates a row by > 1e-7 and a
stored LP point satisfies every row to 1e-9) and ``infeasible`` (a stored Farkas vector
``y ≥ 0`` with ``min_box (Gᵀy)ᵀx > hᵀy``).

Metric.  The reference is daqp (the exact dual active-set solution) with its primal and dual
tolerances at 1e-12, itself checked as a KKT point with its own multipliers (stationarity,
signs, complementarity and feasibility to 1e-9).  A solver, called through the filter's own
interface ``QPSolver(name)`` with the filter's default options, agrees on a feasible problem
when ``‖x - x_ref‖∞ ≤ 1e-6`` and ``|f(x) - f(x_ref)| ≤ 1e-6 (1 + |f(x_ref)|)`` with
``f(x) = ½ xᵀPx + qᵀx``; on an infeasible problem it must return no solution, and piqp (the
solver with an infeasibility verdict, which the relaxation policy relies on) must give it
(status ``"infeasible"``).  Solvers whose package is not installed are skipped.  The
(solver, problem) pairs where a solver with its default options misses 1e-6 would be listed in
``KNOWN_GAPS`` with the cause (strict xfail); there are none.  piqp, osqp, cvxopt and quadprog
reach 1e-6 through the KKT polish of ``formation.safety.qp_polish`` (tested there on its own,
and here with the polish off, to show it is what closes the gap).  proxqp is withdrawn
(``formation.safety.solvers.WITHDRAWN``): selecting it raises with the reason.  The pairs that
take seconds each (the N ≥ 100 stopping-ball QPs for every solver but daqp) are marked
``slow``: ``pytest tests/formation/safety/test_safety_qp_corpus.py -m slow`` runs them.
"""

from __future__ import annotations

import functools
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
from scipy import sparse

from formation.safety import solvers

DATA = Path(__file__).with_name("data") / "qp_corpus.npz"
TOL = 1e-6
#: the packages each selectable solver needs
PACKAGES = {
    "piqp": ("piqp",),
    "daqp": ("daqp",),
    "quadprog": ("qpsolvers", "quadprog"),
    "osqp": ("qpsolvers", "osqp"),
    "cvxopt": ("cvxopt",),
}
#: solvers that tell "infeasible" apart from "failed" (the relaxation policy relies on it)
DETECTS_INFEASIBILITY = ("piqp",)
REFERENCE_OPTIONS = {"primal_tol": 1e-12, "dual_tol": 1e-12}

#: (solver, problem) pairs where the solver with the filter's default options misses the 1e-6
#: agreement on this corpus, with the measured cause (strict xfail: a fix shows up as XPASS).
#: ``python tools/record_qp_corpus.py --report`` prints the pairs.  None since the KKT polish
#: (formation.safety.qp_polish) and the solver settings of formation.safety.solvers: before them
#: piqp missed 47 and cvxopt 48 (interior point on degenerate bounds, up to 3.6e-3), cvxopt 1
#: more (status "unknown" without iterative refinement), osqp 3 (max_iter 200,000 at eps 1e-10)
#: and quadprog 1 (p000, "constraints are inconsistent" on the unscaled relaxation QP, P's
#: diagonal 1 to 1e8).
KNOWN_GAPS: dict[str, tuple[str, frozenset[str]]] = {}


@functools.lru_cache(maxsize=1)
def _corpus() -> tuple[dict, dict]:
    with np.load(DATA, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    return {m["key"]: m for m in meta}, arrays


def _keys() -> list[str]:
    if not DATA.exists():  # pragma: no cover - the fixture is committed
        return []
    return list(_corpus()[0])


@functools.cache
def _problem(key: str) -> dict:
    meta, arr = _corpus()
    m = meta[key]

    def part(name):
        a, b = m[name + "@"]
        return arr[name][a:b]

    n, rows = m["n_vars"], m["n_rows"]
    mats = {}
    for name, shape in (("P", (n, n)), ("G", (rows, n))):
        data, idx, ptr = part(name + "_data"), part(name + "_indices"), part(name + "_indptr")
        mats[name] = sparse.csr_array((data, idx, ptr), shape=shape).toarray()
    return {
        **m,
        "P": mats["P"],
        "q": part("q"),
        "G": mats["G"],
        "h": part("h"),
        "A": np.zeros((m["n_eq"], n)),
        "b": np.zeros(m["n_eq"]),
        "lb": part("lb"),
        "ub": part("ub"),
        "x_point": part("x_point"),
        "farkas_y": part("farkas_y"),
    }


def _args(p: dict) -> tuple:
    return p["P"], p["q"], p["G"], p["h"], p["lb"], p["ub"]


def _objective(p: dict, x: np.ndarray) -> float:
    return float(0.5 * x @ p["P"] @ x + p["q"] @ x)


@functools.cache
def _reference(key: str) -> tuple:
    """daqp at tolerances 1e-12: ``(x, exitflag, lam)`` on the filter's arrays."""
    from ctypes import c_int

    import daqp

    p = _problem(key)
    n, m = p["q"].shape[0], p["h"].shape[0]
    bu = np.concatenate([p["ub"], p["h"]])
    bl = np.concatenate([p["lb"], np.full(m, -1e30)])
    A = p["G"] if m else np.zeros((0, n))
    x, _f, flag, info = daqp.solve(
        p["P"], p["q"], A, bu, bl, np.zeros(n + m, dtype=c_int), **REFERENCE_OPTIONS
    )
    return np.array(x), int(flag), np.array(info["lam"])


def _installed(name: str) -> bool:
    return all(importlib.util.find_spec(pkg) is not None for pkg in PACKAGES[name])


# ------------------------------------------------------------------------------ the corpus
def test_qp_corpus_covers_sizes_forms_kinds_and_sources():
    """The fixture spans N = 6–200, the three kinds, the default and legacy forms and every
    source, and stays small."""
    meta, _ = _corpus()
    rows = list(meta.values())
    assert DATA.stat().st_size < 400 * 1024
    sizes = {m["N"] for m in rows}
    assert {6, 20, 50, 100, 200} <= sizes
    assert {m["kind"] for m in rows} == {"inactive", "active", "infeasible"}
    assert {m["form"] for m in rows} == {"backup", "exact", "sampled"}
    sources = {m["source"].split(":")[0] for m in rows}
    assert sources == {"scenario", "bench", "fig3"}
    for kind in ("inactive", "active", "infeasible"):
        # each kind at a large size too, and from more than one form
        assert max(m["N"] for m in rows if m["kind"] == kind) >= 50, kind
        assert len({m["form"] for m in rows if m["kind"] == kind}) >= 2, kind
    assert all(m["n_eq"] == 0 for m in rows)  # the filter has no equality rows


@pytest.mark.parametrize("key", _keys())
def test_qp_corpus_label_is_certified(key):
    """Each label holds, checked from the stored point or Farkas vector (no QP solver)."""
    p = _problem(key)
    P, q, G, h, lb, ub = _args(p)
    d = np.diag(P)
    assert np.array_equal(P, np.diag(d)) and np.all(d > 0)
    assert np.all(lb <= ub) and np.all(np.isfinite(lb))
    x0 = np.clip(-q / d, lb, ub)
    viol0 = float(np.max(G @ x0 - h))
    if p["kind"] == "inactive":
        assert viol0 <= 0.0
        assert np.array_equal(p["x_point"], x0)
    elif p["kind"] == "active":
        assert viol0 > 1e-7  # so at least one row binds at the solution
        x = p["x_point"]
        assert np.all(x >= lb) and np.all(x <= ub)
        assert float(np.max(G @ x - h)) <= 1e-9
    else:
        y = p["farkas_y"]
        assert np.all(y >= 0.0) and y.sum() > 0.0
        c = G.T @ y
        assert np.all(np.isfinite(np.where(c > 0, lb, 0.0)))
        assert np.all(np.isfinite(np.where(c < 0, ub, 0.0)))
        lo = np.where(c > 0, c * lb, np.where(c < 0, c * ub, 0.0))
        gap = lo.sum() - h @ y  # > 0: y ᵀ G x ≤ yᵀh fails for every x in the box
        assert gap > 1e-9 * (np.abs(lo).sum() + np.abs(h) @ y)


@pytest.mark.parametrize("key", _keys())
def test_qp_corpus_reference_is_a_kkt_point(key):
    """The daqp reference (tolerances 1e-12) is optimal: feasible and a KKT point with its own
    multipliers (λ ≥ 0 on upper, ≤ 0 on lower bounds, zero off the active constraints), or it
    reports an infeasible problem infeasible (exit flag -1)."""
    p = _problem(key)
    x, flag, lam = _reference(key)
    if p["kind"] == "infeasible":
        assert flag == -1
        return
    assert flag == 1
    P, q, G, h, lb, ub = _args(p)
    n = q.shape[0]
    M = np.vstack([np.eye(n), G])
    upper, lower = np.concatenate([ub, h]), np.concatenate([lb, np.full(h.shape[0], -np.inf)])
    s = M @ x
    assert np.all(s <= upper + 1e-9) and np.all(s >= lower - 1e-9)
    grad = P @ x + q
    assert np.max(np.abs(grad + M.T @ lam)) <= 1e-9 * (1.0 + np.abs(grad).max())
    fu, fl = np.isfinite(upper), np.isfinite(lower)
    at_upper = np.zeros_like(fu)
    at_upper[fu] = s[fu] >= upper[fu] - 1e-9 * (1.0 + np.abs(upper[fu]))
    at_lower = np.zeros_like(fl)
    at_lower[fl] = s[fl] <= lower[fl] + 1e-9 * (1.0 + np.abs(lower[fl]))
    assert np.all((lam <= 1e-12) | at_upper)
    assert np.all((lam >= -1e-12) | at_lower)


# ------------------------------------------------------------------------------ agreement
def _slow(solver: str, key: str) -> bool:
    """The large stopping-ball QPs (N ≥ 100, > 200 rows): quadprog and cvxopt take up to
    seconds on each."""
    m = _corpus()[0][key]
    return m["N"] >= 100 and m["n_rows"] > 200 and solver != "daqp"


def _cases():
    keys = _keys()
    return [
        pytest.param(solver, key, marks=pytest.mark.slow) if _slow(solver, key) else (solver, key)
        for solver in solvers.SOLVERS
        for key in keys
    ]


@pytest.mark.filterwarnings("ignore:OSQP exited with status:UserWarning")  # its verdict
@pytest.mark.parametrize(("solver", "key"), _cases())
def test_qp_corpus_solver_agrees_with_daqp(solver, key, request):
    """The solver as the filter configures it (``QPSolver(name)``, default options)."""
    gap = KNOWN_GAPS.get(solver)
    if gap is not None and key in gap[1]:
        request.applymarker(pytest.mark.xfail(reason=f"{solver}: {gap[0]}", strict=True))
    if not _installed(solver):
        pytest.skip(f"solver {solver!r} needs {', '.join(PACKAGES[solver])}, not installed")
    p = _problem(key)
    x, status = solvers.QPSolver(solver)(*_args(p))
    where = f"{p['source']} N={p['N']} {p['form']} {p['site']} ({p['kind']})"
    if p["kind"] == "infeasible":
        assert x is None, f"{solver} returned a solution of an infeasible QP: {where}"
        if solver in DETECTS_INFEASIBILITY:
            assert status == "infeasible", f"{solver}: status {status!r}, {where}"
        return
    assert x is not None, f"{solver} found no solution ({status!r}) of a feasible QP: {where}"
    ref, flag, _ = _reference(key)
    assert flag == 1
    dx = float(np.max(np.abs(x - ref)))
    df = abs(_objective(p, x) - _objective(p, ref))
    assert dx <= TOL, f"{solver}: ‖x - x_daqp‖∞ = {dx:.3g} on {where}"
    assert df <= TOL * (1.0 + abs(_objective(p, ref))), f"{solver}: |Δf| = {df:.3g} on {where}"


def test_qp_corpus_polish_is_what_closes_the_interior_point_gap():
    """With the KKT polish off, piqp (an interior point) misses 1e-6 on many feasible corpus
    QPs (47 at the last count; the fast ones are checked here); polished, every miss goes
    (the agreement test above), and from piqp's raw answer the polish lands on daqp's."""
    pytest.importorskip("piqp")
    from formation.safety.qp_polish import polish

    raw = solvers.QPSolver("piqp", {"kkt_polish": False})
    misses = 0
    for key in _keys():
        p = _problem(key)
        if p["kind"] == "infeasible" or _slow("piqp", key):
            continue
        x, status = raw(*_args(p))
        assert status == "optimal", key
        ref = _reference(key)[0]
        if np.max(np.abs(x - ref)) > TOL:
            misses += 1
            xp = polish(*_args(p), x)
            assert xp is not None and np.max(np.abs(xp - ref)) <= 1e-10, key
    assert misses >= 30


def test_qp_corpus_proxqp_is_withdrawn_with_the_reason():
    """Selecting proxqp raises a ConfigError naming the value, the reason and the choices."""
    from formation.errors import ConfigError, HarnessError
    from formation.safety import SafetyFilter

    assert "proxqp" not in solvers.SOLVERS
    for make in (lambda: SafetyFilter(solver="proxqp"), lambda: solvers.QPSolver("proxqp")):
        with pytest.raises(ConfigError, match=r"solver 'proxqp' is no longer selectable") as ei:
            make()
        msg = str(ei.value)
        assert isinstance(ei.value, HarnessError) and isinstance(ei.value, ValueError)
        assert "max_iter" in msg and "'piqp', 'daqp'" in msg and "callable" in msg
    # other unknown names keep the plain choice error
    with pytest.raises(ValueError, match=r"solver must be one of .*got 'proxq'"):
        SafetyFilter(solver="proxq")
