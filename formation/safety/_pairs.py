"""Fused evaluation of every pairwise braking barrier in one vectorized pass (private).

Each pair barrier (robot–robot, robot–obstacle, virtual agent–obstacle, overstretch) describes its
rows once per (N, M) as a :class:`PairSpec`: the first body is ``wa·x_a + wb·x_b`` (a robot, or a
virtual agent blending two robots, or for a robot pair ``p_i - p_j`` with ``wb = -1``), the second
``x_c`` (an obstacle centre or the origin).  The filter concatenates the specs and evaluates all
rows with one call of :func:`~formation.safety._braking.pair_terms` (or the sampled form).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from formation.errors import FormationError
from formation.safety._braking import _TINY, pair_terms, sampled_pair_rows
from formation.safety.problem import KINDS, BarrierRows

if TYPE_CHECKING:
    from formation.safety.obstacle import ObstacleSet

_SQRT2 = float(np.sqrt(2.0))


@dataclass(frozen=True)
class PairSpec:
    """k pair rows.  ``c`` indexes ``[robots | obstacles | origin]`` (origin = N + M).

    ``D = D0 + Dr·r_c`` [m] (``r_c`` the obstacle radius, 0 for robots); ``sign`` +1 for
    collision (keep ``d ≥ D``), -1 for overstretch (keep ``d ≤ D``); ``sensed`` marks rows that
    the sensing radius may drop.
    """

    kind: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    wa: np.ndarray
    wb: np.ndarray
    sign: np.ndarray
    D0: np.ndarray
    Dr: np.ndarray
    gain: np.ndarray
    other: np.ndarray
    nu: np.ndarray
    sensed: np.ndarray

    @staticmethod
    def make(kind, a, b, c, wa, wb, sign, D0, Dr, gain, other=None, nu=None, sensed=False):
        a = np.asarray(a, dtype=np.intp)
        k = a.shape[0]

        def vec(x, dtype=float):
            return np.full(k, x, dtype=dtype) if np.ndim(x) == 0 else np.asarray(x, dtype=dtype)

        return PairSpec(
            kind=np.full(k, kind, dtype=np.int8),
            a=a,
            b=vec(b, np.intp),
            c=vec(c, np.intp),
            wa=vec(wa),
            wb=vec(wb),
            sign=vec(sign),
            D0=vec(D0),
            Dr=vec(Dr),
            gain=vec(gain),
            other=vec(-1 if other is None else other, np.intp),
            nu=vec(np.nan if nu is None else nu),
            sensed=vec(sensed, bool),
        )

    @staticmethod
    def concat(specs: list[PairSpec]) -> PairSpec:
        names = PairSpec.__dataclass_fields__
        return PairSpec(**{n: np.concatenate([getattr(s, n) for s in specs]) for n in names})


def _coincident(spec: PairSpec, k: int, n_robots: int, what: str) -> str:
    """Message for pair ``k`` of ``spec`` at zero distance, naming its kind and bodies."""
    kind = KINDS[int(spec.kind[k])]
    a, b, c = int(spec.a[k]), int(spec.b[k]), int(spec.c[k])
    if kind in ("collision", "overstretch"):
        bodies = f"robots {a} and {b}"
    elif kind == "obstacle":
        bodies = f"robot {a} and obstacle {c - n_robots}"
    else:
        bodies = (
            f"the virtual agent at ν = {spec.nu[k]:.3g} on edge {a} → {b} and obstacle "
            f"{c - n_robots}"
        )
    return (
        f"{what}: {kind} barrier: {bodies} are at the same position (distance 0 m); the CBF "
        "needs a nonzero distance"
    )


#: robots from which sensed robot pairs are found with a k-d tree instead of all N(N-1)/2
_KDTREE_FROM = 64
_LUTS: dict[int, tuple] = {}


def _lut(spec: PairSpec, n_robots: int):
    """``(lut, other_rows)`` of a spec whose sensed rows are robot pairs ``p_a - p_b`` (cached
    per spec object): ``lut[i, j]`` (``i < j``) the sensed row of pair (i, j) or -1, and the
    rows that are not sensed.  None if a sensed row is of another shape."""
    hit = _LUTS.get(id(spec))
    if hit is not None and hit[0] is spec and hit[1] == n_robots:
        return hit[2], hit[3]
    rows = np.flatnonzero(spec.sensed)
    a, b = spec.a[rows], spec.b[rows]
    N = n_robots
    pairs_ok = (
        np.all(spec.wa[rows] == 1.0)
        and np.all(spec.wb[rows] == -1.0)
        and np.all(spec.c[rows] == spec.c.max())  # the origin (index N + M)
        and np.all(a < N)
        and np.all(b < N)
        and np.all(a != b)
    )
    if not pairs_ok:
        out = None
    else:
        lut = np.full((N, N), -1, dtype=np.intp)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        if np.unique(lo * N + hi).size != rows.size:
            out = None  # a pair with two sensed rows: keep the full evaluation
        else:
            lut[lo, hi] = rows
            out = (lut, np.flatnonzero(~spec.sensed))
    if len(_LUTS) > 32:
        _LUTS.clear()
    _LUTS[id(spec)] = (spec, n_robots, *(out if out is not None else (None, None)))
    return out


def _near_rows(spec: PairSpec, P: np.ndarray, radius: float) -> np.ndarray | None:
    """Rows of ``spec`` to evaluate when sensed pairs farther apart than ``radius`` are dropped:
    every row that is not sensed, and the sensed robot pairs a k-d tree finds within
    ``radius (1 + 1e-9) + 1e-12`` (``scipy.spatial.cKDTree.query_pairs``), in spec order.

    Conservative: ``query_pairs(r)`` returns every pair at Euclidean distance ``≤ r``, and the
    radius is widened by more than the rounding of a distance, so every pair that the exact test
    ``‖p_a - p_b‖² ≤ radius²`` (applied after) keeps is among them; the rows therefore are the
    same as with all N(N-1)/2 pairs evaluated.  None when the spec does not allow it."""
    info = _lut(spec, P.shape[1])
    if info is None:
        return None
    lut, other = info
    from scipy.spatial import cKDTree

    found = cKDTree(P.T).query_pairs(radius * (1.0 + 1e-9) + 1e-12, output_type="ndarray")
    if found.shape[0]:
        i, j = found[:, 0], found[:, 1]
        rows = lut[np.minimum(i, j), np.maximum(i, j)]
        rows = rows[rows >= 0]
    else:
        rows = np.zeros(0, dtype=np.intp)
    return np.sort(np.concatenate([other, rows]))


def evaluate(
    spec: PairSpec,
    P: np.ndarray,
    V: np.ndarray,
    brake: np.ndarray,
    box: np.ndarray,
    obs: ObstacleSet,
    exact: bool,
    dt: float | None,
    sensing_radius: float | None,
    what: str,
    obstacle_brake: np.ndarray | None = None,
    cache: bool = False,
    kernels=None,
) -> BarrierRows:
    """Rows of every pair in ``spec`` (method-notes §A.2–A.4), in spec order.

    ``brake`` (N,) is the braking bound α_i inside the barriers and ``box`` (N,) the input box
    (only the sampled form's margin uses it) [m/s²]; ``sensing_radius`` [m] drops ``sensed`` pairs
    farther apart than it (None keeps all).  From ``_KDTREE_FROM`` (64) robots on, the sensed
    robot pairs within the radius are found with a k-d tree before any pair is evaluated
    (:func:`_near_rows`: the same rows, without the N(N-1)/2 positions).  ``cache``: the caller
    passes the same ``spec``, ``brake``, ``box`` and ``obstacle_brake`` objects every call, so
    their state-independent terms are computed once (:func:`_static_terms`).  ``kernels``: the
    compiled kernels (:func:`formation.safety._kernels.load`) compute the sampled form's rows
    (the same numbers bit for bit) when no sensing radius applies; None: numpy.
    """
    if (
        kernels is not None
        and dt is not None
        and (sensing_radius is None or not spec.sensed.any())
        and spec.a.shape[0]
    ):
        rows = _compiled_sampled(
            spec, P, V, brake, box, obs, dt, what, obstacle_brake, cache, kernels
        )
        if rows is not None:
            return rows
    N = P.shape[1]
    X = np.concatenate([P, obs.centers, np.zeros((2, 1))], axis=1)
    XV = np.concatenate([V, obs.velocities, np.zeros((2, 1))], axis=1)
    if sensing_radius is not None and N >= _KDTREE_FROM and spec.sensed.any():
        near = _near_rows(spec, P, sensing_radius)
        if near is not None:
            cache = False
            spec = PairSpec(**{n: getattr(spec, n)[near] for n in PairSpec.__dataclass_fields__})
    a, b, c, wa, wb = spec.a, spec.b, spec.c, spec.wa, spec.wb
    Pr = X[:, a] * wa + X[:, b] * wb - X[:, c]
    keep = None
    if sensing_radius is not None and spec.sensed.any():
        keep = ~(spec.sensed & ((Pr * Pr).sum(axis=0) > sensing_radius**2))
        if keep.all():
            keep = None
    if keep is not None:
        spec = PairSpec(**{n: getattr(spec, n)[keep] for n in PairSpec.__dataclass_fields__})
        a, b, c, wa, wb = spec.a, spec.b, spec.c, spec.wa, spec.wb
        Pr = Pr[:, keep]
    d2 = (Pr * Pr).sum(axis=0)
    if d2.size and d2.min() < _TINY * _TINY:
        raise FormationError(_coincident(spec, int(np.argmin(d2)), N, what))
    Vr = XV[:, a] * wa + XV[:, b] * wb - XV[:, c]
    st = _static_terms(
        spec, brake, box, obs, N, what, obstacle_brake, dt is not None, cache and keep is None
    )
    A, D, acc = st["A"], st["D"], st["acc"]
    if dt is None:
        h, coef, rhs, scale = pair_terms(Pr, Vr, A, D, spec.gain, exact, spec.sign, what)
        if acc is not None:
            rhs = rhs - acc * np.sqrt((coef * coef).sum(axis=0))
        return BarrierRows(
            kind=spec.kind,
            a=a,
            b=b,
            wa=wa,
            wb=wb,
            coef=coef,
            rhs=rhs,
            h=h,
            scale=scale,
            other=spec.other,
            nu=spec.nu,
        )
    h, coef, rhs = sampled_pair_rows(Pr, Vr, A, D, spec.gain, dt, spec.sign, what, st["amax"])
    if acc is not None:
        rhs = rhs - st["acc2"] * np.sqrt((coef * coef).sum(axis=0))
    two = st["two"]
    return BarrierRows(
        kind=two["kind"],
        a=two["a"],
        b=two["b"],
        wa=two["wa"],
        wb=two["wb"],
        coef=coef,
        rhs=rhs,
        h=np.concatenate([h, h]),
        scale=two["scale"],
        other=two["other"],
        nu=two["nu"],
    )


_NO_ACC = np.zeros(0)
_ORIGIN = np.zeros((2, 1))
for _x in (_NO_ACC, _ORIGIN):
    _x.setflags(write=False)


def _compiled_sampled(spec, P, V, brake, box, obs, dt, what, obstacle_brake, cache, kern):
    """The sampled-form rows of :func:`evaluate` by the compiled kernel, or None where the numpy
    path raises (coincident bodies, an obstacle acceleration bound above the braking bound):
    it then raises its own error, in its own order."""
    N = P.shape[1]
    try:
        st = _static_terms(spec, brake, box, obs, N, what, obstacle_brake, True, cache)
    except FormationError:
        return None
    k = spec.a.shape[0]
    h = np.empty(2 * k)
    coef = np.empty((2, 2 * k))
    rhs = np.empty(2 * k)
    acc2 = _NO_ACC if st["acc"] is None else st["acc2"]
    # the bodies [robots | obstacles | origin], as the numpy path indexes them
    X = np.concatenate([P, obs.centers, _ORIGIN], axis=1)
    XV = np.concatenate([V, obs.velocities, _ORIGIN], axis=1)
    bad = kern.pair_rows(
        X, XV, spec.a, spec.b, spec.c, spec.wa, spec.wb, spec.sign, spec.gain, st["A"],
        st["D"], st["amax"], acc2, float(dt), dt**3, dt**4, h, coef, rhs,
    )  # fmt: skip
    if bad >= 0:
        return None
    two = st["two"]
    return BarrierRows(
        kind=two["kind"],
        a=two["a"],
        b=two["b"],
        wa=two["wa"],
        wb=two["wb"],
        coef=coef,
        rhs=rhs,
        h=h,
        scale=two["scale"],
        other=two["other"],
        nu=two["nu"],
    )


_STATIC: dict = {}


def _static_terms(spec, brake, box, obs, N, what, obstacle_brake, sampled, cache) -> dict:
    """The state-independent terms of :func:`evaluate` (braking authority ``A``, ``D``, the
    reserved obstacle acceleration, the sampled form's box bound and the doubled row metadata),
    cached per spec, bound arrays and obstacle radii and bounds (checked by identity and value:
    the same numbers as computing them at every call) when ``cache`` (the caller keeps ``spec``
    and the bound arrays from call to call)."""
    acc_all = obs.accel
    key = (id(spec), id(brake), id(box), id(obstacle_brake), N, obs.size, sampled)
    rb, ab = obs.radii.tobytes(), acc_all.tobytes()
    hit = _STATIC.get(key)
    if (
        hit is not None
        and hit["_refs"][0] is spec
        and hit["_refs"][1] is brake
        and hit["_refs"][2] is box
        and hit["_refs"][3] is obstacle_brake
        and hit["_rb"] == rb
        and hit["_ab"] == ab
    ):
        return hit
    a, b, c, wa, wb = spec.a, spec.b, spec.c, spec.wa, spec.wb
    awa, awb = np.abs(wa), np.abs(wb)
    A = awa * brake[a] + awb * brake[b]
    if obstacle_brake is not None:
        robot_obs = spec.kind == KINDS.index("obstacle")
        A = np.where(robot_obs, obstacle_brake[a], A)
    acc = None
    if obs.size and np.any(acc_all > 0.0):
        # a declared obstacle acceleration bound is reserved out of the braking authority, and
        # each row holds for every obstacle acceleration within it
        acc = np.concatenate([np.zeros(N), acc_all, [0.0]])[c]
        A = A - acc
        bad = A <= 0.0
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise FormationError(
                f"{what}: obstacle {int(c[k]) - N} declares accel_max {acc[k]} m/s², at least "
                f"the robots' braking bound {A[k] + acc[k]} m/s² there; no braking-distance "
                "barrier can guarantee clearance from it"
            )
    radii = np.concatenate([np.zeros(N), obs.radii, [0.0]])
    D = spec.D0 + spec.Dr * radii[c]
    out = {"A": A, "D": D, "acc": acc}
    if sampled:
        out["amax"] = _SQRT2 * (awa * box[a] + awb * box[b])
        out["acc2"] = None if acc is None else np.concatenate([acc, acc])

        def two(x):
            return np.concatenate([x, x])

        out["two"] = {
            "kind": two(spec.kind),
            "a": two(a),
            "b": two(b),
            "wa": two(wa),
            "wb": two(wb),
            "other": two(spec.other),
            "nu": two(spec.nu),
            "scale": np.full(2 * a.shape[0], np.nan),
        }
    for x in (A, D, acc, out.get("amax"), out.get("acc2"), *out.get("two", {}).values()):
        if x is not None:
            x.setflags(write=False)
    if cache:
        if len(_STATIC) > 32:
            _STATIC.clear()
        out.update(_refs=(spec, brake, box, obstacle_brake), _rb=rb, _ab=ab)
        _STATIC[key] = out
    return out


class PairBarrier:
    """``rows`` shared by the pairwise braking barriers (method-notes §A.2–A.4).

    A subclass defines ``spec(n_robots, n_obstacles)``, ``exact``, ``sample_time`` and ``what``
    (the name used in error messages), and may restrict pairs by a sensing radius.
    """

    what = ""

    def _sensing_radius(self, n_robots: int) -> float | None:
        return None

    def rows(
        self,
        P: np.ndarray,
        V: np.ndarray,
        alpha: np.ndarray,
        obs: ObstacleSet,
        box: np.ndarray | None = None,
    ) -> BarrierRows:
        """One row per pair of ``spec`` (two with ``sample_time``); ``alpha`` (N,) brakes [m/s²]."""
        N = P.shape[1]
        return evaluate(
            self.spec(N, obs.size),
            P,
            V,
            alpha,
            alpha if box is None else box,
            obs,
            self.exact,
            self.sample_time,
            self._sensing_radius(N),
            self.what,
        )
