"""A nominal input exactly on a row's boundary is accepted as it is (method-notes §A.6).

The filter returns the nominal input untouched when it already satisfies every row; a row at
equality is satisfied (the constraint is ``ḣ ≥ -ε(h)``, not ``>``).  The states below use
dyadic numbers only (and a 3-4-5 triangle for the pair), so every quantity the filter computes
is exact in floating point whatever order it evaluates its formulas in, and the boundary case
is hit exactly.  That the nominal input is on the boundary is checked independently, in exact
rational arithmetic, from the barrier's definition (§A.2 and the arena wall).

Only the public API is used (``SafetyFilter.filter/build/solve`` and the result's fields).
"""

from __future__ import annotations

import math
from fractions import Fraction as F

import numpy as np
import pytest

from formation.safety import SafetyFilter


def _pair_condition(p, v, a, A, D, k):
    """ḣ + k·h for the robot–robot barrier h = 2A(d − D) − v⊥² (§A.2), exact rationals.

    p, v, a: relative position, velocity, input (2-tuples of Fractions) with ‖p‖ rational.
    """
    d2 = p[0] ** 2 + p[1] ** 2
    d = F(math.isqrt(d2.numerator), math.isqrt(d2.denominator))
    assert d * d == d2, "choose p with a rational length"
    pv = p[0] * v[0] + p[1] * v[1]
    vperp = pv / d
    v2 = v[0] ** 2 + v[1] ** 2
    pa = p[0] * a[0] + p[1] * a[1]
    h = 2 * A * (d - D) - vperp**2
    hdot = 2 * A * vperp - (2 * vperp / d) * (v2 - vperp**2 + pa)
    return hdot + k * h, vperp * p[0], vperp * p[1]


def _wall_condition(dist, rate, u_n, A, k):
    """ḣ + k·h for the wall barrier h = 2A·dist − rate², rate = d(dist)/dt, d(rate)/dt = u_n."""
    h = 2 * A * dist - rate**2
    hdot = 2 * A * rate - 2 * rate * u_n
    return hdot + k * h


def _exact(x) -> np.ndarray:
    return np.array([[float(c) for c in row] for row in x])


# Two robots, p_0 − p_1 = (−3/4, −1), d = 5/4; robot 0 approaches robot 1 radially
# (v⊥ = −5/8) and its nominal input u_0 = (0, 1/4) lies exactly on the collision row when
# D = 87/128, k = 2, α = 1/2 (A = α_0 + α_1 = 1).
PAIR = dict(
    P=[[F(0), F(3, 4)], [F(0), F(1)]],
    V=[[F(3, 8), F(0)], [F(1, 2), F(0)]],
    U=[[F(0), F(0)], [F(1, 4), F(0)]],
    options=dict(d_min=0.6796875, accel_max=0.5, collision_gain=2.0),
)
# One robot 1/2 from the wall x = 1 (margin 1/4, so 1/4 of room), moving at 1/4 m/s towards
# it, its nominal input u_x = 1/4 exactly on that wall's row (α = A = 1/2, k = 2).
WALL = dict(
    P=[[F(1, 2)], [F(0)]],
    V=[[F(1, 4)], [F(0)]],
    U=[[F(1, 4)], [F(-3, 8)]],
    options=dict(
        arena=(-1.0, 1.0, -1.0, 1.0), arena_margin=0.25, accel_max=0.5, collision_gain=2.0
    ),
)


def test_the_cases_are_exactly_on_a_boundary_with_a_nonzero_coefficient():
    P, V, U = PAIR["P"], PAIR["V"], PAIR["U"]
    rel = [tuple(X[r][0] - X[r][1] for r in range(2)) for X in (P, V, U)]
    cond, cx, cy = _pair_condition(*rel, A=F(1), D=F(87, 128), k=F(2))
    assert cond == 0 and (cx, cy) != (0, 0)
    P, V, U = WALL["P"], WALL["V"], WALL["U"]
    # wall x <= 1: dist − margin = 1 − x − 1/4, its rate −v_x, d(rate)/dt = −u_x
    cond = _wall_condition(1 - P[0][0] - F(1, 4), -V[0][0], -U[0][0], A=F(1, 2), k=F(2))
    assert cond == 0 and V[0][0] != 0
    # both nominal inputs are inside the box |u| <= α, so only the row can bind
    assert max(abs(c) for X in (PAIR["U"], WALL["U"]) for row in X for c in row) < F(1, 2)


def _filter(case, **extra):
    return SafetyFilter(cbf_form="exact", virtual_agents_per_edge=0, **case["options"], **extra)


@pytest.mark.parametrize("case", [PAIR, WALL], ids=["robot-pair", "arena-wall"])
@pytest.mark.parametrize("solver", ["piqp", "daqp"])
def test_nominal_exactly_on_the_boundary_is_returned_bit_for_bit(case, solver):
    P, V, U = _exact(case["P"]), _exact(case["V"]), _exact(case["U"])
    sf = _filter(case, solver=solver)
    res = sf.filter(P, V, U)
    assert res.status == "nominal"
    assert res.fallback is None
    assert res.u.dtype == U.dtype and res.u.shape == U.shape
    assert res.u.tobytes() == U.tobytes()
    # the row is really there and binding: active at the returned input, and its barrier
    # value positive (inside the safe set, so this is the ordinary case, not a fallback)
    assert res.active.size >= 1
    assert np.all(res.h[res.active] > 0)
    # build + solve is the same path
    res2 = sf.solve(sf.build(P, V, U))
    assert res2.status == "nominal" and res2.u.tobytes() == U.tobytes()


@pytest.mark.parametrize("case", [PAIR, WALL], ids=["robot-pair", "arena-wall"])
def test_nominal_just_outside_the_boundary_is_corrected(case):
    # the same input pushed 1e-3 m/s² across the row is no longer accepted: the acceptance
    # test is not loose, and the filter moves the input back onto the row
    P, V, U = _exact(case["P"]), _exact(case["V"]), _exact(case["U"])
    U_out = U.copy()
    if case is PAIR:
        U_out[1, 0] += 1e-3  # robot 0 pushed further towards robot 1 (y)
    else:
        U_out[0, 0] += 1e-3  # further towards the wall
    res = _filter(case).filter(P, V, U_out)
    assert res.status == "optimal"
    assert not np.array_equal(res.u, U_out)
    # the filtered input lies on the row: moving back along the outward push by about the
    # push (the QP's projection moves it by at most 1e-3 in norm)
    assert np.linalg.norm(res.u - U_out) <= 1e-3 + 1e-6  # solver accuracy 1e-6
    # and onto the row: ḣ + k·h ≈ 0 at the filtered input, within the solver's accuracy
    assert abs(_condition(case, res.u)) <= 1e-5


def _condition(case, u):
    """ḣ + k·h of the case's binding row at input u (floats, evaluated exactly)."""
    P, V = case["P"], case["V"]
    U = [[F(float(c)) for c in row] for row in u]
    if case is PAIR:
        rel = [tuple(X[r][0] - X[r][1] for r in range(2)) for X in (P, V, U)]
        return float(_pair_condition(*rel, A=F(1), D=F(87, 128), k=F(2))[0])
    return float(_wall_condition(1 - P[0][0] - F(1, 4), -V[0][0], -U[0][0], A=F(1, 2), k=F(2)))
