"""Record a corpus of safety-filter QPs from real runs as a solver-independent test fixture.

Command (from the repository root; ~2 min on a 2-core machine)::

    python tools/record_qp_corpus.py            # writes tests/formation/safety/data/qp_corpus.npz
    python tools/record_qp_corpus.py --out X.npz --report   # elsewhere, with a per-solver table

Every QP the filter hands to its solver is captured by wrapping
``formation.safety.solvers.QPSolver.__call__`` for the duration of the recording (no hook in the
filter), together with the QPs ``SafetyFilter.build`` forms but does not send to a solver
because the nominal input already satisfies every candidate row (``site="build"``: the QP the
solver would get, ``P``, ``q``, the candidate rows of ``problem.dense_rows`` and their ``h``, the
box).  Sources:

- ``scenario:<kind>``: the issue-10 conflict scenarios of ``tests/formation/safety/_scenarios.py``
  (six robots swapping through the centre, with a static or a moving obstacle; random goals in
  the arena, N = 20 and 50), each with the default form (``cbf_form="backup"``, daqp) and the
  legacy ``"exact"`` (piqp) and ``"sampled"`` (piqp, Δt = 0.01 s) forms;
- ``bench:ring``: the ring of ``benchmarks/bench_safety.py`` (robots 0.25 m apart dragged at
  0.3 m/s towards a static obstacle while a second one crosses, overstretch and virtual-agent
  rows), N = 6, 20, 50, 100, 200, for 40 closed-loop steps from the bench state;
  ``bench:conflict``: its mid-run conflict states (swap N = 6, random goals N = 50);
- ``fig3``: ``harness run fig3-obstacles-v1`` (N = 4), the first 50 s (both obstacles met),
  default form and the exact form.

Each problem is stored as the filter hands it over: ``minimize ½ xᵀPx + qᵀx`` subject to
``G x ≤ h``, ``A x = b`` (always empty here), ``lb ≤ x ≤ ub`` (``ub`` may hold ``inf`` for the
relaxation's slacks), ``P`` and ``G`` as CSR arrays.  Labels are established here without any
of the solvers under test:

- ``inactive``: ``P`` is diagonal, so the minimizer over the box alone is
  ``x₀ = clip(-q / diag P, lb, ub)``; it satisfies every row (``max(G x₀ - h) ≤ 0``), hence it
  is the solution;
- ``active``: ``x₀`` violates a row by more than 1e-7 (so some row binds at the solution), and a
  point ``x_f`` found by the LP ``max t s.t. G x + t ≤ h, lb ≤ x ≤ ub`` (scipy HiGHS) satisfies
  every row to 1e-9 (checked numerically after clipping to the box);
- ``infeasible``: a Farkas certificate ``y ≥ 0`` (LP, HiGHS) with
  ``min_{lb ≤ x ≤ ub} (Gᵀy)ᵀx > hᵀy``, i.e. no box point satisfies ``y ᵀ G x ≤ yᵀh``, checked
  numerically with a margin of at least 1e-9 relative to the certificate's scale.

Problems that are neither (LP margin within ±1e-7 of zero) are dropped as ambiguous.  ``x₀``,
``x_f`` and ``y`` are stored so the test re-checks every label.  The selection keeps up to two
problems per (source, N, form, kind, relaxation QP or not), spread over the run; ``--hunt`` adds
the first further problem of a bucket on which a selectable solver misses the test's 1e-6
agreement (off by default: the committed fixture was written without it).  ``--report`` prints,
per solver, the worst ``‖x - x_ref‖∞`` and the problems missing 1e-6 (the test's
``KNOWN_GAPS``), with ``x_ref`` from daqp at tolerances 1e-12 as in the test, with the filter's
solver settings and again with the KKT polish off (``kkt_polish=False``: the solvers' own
accuracy).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np
from scipy import sparse
from scipy.optimize import linprog

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from formation.safety import SafetyFilter, solvers  # noqa: E402

DEFAULT_OUT = ROOT / "tests" / "formation" / "safety" / "data" / "qp_corpus.npz"
#: A feasible point must satisfy every row to this [same units as h].
FEAS_TOL = 1e-9
#: LP margins closer than this to zero are ambiguous (neither label is kept).
AMBIGUOUS = 1e-7
#: problems kept per (source, N, form, kind) bucket, spread over the run.
PER_BUCKET = 2


# ---------------------------------------------------------------------------- capture
class Recorder:
    """Collects QPs while installed (``with Recorder() as rec``); ``rec.context`` labels them."""

    def __init__(self) -> None:
        self.items: list[dict] = []
        self.context: dict = {}
        self._seen: set = set()
        self._orig_call = None
        self._orig_build = None

    def add(self, P, q, G, h, lb, ub, site, status):
        key = (q.tobytes(), np.asarray(h).tobytes(), np.asarray(G).tobytes(), lb.tobytes())
        if key in self._seen:
            return
        self._seen.add(key)
        self.items.append(
            {
                **self.context,
                "site": site,
                "recorded_status": status,
                "P": sparse.csr_array(np.asarray(P, dtype=float)),
                "q": np.array(q, dtype=float),
                "G": sparse.csr_array(np.asarray(G, dtype=float).reshape(-1, q.shape[0])),
                "h": np.array(h, dtype=float),
                "lb": np.array(lb, dtype=float),
                "ub": np.array(ub, dtype=float),
                "seq": len(self.items),
            }
        )

    def __enter__(self):
        rec = self
        orig_call = solvers.QPSolver.__call__
        orig_build = SafetyFilter.build

        def call(self_, P, q, G, h, lb, ub):
            out = orig_call(self_, P, q, G, h, lb, ub)
            caller = sys._getframe(1).f_code.co_name
            site = {"_solve_rows": "solve", "_qp": "cut"}.get(caller, caller)
            if site == "solve" and np.isinf(ub).any():
                site = "relax"  # slack variables, unbounded above
            rec.add(P, q, G, h, lb, ub, site, out[1])
            return out

        def build(self_, *args, **kwargs):
            problem = orig_build(self_, *args, **kwargs)
            idx = np.flatnonzero(problem.candidate)
            if idx.size:
                uf = -problem.q
                N = problem.n_robots
                lhs = problem.lhs(uf.reshape(N, 2).T, idx)
                inside = np.all(uf >= problem.lb) and np.all(uf <= problem.ub)
                if inside and np.all(lhs <= problem.h[idx]):  # the filter's own short cut
                    G = problem.dense_rows(idx)
                    rec.add(
                        problem.P, problem.q, G, problem.h[idx], problem.lb, problem.ub,
                        "build", "not sent (nominal)",
                    )  # fmt: skip
            return problem

        self._orig_call, self._orig_build = orig_call, orig_build
        solvers.QPSolver.__call__ = call
        SafetyFilter.build = build
        return self

    def __exit__(self, *exc):
        solvers.QPSolver.__call__ = self._orig_call
        SafetyFilter.build = self._orig_build
        return False


def _load_module(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


FORMS = {
    "backup": {},
    "exact": {"cbf_form": "exact"},
    "sampled": {"cbf_form": "sampled", "sample_time": 0.01},
}


def record_scenarios(rec: Recorder, quick: bool) -> None:
    S = _load_module(ROOT / "tests" / "formation" / "safety" / "_scenarios.py", "_qp_scenarios")
    runs = [("swap", 6, 500, False), ("swap_static", 6, 500, False), ("swap_moving", 6, 500, False)]
    runs += [("random", 20, 300, False), ("random", 50, 150, False)]
    # σ = 2 mm measurement noise (semi-implicit Euler, as the noise tests): robots resting on a
    # barrier are pushed across it, where the continuous forms' QP becomes infeasible
    runs += [("swap_static", 6, 500, True), ("random", 20, 300, True), ("random", 50, 150, True)]
    if quick:
        runs = [("swap_static", 6, 200, False), ("random", 20, 80, True)]
    for kind, n, steps, noise in runs:
        for form, opts in FORMS.items():
            if n >= 50 and form == "sampled" and not noise:
                continue  # the exact form covers the legacy rows at N = 50
            name = f"scenario:{kind}" + (" noise" if noise else "")
            rec.context = {"source": name, "N": n, "form": form}
            t0 = time.perf_counter()
            integrator = "euler" if noise else "zoh"
            S.run(kind, n=n, steps=steps, integrator=integrator, noise=noise, **opts)
            print(f"  {name} N={n} {form}: {time.perf_counter() - t0:.1f} s", flush=True)


def record_bench(rec: Recorder, quick: bool) -> None:
    B = _load_module(ROOT / "benchmarks" / "bench_safety.py", "_qp_bench_safety")
    sizes = (6, 20, 50, 100, 200) if not quick else (6, 50)
    steps = 40 if not quick else 10
    dt = 0.01
    for N in sizes:
        P0, V0, U, obstacles, options = B._scene(N)
        for form, opts in FORMS.items():
            rec.context = {"source": "bench:ring", "N": N, "form": form}
            extra = dict(opts)
            if form != "backup":
                extra.update(solver="piqp", on_infeasible="relax")
            f = SafetyFilter(**{**options, **extra})
            P, V = P0.copy(), V0.copy()
            t0 = time.perf_counter()
            for k in range(steps):
                # the static obstacle stays; the crossing one moves at its 0.3 m/s
                obs = [obstacles[0], type(obstacles[1])(
                    (0.0, obstacles[1].center[1] + 0.3 * k * dt), (0.0, 0.3), 0.16
                )]  # fmt: skip
                u = f.filter(P, V, U, obs).u
                P, V = P + V * dt + 0.5 * u * dt * dt, V + u * dt
            print(f"  bench ring N={N} {form}: {time.perf_counter() - t0:.1f} s", flush=True)
    for N in (6, 50) if not quick else (6,):
        Pc, Vc, Uc, oc = B._conflict_state(N)
        for form, opts in FORMS.items():
            rec.context = {"source": "bench:conflict", "N": N, "form": form}
            SafetyFilter(**oc, **opts).filter(Pc, Vc, Uc)


def record_fig3(rec: Recorder, quick: bool) -> None:
    from experiments.runner import run_experiment

    duration = 50.0 if not quick else 15.0
    variants = {
        "backup": [],
        "exact": [
            "safety.options.cbf_form=exact",
            "safety.options.solver=piqp",
            "safety.options.on_infeasible=relax",
        ],
    }
    for form, over in variants.items():
        rec.context = {"source": "fig3", "N": 4, "form": form}
        t0 = time.perf_counter()
        run_experiment("fig3-obstacles-v1", overrides=[f"duration_s={duration}", *over])
        print(f"  fig3 {form}: {time.perf_counter() - t0:.1f} s", flush=True)


# ---------------------------------------------------------------------------- labels
def box_minimizer(item) -> np.ndarray | None:
    P = item["P"].toarray()
    d = np.diag(P)
    if np.any(P - np.diag(d)) or np.any(d <= 0):
        return None
    return np.clip(-item["q"] / d, item["lb"], item["ub"])


def feasible_point(G, h, lb, ub) -> tuple[float, np.ndarray | None]:
    """LP ``max t s.t. G x + t ≤ h, lb ≤ x ≤ ub, t ≤ 1``: the margin t* and the point."""
    m, n = G.shape
    c = np.zeros(n + 1)
    c[-1] = -1.0
    A = sparse.hstack([sparse.csr_matrix(G), sparse.csr_matrix(np.ones((m, 1)))]).tocsr()
    bounds = [(float(a), None if np.isinf(b) else float(b)) for a, b in zip(lb, ub)]
    bounds.append((None, 1.0))
    res = linprog(c, A_ub=A, b_ub=h, bounds=bounds, method="highs")
    if res.status != 0:
        return -np.inf, None
    x = np.clip(res.x[:n], lb, ub)
    return float(-res.fun), x


def farkas(G, h, lb, ub) -> np.ndarray | None:
    """LP for ``y ≥ 0, Σy = 1`` minimizing ``hᵀy - min_box (Gᵀy)ᵀx``; returns y or None."""
    m, n = G.shape
    fu = np.isfinite(ub)
    fl = np.isfinite(lb)
    # variables: y (m), zu (n, finite ub), zl (n, finite lb); Gᵀy + zu - zl = 0
    nu, nl = int(fu.sum()), int(fl.sum())
    Eu = sparse.eye(n, format="csr")[:, np.flatnonzero(fu)]
    El = sparse.eye(n, format="csr")[:, np.flatnonzero(fl)]
    Aeq = sparse.vstack(
        [
            sparse.hstack([sparse.csr_matrix(G).T, Eu, -El]),
            sparse.hstack(
                [
                    sparse.csr_matrix(np.ones((1, m))),
                    sparse.csr_matrix((1, nu)),
                    sparse.csr_matrix((1, nl)),
                ]
            ),
        ]
    ).tocsr()
    beq = np.zeros(n + 1)
    beq[-1] = 1.0
    c = np.concatenate([h, ub[fu], -lb[fl]])
    res = linprog(c, A_eq=Aeq, b_eq=beq, bounds=(0, None), method="highs")
    if res.status != 0 or res.fun >= 0:
        return None
    return np.maximum(res.x[:m], 0.0)


def farkas_gap(G, h, lb, ub, y) -> tuple[float, float]:
    """``min_box (Gᵀy)ᵀx - hᵀy`` (> 0 proves infeasibility) and the scale it is compared to."""
    c = G.T @ y
    lo = np.where(c > 0, c * lb, c * ub)
    lo = np.where(c == 0, 0.0, lo)
    gap = float(lo.sum() - h @ y)
    scale = float(np.abs(lo).sum() + np.abs(h) @ y)
    return gap, scale


def label(item) -> dict | None:
    G, h, lb, ub = item["G"].toarray(), item["h"], item["lb"], item["ub"]
    x0 = box_minimizer(item)
    if x0 is None:
        return None
    viol0 = float(np.max(G @ x0 - h)) if h.size else -np.inf
    if viol0 <= 0.0:
        return {
            "kind": "inactive",
            "how": f"box minimizer clip(-q/diag P) satisfies every row (max(G x0 - h) = "
            f"{viol0:.3g})",
            "x_point": x0,
        }
    if viol0 <= AMBIGUOUS:
        return None
    t, x = feasible_point(G, h, lb, ub)
    if x is not None and t > AMBIGUOUS:
        viol = float(np.max(G @ x - h))
        if viol <= FEAS_TOL and np.all(x >= lb) and np.all(x <= ub):
            return {
                "kind": "active",
                "how": (
                    f"box minimizer violates a row by {viol0:.3g}; LP (HiGHS) point with margin "
                    f"{t:.3g}, max(G x_f - h) = {viol:.3g}, in the box"
                ),
                "x_point": x,
            }
        return None
    if t > -AMBIGUOUS:
        return None
    y = farkas(G, h, lb, ub)
    if y is None:
        return None
    gap, scale = farkas_gap(G, h, lb, ub, y)
    if gap <= max(1e-9 * scale, 1e-12):
        return None
    return {
        "kind": "infeasible",
        "how": (
            f"LP (HiGHS) margin {t:.3g}; Farkas y >= 0 ({int((y > 0).sum())} rows): "
            f"min_box (G^T y)^T x - h^T y = {gap:.3g} (scale {scale:.3g})"
        ),
        "y": y,
    }


# ---------------------------------------------------------------------------- solver check
def solve_all(item, polish: bool | None = None) -> dict[str, tuple]:
    """Each selectable solver's answer through the filter's solver interface (``polish``:
    force the KKT polish on or off; None: the filter's default per solver)."""
    out = {}
    args = (item["P"].toarray(), item["q"], item["G"].toarray(), item["h"], item["lb"], item["ub"])
    opts = {} if polish is None else {"kkt_polish": polish}
    for name in solvers.SOLVERS:
        try:
            x, status = solvers.QPSolver(name, opts)(*args)
        except Exception as exc:  # not installed, or the solver's own error
            x, status = None, f"error: {type(exc).__name__}: {exc}"
        out[name] = (x, status)
    return out


def reference(item) -> np.ndarray | None:
    """daqp at primal/dual tolerances 1e-12 (the test's reference)."""
    x, _status = solvers.QPSolver("daqp", {"primal_tol": 1e-12, "dual_tol": 1e-12})(
        item["P"].toarray(), item["q"], item["G"].toarray(), item["h"], item["lb"], item["ub"]
    )
    return x


def disagreement(item, lab, answers) -> dict[str, float | str]:
    """Per solver: max |x - x_ref| (feasible) or a note (wrong infeasibility verdict)."""
    ref = reference(item)
    res = {}
    for name, (x, status) in answers.items():
        if lab["kind"] == "infeasible":
            res[name] = 0.0 if x is None else "solved an infeasible QP"
        elif x is None:
            res[name] = f"no solution ({status})"
        elif ref is None:
            res[name] = "reference daqp: no solution"
        else:
            res[name] = float(np.max(np.abs(x - ref)))
    return res


# ---------------------------------------------------------------------------- select / save
def select(items: list[dict], hunt: bool) -> list[dict]:
    buckets: dict[tuple, list[dict]] = {}
    for it in items:
        x0 = box_minimizer(it)
        if x0 is None:
            continue
        G = it["G"]
        viol0 = float(np.max(G @ x0 - it["h"])) if it["h"].size else -np.inf
        guess = (
            "inactive"
            if viol0 <= 0
            else ("infeasible?" if it["recorded_status"] not in ("optimal",) else "active")
        )
        it["guess"] = guess
        key = (it["source"], it["N"], it["form"], guess, it["site"] == "relax")
        buckets.setdefault(key, []).append(it)
    chosen: list[dict] = []
    counts: dict[tuple, int] = {}
    for key, group in sorted(buckets.items(), key=lambda kv: str(kv[0])):
        picks = np.unique(np.linspace(0, len(group) - 1, min(len(group), 6)).round().astype(int))
        kept = 0
        hunted = False
        for p in picks:
            it = group[p]
            lab = label(it)
            if lab is None:
                continue
            it.update(lab)
            bkey = (it["source"], it["N"], it["form"], it["kind"], it["site"] == "relax")
            if counts.get(bkey, 0) < PER_BUCKET:
                chosen.append(it)
                counts[bkey] = counts.get(bkey, 0) + 1
                kept += 1
                continue
            if hunt and not hunted:
                d = disagreement(it, lab, solve_all(it))
                bad = {k: v for k, v in d.items() if isinstance(v, str) or v > 1e-6}
                if bad:
                    it["hunted"] = bad
                    chosen.append(it)
                    hunted = True
        print(f"  bucket {key}: {len(group)} recorded, {kept} kept", flush=True)
    return chosen


def save(chosen: list[dict], out: Path) -> None:
    """One concatenated array per field (few zip members keep the file small); ``meta`` (JSON)
    gives each problem's slices: ``x`` ``[v0, v0 + n)`` into q/lb/ub/x_point, ``r`` ``[r0, r0 +
    m)`` into h/farkas_y, and the CSR parts of P and G (``indptr`` relative to the problem)."""
    fields: dict[str, list[np.ndarray]] = {
        k: []
        for k in (
            "q", "lb", "ub", "x_point", "h", "farkas_y", "P_data", "P_indices", "P_indptr",
            "G_data", "G_indices", "G_indptr",
        )
    }  # fmt: skip
    meta = []
    sizes = dict.fromkeys(fields, 0)
    for k, it in enumerate(chosen):
        n, m = it["q"].shape[0], it["h"].shape[0]
        entry = {
            "key": f"p{k:03d}",
            "source": it["source"],
            "N": int(it["N"]),
            "form": it["form"],
            "site": it["site"],
            "kind": it["kind"],
            "how": it["how"],
            "recorded_status": it["recorded_status"],
            "n_vars": int(n),
            "n_rows": int(m),
            "n_eq": 0,
        }
        if "hunted" in it:
            entry["hunted"] = it["hunted"]
        parts = {
            "q": it["q"],
            "lb": it["lb"],
            "ub": it["ub"],
            "x_point": it["x_point"] if it["kind"] != "infeasible" else np.full(n, np.nan),
            "h": it["h"],
            "farkas_y": it["y"] if it["kind"] == "infeasible" else np.full(m, np.nan),
        }
        for name in ("P", "G"):
            mat = it[name]
            parts[name + "_data"] = mat.data
            parts[name + "_indices"] = mat.indices.astype(np.int32)
            parts[name + "_indptr"] = mat.indptr.astype(np.int32)
        for name, arr in parts.items():
            entry[f"{name}@"] = [sizes[name], sizes[name] + arr.shape[0]]
            sizes[name] += arr.shape[0]
            fields[name].append(arr)
        meta.append(entry)
    arrays = {name: np.concatenate(parts) for name, parts in fields.items()}
    arrays["meta"] = np.array(json.dumps(meta, separators=(",", ":")))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + f".tmp{os.getpid()}.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--quick", action="store_true", help="short runs (a smoke test)")
    ap.add_argument("--hunt", action="store_true", help="add problems a solver misses (slow)")
    ap.add_argument("--report", action="store_true", help="per-solver agreement table")
    ap.add_argument(
        "--cache", type=Path, default=None, help="pickle of the recorded QPs (reused if present)"
    )
    args = ap.parse_args(argv)
    if args.cache is not None and args.cache.exists():
        with open(args.cache, "rb") as fh:
            items = pickle.load(fh)
        print(f"{len(items)} recorded QPs from {args.cache}")
    else:
        rec = Recorder()
        t0 = time.perf_counter()
        with rec:
            record_scenarios(rec, args.quick)
            record_bench(rec, args.quick)
            record_fig3(rec, args.quick)
        items = rec.items
        print(f"recorded {len(items)} distinct QPs in {time.perf_counter() - t0:.0f} s")
        if args.cache is not None:
            with open(args.cache, "wb") as fh:
                pickle.dump(items, fh)
    chosen = select(items, hunt=args.hunt)
    save(chosen, args.out)
    kinds: dict[str, int] = {}
    for it in chosen:
        kinds[it["kind"]] = kinds.get(it["kind"], 0) + 1
    size = args.out.stat().st_size
    print(f"wrote {args.out} ({len(chosen)} problems {kinds}, {size / 1024:.0f} KiB)")
    if args.report:
        for polish, title in ((None, "filter defaults"), (False, "KKT polish off")):
            print(f"-- {title}")
            worst: dict[str, float] = {}
            misses: dict[str, list[str]] = {}
            for k, it in enumerate(chosen):
                for name, v in disagreement(it, it, solve_all(it, polish)).items():
                    if isinstance(v, str) or v > 1e-6:
                        misses.setdefault(name, []).append(f"p{k:03d}")
                    if not isinstance(v, str):
                        worst[name] = max(worst.get(name, 0.0), v)
            for name in solvers.SOLVERS:
                keys = misses.get(name, [])
                w = worst.get(name, 0.0)
                print(f"{name}: worst |x - x_ref| {w:.2g}, {len(keys)} miss 1e-6:")
                print("   ", " ".join(keys))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
