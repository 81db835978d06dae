"""Fuzz the default safety filter's guarantees (docs/safety.md) on random closed-loop scenes.

``nice -n 19 python tools/fuzz_safety.py --seeds 0-199 --steps 1500`` runs one random scene per
seed with ``SafetyFilter(d_min=..., accel_max=..., [brake_accel=...], [arena=...],
sample_time=dt)`` (the default ``cbf_form="backup"``), integrates the robots with the exact
zero-order hold or the semi-implicit Euler update, and checks after every step, from the true
state and independently of the filter's own ``h`` values:

* every pair ``≥ d_min − 1 mm``; every robot centre ``≥ D − 1 mm`` from every static obstacle
  (``D = r + robot_radius + obstacle_margin``) and from the moving obstacle at its true position;
  every robot ``≥ arena_margin − 1 mm`` inside every wall;
* the input finite and in the box ``|u| ≤ accel_max`` componentwise; the filter never raises;
* no fallback streak and no infeasible streak longer than 0.5 s; fallbacks and relaxations counted.

Scene classes (the certified ones of docs/safety.md): ``static`` (static obstacles, possibly
overlapping, and an arena, possibly off-centre, or none) and ``moving`` (exactly one moving
obstacle, no walls, declared ``a_o < 0.95 β``, moving within its bound: sinusoid, bang-bang,
pursuit of the nearest robot, constant velocity).  ``--classes`` adds the uncertified ``mixed``
(a moving obstacle beside static ones or walls) and ``two_moving`` classes, reported but not
counted as violations.  Starts are inside the safe set (every hard ``h ≥ 0``, recomputed here
from the barrier definitions) and tight: lattices with pairs exactly at ``d_min``, robots at rest
exactly on a wall's or an obstacle's margin, robots at speed exactly on their barrier.  Nominal
inputs switch between go-to-goal, driving at the nearest robot / obstacle / wall, bang-bang at
the box limit (switching every step or every few steps), oscillation and uniform noise, some of
them beyond the box.

Every scene is a pure function of its seed (``scene(seed)``); ``--seed S --verbose`` replays
one and prints the first violation's step and state.  Not part of CI;
``tests/formation/safety/test_safety_fuzz_cases.py`` runs a representative set of seeds and the
minimized cases found.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from formation.safety import Obstacle, SafetyFilter  # noqa: E402

TOL = 1e-3  # [m] the guarantee's slack
ROBOT_RADIUS = 0.055  # filter defaults (docs/safety.md, Options)
OBSTACLE_MARGIN = 0.03
ARENA_MARGIN = ROBOT_RADIUS
NU = 0.05  # moving.TURN_SHARE (the frame form's turning share, docs)
STREAK_S = 0.5


# ----------------------------------------------------------------------------- barriers (docs)
def stop_ball(sig, beta, dt):
    """``s(σ) = σ²/(2β) + λ(√(σ² + ε²) − ε)``, ``λ = Δt/2``, ``ε = βΔt`` (docs/safety.md)."""
    eps = beta * dt
    return sig * sig / (2 * beta) + 0.5 * dt * (np.sqrt(sig * sig + eps * eps) - eps)


def world_h(P, V, beta, dt, d_min, obstacles, arena):
    """Hard barriers of the default form (static obstacles and walls), from their table."""
    sig = np.hypot(V[0], V[1])
    s = stop_ball(sig, beta, dt)
    k = s / np.maximum(sig, 1e-300)
    n = P.shape[1]
    out = []
    if n >= 2:
        i, j = np.triu_indices(n, 1)
        out.append(np.hypot(*(P[:, i] - P[:, j])) - d_min - s[i] - s[j])
    for c, r in obstacles:
        dp = P - np.asarray(c)[:, None]
        d = np.hypot(dp[0], dp[1])
        approach = np.maximum(-(dp * V).sum(0) / np.maximum(d, 1e-300), 0.0)
        out.append(d - (r + ROBOT_RADIUS + OBSTACLE_MARGIN) - approach * k)
    if arena is not None:
        x0, x1, y0, y1 = arena
        for dist, vn in (
            (P[0] - x0, -V[0]),
            (x1 - P[0], V[0]),
            (P[1] - y0, -V[1]),
            (y1 - P[1], V[1]),
        ):
            out.append(dist - ARENA_MARGIN - np.maximum(vn, 0.0) * k)
    return np.concatenate(out) if out else np.zeros(0)


def frame_h(P, V, beta, dt, d_min, c, v_o, a_o, r_o):
    """Hard barriers of the obstacle-frame form (docs/safety.md, *Moving obstacle*)."""
    D = r_o + ROBOT_RADIUS + OBSTACLE_MARGIN
    bp = (1 - NU) * beta - a_o
    kappa = 2 * a_o * dt
    floor = a_o * dt + 2 * kappa * a_o * dt * dt / D
    dp = P - np.asarray(c)[:, None]
    r = np.hypot(dp[0], dp[1])
    m = dp / np.maximum(r, 1e-300)
    W = V - np.asarray(v_o)[:, None] - kappa * m
    sig = np.hypot(W[0], W[1])
    sb = np.maximum(sig, floor)
    s = stop_ball(sb, bp, dt)
    out = []
    n = P.shape[1]
    if n >= 2:
        i, j = np.triu_indices(n, 1)
        T = np.maximum(sb[i], sb[j]) / bp + dt
        B2 = (np.hypot(*(W[:, i] - W[:, j])) + kappa * (s[i] + s[j]) / D) * T
        out.append(np.hypot(*(P[:, i] - P[:, j])) - d_min - np.minimum(s[i] + s[j], B2))
    a = -(m * W).sum(0)
    k = np.where(sb > 0, s / np.maximum(sb, 1e-300), 0.0)  # s̄/σ̄ (0 at rest: s̄(0) = 0)
    out.append(r - D - np.maximum(a, 0.0) * k - a_o * sb * sb / (4 * bp * bp))
    return np.concatenate(out)


# ----------------------------------------------------------------------------- scenes
@dataclass
class Scene:
    seed: int
    cls: str
    n: int
    dt: float
    d_min: float
    accel_max: float
    brake_accel: float | None
    integrator: str
    arena: tuple | None
    static: list  # [(center (2,), radius)]
    moving: list  # [dict(kind, r, a_o, ...)]
    start: str
    P0: np.ndarray = field(repr=False)
    V0: np.ndarray = field(repr=False)
    nominal_plan: list = field(repr=False)  # [(start step, mode)]

    @property
    def beta(self):
        return self.brake_accel if self.brake_accel is not None else 0.5 * self.accel_max

    def options(self):
        opts = {"d_min": self.d_min, "accel_max": self.accel_max, "sample_time": self.dt}
        if self.brake_accel is not None:
            opts["brake_accel"] = self.brake_accel
        if self.arena is not None:
            opts["arena"] = self.arena
        return opts

    def describe(self):
        parts = [
            f"seed={self.seed} cls={self.cls} N={self.n} dt={self.dt:.4f} d_min={self.d_min:.3f}",
            f"accel_max={self.accel_max:.3f} brake_accel={self.brake_accel}",
            f"integrator={self.integrator} start={self.start}",
            f"arena={None if self.arena is None else tuple(round(x, 3) for x in self.arena)}",
            f"static={[(tuple(np.round(c, 3)), round(r, 3)) for c, r in self.static]}",
            f"moving={[{k: v for k, v in m.items() if k != 'state'} for m in self.moving]}",
            f"nominal={[m for m in self.nominal_plan if m[0] < 3000]}",
        ]
        return " ".join(parts)


NOMINAL_MODES = ("goal", "at_robot", "at_obstacle", "bang1", "bang5", "osc", "noise", "wild")


class MovingObstacle:
    """An obstacle whose acceleration never exceeds its declared bound ``a_o`` (exact motion:
    analytic sinusoid, or an acceleration held over each step)."""

    def __init__(self, spec, rng_seed):
        self.spec = spec
        self.kind = spec["kind"]
        self.a_o = spec["a_o"]
        self.r = spec["r"]
        self.c = np.array(spec["c0"], float)
        self.v = np.array(spec["v0"], float)
        self.rng = np.random.default_rng(rng_seed)
        self.t = 0.0
        self.dir = self.rng.normal(size=2)
        self.dir /= np.hypot(*self.dir)

    def _sine(self, t):
        s = self.spec
        A, w, ph = np.array(s["A"]), np.array(s["w"]), np.array(s["ph"])
        return (
            np.array(s["c0"]) + A * np.sin(w * t + ph) - A * np.sin(ph),
            A * w * np.cos(w * t + ph),
        )

    def state(self):
        if self.kind == "sine":
            return self._sine(self.t)
        return self.c.copy(), self.v.copy()

    def step(self, dt, P, k):
        """Advance by one step; the acceleration is chosen from the state at the step's start."""
        self.t += dt
        if self.kind == "sine":
            return
        a = np.zeros(2)
        vmax = self.spec["vmax"]
        if self.kind == "chase":
            near = P[:, int(np.argmin(np.hypot(*(P - self.c[:, None]))))]
            to = near - self.c
            to /= max(np.hypot(*to), 1e-9)
            dv = vmax * to - self.v
            a = self.a_o * dv / max(np.hypot(*dv), 1e-9)
        elif self.kind == "bang":
            if k % self.spec["period"] == 0:
                self.dir = self.rng.normal(size=2)
                self.dir /= np.hypot(*self.dir)
            a = self.a_o * self.dir
            sp = np.hypot(*self.v)
            if sp > vmax:  # turn back towards the speed limit, still within the bound
                a = -self.a_o * self.v / sp
        self.c = self.c + self.v * dt + 0.5 * a * dt * dt
        self.v = self.v + a * dt


def _lattice(rng, n, spacing, center):
    """n points of a hexagonal lattice of the given spacing around ``center`` (pairs exactly at
    the spacing), randomly rotated."""
    k = math.ceil(math.sqrt(n)) + 2
    pts = []
    for a in range(-k, k + 1):
        for b in range(-k, k + 1):
            pts.append((a + 0.5 * b, b * math.sqrt(3) / 2))
    pts = np.array(pts) * spacing
    pts = pts[np.argsort(np.hypot(pts[:, 0], pts[:, 1]))][:n]
    th = rng.uniform(0, 2 * np.pi)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    return (R @ pts.T) + np.asarray(center)[:, None]


def _region(arena):
    if arena is not None:
        return arena
    return (-2.0, 2.0, -1.5, 1.5)


def _positions(rng, n, d_min, arena, static, start, moving):
    """Start positions with every at-rest barrier ≥ 0 (pairs, obstacles, walls)."""
    x0, x1, y0, y1 = _region(arena)
    m = ARENA_MARGIN if arena is not None else 0.0
    lo = np.array([x0 + m, y0 + m])
    hi = np.array([x1 - m, y1 - m])
    obst = [(np.asarray(c), r + ROBOT_RADIUS + OBSTACLE_MARGIN) for c, r in static]
    for mv in moving:
        # robots start outside the moving obstacle's D plus a little (the frame's floor speed)
        obst.append((np.asarray(mv["c0"]), mv["r"] + ROBOT_RADIUS + OBSTACLE_MARGIN + 2e-3))

    def ok(p, pts):
        if np.any(p < lo - 1e-12) or np.any(p > hi + 1e-12):
            return False
        for c, D in obst:
            if np.hypot(*(p - c)) < D:
                return False
        return all(np.hypot(*(p - q)) >= d_min for q in pts)

    cand = []
    if start == "lattice":
        sp = d_min * (1.0 if not moving else 1.001)
        cand = list(_lattice(rng, n, sp, rng.uniform(lo, hi)).T)
    elif start == "contact":
        # robots exactly on obstacle margins and walls, the rest close to each other
        for c, D in obst:
            for _ in range(rng.integers(1, 4)):
                th = rng.uniform(0, 2 * np.pi)
                cand.append(c + D * np.array([np.cos(th), np.sin(th)]))
        if arena is not None:
            for _ in range(rng.integers(1, 5)):
                p = rng.uniform(lo, hi)
                w = rng.integers(4)
                p[w // 2] = (lo if w % 2 == 0 else hi)[w // 2]
                cand.append(p)
    pts: list = []
    for p in cand:
        if len(pts) < n and ok(p, pts):
            pts.append(np.array(p, float))
    tries = 0
    while len(pts) < n and tries < 20000:
        tries += 1
        if pts and rng.random() < 0.5:  # a neighbour exactly d_min (or a bit more) away
            q = pts[rng.integers(len(pts))]
            th = rng.uniform(0, 2 * np.pi)
            p = q + d_min * (1 + rng.choice([0.0, 1e-3, 0.2])) * np.array([np.cos(th), np.sin(th)])
        else:
            p = rng.uniform(lo, hi)
        if ok(p, pts):
            pts.append(p)
    if len(pts) < n:
        return None
    return np.array(pts[:n]).T


def _velocities(rng, sc_partial, P, hfun, mode):
    """Per robot, a random direction and speed, reduced (bisection) until every barrier is ≥ 0;
    ``mode`` "edge" pushes each moving robot exactly to its barrier."""
    n = P.shape[1]
    V = np.zeros((2, n))
    if hfun(P, V).min() < 0:
        return None
    for i in rng.permutation(n):
        if rng.random() < 0.25:
            continue  # at rest
        d = rng.normal(size=2)
        d /= np.hypot(*d)
        top = rng.uniform(0.05, 2.5)

        def hv(t, i=i, d=d):
            W = V.copy()
            W[:, i] = t * d
            return hfun(P, W).min()

        if hv(top) >= 0 and mode != "edge":
            V[:, i] = top * d
            continue
        if hv(top) >= 0:
            top = 6.0
            if hv(top) >= 0:
                V[:, i] = top * d
                continue
        lo_, hi_ = 0.0, top
        for _ in range(50):
            mid = 0.5 * (lo_ + hi_)
            if hv(mid) >= 0:
                lo_ = mid
            else:
                hi_ = mid
        t = lo_ if mode == "edge" else rng.uniform(0, lo_)
        V[:, i] = t * d
    return V


def scene(seed: int, cls: str | None = None) -> Scene:
    """The random scene of ``seed`` (deterministic)."""
    rng = np.random.default_rng([seed, 10])
    # "moving_contact": a moving scene with the robots started on the obstacle's margin and
    # driven into it (the same draws as "moving", then the start and the plan overridden)
    contact = cls == "moving_contact"
    if contact:
        cls = "moving"
    if cls is None:
        cls = "static" if rng.random() < 0.6 else "moving"
    if rng.random() < 0.15:  # large scenes (sensing radius from 20 robots on) are slow
        n = int(rng.choice([16, 20, 24, 30]))
    else:
        n = int(rng.choice([2, 3, 4, 5, 6, 8, 10, 12]))
    dt = float(rng.uniform(0.005, 0.05))
    d_min = float(rng.uniform(0.06, 0.3))
    accel_max = float(rng.uniform(0.3, 2.0))
    brake_accel = None if rng.random() < 0.5 else float(rng.uniform(0.2, 1.0) * accel_max)
    integrator = str(rng.choice(["zoh", "euler"]))
    beta = brake_accel if brake_accel is not None else 0.5 * accel_max
    arena = None
    static = []
    moving = []
    if cls in ("static", "mixed") and rng.random() < 0.65:
        w, hgt = rng.uniform(1.2, 4.0), rng.uniform(1.0, 3.0)
        cx, cy = rng.uniform(-3, 3), rng.uniform(-2, 2)
        arena = (cx - w / 2, cx + w / 2, cy - hgt / 2, cy + hgt / 2)
    if cls in ("static", "mixed"):
        x0, x1, y0, y1 = _region(arena)
        for _ in range(int(rng.integers(0, 5))):
            c = rng.uniform([x0, y0], [x1, y1])
            if static and rng.random() < 0.3:  # overlapping
                c0, r0 = static[rng.integers(len(static))]
                c = c0 + rng.uniform(-r0, r0, 2)
            static.append((c, float(rng.uniform(0.02, 0.35))))
    if cls in ("moving", "mixed", "two_moving"):
        for _ in range(2 if cls == "two_moving" else 1):
            a_o = float(rng.uniform(0.0, 0.94 * (1 - NU) * beta)) * (rng.random() < 0.9)
            kind = str(rng.choice(["sine", "bang", "chase", "const"]))
            x0, x1, y0, y1 = _region(arena)
            spec = {
                "kind": kind,
                "r": float(rng.uniform(0.03, 0.35)),
                "a_o": a_o,
                "c0": [float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))],
                "v0": [0.0, 0.0],
                "vmax": float(rng.uniform(0.05, 0.8)),
                "period": int(rng.choice([1, 5, 40, 400])),
            }
            if kind == "sine" and a_o > 0:
                w = rng.uniform(0.2, 2.0, 2)
                share = rng.dirichlet([1, 1]) ** 0.5  # per-axis accel amplitudes, norm ≤ a_o
                amp = a_o * share / w**2
                amp = np.minimum(amp, 1.2)
                spec.update(A=amp.tolist(), w=w.tolist(), ph=rng.uniform(0, 2 * np.pi, 2).tolist())
            elif kind == "sine":
                spec["kind"] = kind = "const"
            if kind == "const":
                th = rng.uniform(0, 2 * np.pi)
                spec["v0"] = (spec["vmax"] * np.array([np.cos(th), np.sin(th)])).tolist()
            moving.append(spec)
    start = str(rng.choice(["random", "lattice", "contact", "edge"]))
    if contact:
        start = "contact"
    P = None
    for _ in range(30):
        P = _positions(rng, n, d_min, arena, static, start if start != "edge" else "random", moving)
        if P is not None:
            break
        n = max(2, n - 2)
    if P is None:
        raise RuntimeError(f"seed {seed}: no start positions")
    if cls == "moving":
        mv = moving[0]
        ob = MovingObstacle(mv, 0)
        c, v = ob.state()

        def hfun(P_, V_):
            return frame_h(P_, V_, beta, dt, d_min, c, v, mv["a_o"], mv["r"])

        # robots' velocities parametrised relative to the frame: v = v_o + κ m̂ + w
        kappa = 2 * mv["a_o"] * dt
        dp = P - np.asarray(c)[:, None]
        base = v[:, None] + kappa * dp / np.hypot(dp[0], dp[1])

        def hrel(P_, W_):
            return hfun(P_, base + W_)

        W = _velocities(rng, None, P, hrel, start)
        while W is None and n > 2:  # positions alone violate a frame barrier: drop robots
            hv = hrel(P, np.zeros_like(P))
            n -= 1
            P = P[:, :n]
            base = base[:, :n]
            W = _velocities(rng, None, P, hrel, start) if hv.size else None
        V = base + W if W is not None else base
    else:
        obst = [(c, r) for c, r in static]

        def hfun(P_, V_):
            return world_h(P_, V_, beta, dt, d_min, obst, arena)

        V = _velocities(rng, None, P, hfun, start)
        if V is None:
            V = np.zeros_like(P)
    plan = []
    k = 0
    while k < 100000:
        plan.append((k, str(rng.choice(NOMINAL_MODES))))
        k += int(rng.choice([50, 200, 600]))
    if contact:
        plan = [(0, "at_obstacle"), (150, "bang1"), (300, "at_obstacle"), (600, "wild")]
    return Scene(
        seed, cls, n, dt, d_min, accel_max, brake_accel, integrator, arena, static, moving,
        start, P, V, plan,
    )  # fmt: skip


# ----------------------------------------------------------------------------- nominal input
class Nominal:
    def __init__(self, sc: Scene):
        self.sc = sc
        self.rng = np.random.default_rng([sc.seed, 11])
        x0, x1, y0, y1 = _region(sc.arena)
        self.goals = self.rng.uniform([x0, y0], [x1, y1], (sc.n, 2)).T
        self.signs = self.rng.choice([-1.0, 1.0], (2, sc.n))
        self.dirs = self.rng.normal(size=(2, sc.n))
        self.w = self.rng.uniform(0.5, 10.0, sc.n)

    def __call__(self, k, P, V, obstacles):
        sc = self.sc
        a = sc.accel_max
        mode = [m for s, m in sc.nominal_plan if s <= k][-1]
        n = sc.n
        if mode == "goal":
            return np.clip(1.5 * (self.goals - P) - 1.0 * V, -a, a)
        if mode == "at_robot" and n >= 2:
            d = P[:, :, None] - P[:, None, :]
            dist = np.hypot(d[0], d[1]) + np.eye(n) * 1e9
            j = np.argmin(dist, axis=1)
            e = P[:, j] - P
            return a * np.sign(e) * (np.abs(e) > 1e-9)
        if mode == "at_obstacle":
            targets = [np.asarray(c) for c, _r in obstacles]
            if sc.arena is not None:
                x0, x1, y0, y1 = sc.arena
                # the nearest wall point of each robot
                wall = np.array([P[0] - x0, x1 - P[0], P[1] - y0, y1 - P[1]])
                w = np.argmin(wall, axis=0)
                u = np.zeros((2, n))
                u[0] = np.where(w == 0, -a, np.where(w == 1, a, 0.0))
                u[1] = np.where(w == 2, -a, np.where(w == 3, a, 0.0))
                if not targets:
                    return u
            if not targets:
                return a * self.signs
            C = np.stack(targets, axis=1)
            dd = np.hypot(P[0][:, None] - C[0][None], P[1][:, None] - C[1][None])
            e = C[:, np.argmin(dd, axis=1)] - P
            return a * np.sign(e)
        if mode == "bang1":
            return a * self.rng.choice([-1.0, 1.0], (2, n))
        if mode == "bang5":
            if k % 5 == 0:
                self.signs = self.rng.choice([-1.0, 1.0], (2, n))
            return a * self.signs
        if mode == "osc":
            return a * np.sign(np.sin(self.w * k * sc.dt))[None] * np.sign(self.dirs)
        if mode == "wild":  # beyond the box
            return 3.0 * a * self.rng.normal(size=(2, n))
        return self.rng.uniform(-a, a, (2, n))


# ----------------------------------------------------------------------------- run one scene
@dataclass
class Result:
    seed: int
    cls: str
    n: int
    dt: float
    integrator: str
    steps: int
    min_pair: float = math.inf  # min over steps of (pair distance − d_min) [m]
    min_static: float = math.inf  # min of (centre distance − D) to static obstacles
    min_wall: float = math.inf  # min of (wall distance − arena_margin)
    min_moving: float = math.inf  # min of (centre distance − D) to moving obstacles
    max_u_ratio: float = 0.0  # max |u| / accel_max
    fallbacks: int = 0
    relaxed: int = 0
    backtracks: int = 0
    max_fallback_streak_s: float = 0.0
    max_infeasible_streak_s: float = 0.0
    speed_cond_steps: int = 0  # steps where a robot broke the frame's speed condition
    start_h: float = math.inf
    start_h_filter: float = math.inf
    violations: list = field(default_factory=list)  # (kind, step, value)
    error: str | None = None
    time_s: float = 0.0

    @property
    def ok(self):
        return not self.violations and self.error is None


def run_scene(sc: Scene, steps: int, stop_at_first: bool = False, verbose: bool = False) -> Result:
    res = Result(sc.seed, sc.cls, sc.n, sc.dt, sc.integrator, steps)
    f = SafetyFilter(**sc.options())
    nom = Nominal(sc)
    movers = [MovingObstacle(m, [sc.seed, 12 + q]) for q, m in enumerate(sc.moving)]
    P, V = sc.P0.copy(), sc.V0.copy()
    dt, n = sc.dt, sc.n
    beta = sc.beta
    i, j = np.triu_indices(n, 1)
    S = [(np.asarray(c), r + ROBOT_RADIUS + OBSTACLE_MARGIN) for c, r in sc.static]
    if sc.cls == "moving":
        c, v = movers[0].state()
        h0 = frame_h(P, V, beta, dt, sc.d_min, c, v, sc.moving[0]["a_o"], sc.moving[0]["r"])
    else:
        h0 = world_h(P, V, beta, dt, sc.d_min, list(sc.static), sc.arena)
    res.start_h = float(h0.min()) if h0.size else math.inf
    fb_streak = 0
    t0 = time.perf_counter()

    def flag(kind, k, value):
        res.violations.append((kind, k, float(value)))
        if verbose and len(res.violations) == 1:
            print(f"  VIOLATION {kind} at step {k}: {value:.6g}")

    for k in range(steps):
        obs = [Obstacle(c, (0.0, 0.0), r) for c, r in sc.static]
        for mo in movers:
            c, v = mo.state()
            obs.append(Obstacle(c, v, mo.r, accel_max=mo.a_o))
        U_nom = nom(k, P, V, [(o.center, o.radius) for o in obs])
        try:
            out = f.filter(P, V, U_nom, obstacles=obs)
        except Exception as exc:  # the filter must never raise
            res.error = f"step {k}: {type(exc).__name__}: {exc}"
            if verbose:
                traceback.print_exc()
            break
        if k == 0:
            res.start_h_filter = float(out.worst_hard_h)
        U = out.u
        if not np.all(np.isfinite(U)):
            flag("nan_u", k, np.nan)
            break
        ratio = float(np.abs(U).max() / sc.accel_max)
        res.max_u_ratio = max(res.max_u_ratio, ratio)
        if ratio > 1 + 1e-9:
            flag("box", k, ratio)
        fb_streak = fb_streak + 1 if out.fallback is not None else 0
        res.max_fallback_streak_s = max(res.max_fallback_streak_s, fb_streak * dt)
        if sc.cls == "moving" and movers[0].a_o > 0:
            mo = movers[0]
            c, v = mo.state()
            dp = P - c[:, None]
            r = np.hypot(dp[0], dp[1])
            kappa = 2 * mo.a_o * dt
            W = V - v[:, None] - kappa * dp / r
            if np.any(np.hypot(W[0], W[1]) * kappa > NU * beta * r):
                res.speed_cond_steps += 1
        if sc.integrator == "zoh":
            P = P + V * dt + 0.5 * dt * dt * U
            V = V + U * dt
        else:
            V = V + U * dt
            P = P + V * dt
        for mo in movers:
            mo.step(dt, P, k)
        if not (np.all(np.isfinite(P)) and np.all(np.isfinite(V))):
            flag("nan_state", k, np.nan)
            break
        # independent geometric checks at the true state after the step
        if n >= 2:
            m = float(np.hypot(*(P[:, i] - P[:, j])).min() - sc.d_min)
            res.min_pair = min(res.min_pair, m)
            if m < -TOL:
                flag("pair", k, m)
        for c, D in S:
            m = float(np.hypot(*(P - c[:, None])).min() - D)
            res.min_static = min(res.min_static, m)
            if m < -TOL:
                flag("static", k, m)
        for mo in movers:
            c, _v = mo.state()
            m = float(np.hypot(*(P - c[:, None])).min() - (mo.r + ROBOT_RADIUS + OBSTACLE_MARGIN))
            res.min_moving = min(res.min_moving, m)
            if m < -TOL:
                flag("moving", k, m)
        if sc.arena is not None:
            x0, x1, y0, y1 = sc.arena
            m = float(np.min([P[0] - x0, x1 - P[0], P[1] - y0, y1 - P[1]]) - ARENA_MARGIN)
            res.min_wall = min(res.min_wall, m)
            if m < -TOL:
                flag("wall", k, m)
        if stop_at_first and res.violations:
            break
    res.time_s = time.perf_counter() - t0
    res.fallbacks = f.counts["brake"] + f.counts["keep_last"]
    res.relaxed = f.counts["relaxed"]
    res.backtracks = f.counts["backtrack"]
    res.max_infeasible_streak_s = f.max_infeasible_streak * dt
    if res.max_fallback_streak_s > STREAK_S:
        res.violations.append(("fallback_streak", -1, res.max_fallback_streak_s))
    if res.max_infeasible_streak_s > STREAK_S:
        res.violations.append(("infeasible_streak", -1, res.max_infeasible_streak_s))
    return res


CERTIFIED = ("static", "moving")


def _fmt(x):
    return "      -" if x == math.inf else f"{1e3 * x:+7.2f}"


def summary(results: list[Result]) -> str:
    lines = [
        "seed  class       N     dt  int    pair[mm] static  wall  moving  fb relax  "
        "max|u|/a  spd  t[s]  verdict"
    ]
    for r in results:
        verdict = "ok"
        if r.error:
            verdict = "RAISED " + r.error[:60]
        elif r.violations:
            kinds = sorted({v[0] for v in r.violations})
            first = min((v for v in r.violations if v[1] >= 0), key=lambda v: v[1], default=None)
            verdict = "VIOLATION " + ",".join(kinds)
            if first is not None:
                verdict += f" (first {first[0]} at step {first[1]}: {1e3 * first[2]:.2f} mm)"
            if r.cls not in CERTIFIED:
                verdict = "(uncertified) " + verdict
        lines.append(
            f"{r.seed:4d}  {r.cls:10s} {r.n:2d}  {r.dt:.4f} {r.integrator:5s}"
            f"{_fmt(r.min_pair)} {_fmt(r.min_static)} {_fmt(r.min_wall)} {_fmt(r.min_moving)}"
            f" {r.fallbacks:3d} {r.relaxed:5d}  {r.max_u_ratio:8.4f} {r.speed_cond_steps:4d}"
            f" {r.time_s:5.1f}  {verdict}"
        )
    by = {}
    for r in results:
        by.setdefault(r.cls, []).append(r)
    lines.append("")
    lines.append("class       scenes  failing  worst pair  static   wall  moving [mm]  fb  relaxed")
    for cls, rs in sorted(by.items()):
        bad = sum(not r.ok for r in rs)
        lines.append(
            f"{cls:10s} {len(rs):7d} {bad:8d}  "
            f"{_fmt(min(r.min_pair for r in rs))} {_fmt(min(r.min_static for r in rs))} "
            f"{_fmt(min(r.min_wall for r in rs))} {_fmt(min(r.min_moving for r in rs))}"
            f"  {sum(r.fallbacks for r in rs):4d} {sum(r.relaxed for r in rs):6d}"
        )
    return "\n".join(lines)


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out.extend(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def report(paths) -> int:
    """Summary table of the scenes recorded in ``--json`` files (the last record per seed and
    class wins)."""
    names = set(Result.__dataclass_fields__)
    seen = {}
    for path in paths:
        with open(path) as fh:
            for line in fh:
                rec = json.loads(line)
                r = Result(**{k: v for k, v in rec.items() if k in names})
                r.violations = [tuple(v) for v in r.violations]
                seen[(r.cls, r.seed, rec.get("scene", "")[:40])] = r
    results = sorted(seen.values(), key=lambda r: (r.cls, r.seed))
    print(summary(results))
    total = sum(r.time_s for r in results)
    steps = sum(r.steps for r in results)
    print(
        f"\n{len(results)} scenes, {steps} steps, {total:.0f} s ({1e3 * total / steps:.1f} ms/step)"
    )
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0-19", help="e.g. 0-199 or 3,17,40-45")
    ap.add_argument("--seed", type=int, help="replay one seed (verbose)")
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument(
        "--classes",
        default="",
        help="force a class: static, moving, moving_contact, mixed, two_moving",
    )
    ap.add_argument("--json", help="append one JSON line per scene to this file")
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--max-n", type=int, help="skip the seeds whose scene has more robots")
    ap.add_argument("--report", nargs="+", help="print the summary of --json files and exit")
    args = ap.parse_args(argv)
    if args.report:
        return report(args.report)
    seeds = [args.seed] if args.seed is not None else _seeds(args.seeds)
    verbose = args.verbose or args.seed is not None
    results = []
    for s in seeds:
        sc = scene(s, args.classes or None)
        if args.max_n is not None and sc.n > args.max_n:
            continue
        if verbose:
            print(sc.describe())
        r = run_scene(sc, args.steps, verbose=verbose)
        results.append(r)
        print(summary([r]).splitlines()[1], flush=True)
        if args.json:
            with open(args.json, "a") as fh:
                fh.write(json.dumps({**asdict(r), "scene": sc.describe()}) + "\n")
    print()
    print(summary(results))
    return 0 if all(r.ok or r.cls not in CERTIFIED for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
