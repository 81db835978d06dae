"""The compiled kernel of the moving-obstacle frame's exact check
(``formation.safety._frame_kernels``, used when ``SafetyFilter(kernels=...)`` resolves to numba)
gives the numpy path's margins bit for bit: one input and stacks, in and outside the box, NaN
inputs, states at rest, ``a_o = 0``, no pairs; and the closed-loop filter with
``kernels="numba"`` on the moving-obstacle scenes decides exactly as the frozen previous
implementation at every call (``_twin.Twin``).
"""

from __future__ import annotations

import numpy as np
import pytest

from formation.safety import moving as mv

from . import _scenarios as S
from . import _twin as T

numba = pytest.importorskip("numba")


@pytest.fixture(scope="module")
def fk():
    from formation.safety import _frame_kernels

    return _frame_kernels.load()


def _same(a, b) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return (
        a.shape == b.shape
        and np.array_equal(a, b, equal_nan=True)
        and np.array_equal(np.signbit(a), np.signbit(b))
    )


def _same_rows(ra, rb, where):
    assert set(ra) == set(rb), where
    for key, a in ra.items():
        if isinstance(a, np.ndarray):
            assert a.dtype == rb[key].dtype and _same(a, rb[key]), (where, key)


def _checks(args, fk):
    P, V, beta, dt, gain, pairs, d_min, c, v_o, a_o, D, _index, cs = args
    common = (P, V, beta, dt, gain, pairs, d_min, c, v_o, a_o, D, cs)
    ref = mv.FrameCheck(*common, state=mv.FrameState(*args))
    new = mv.FrameCheck(*common, state=mv.FrameState(*args), kernels=fk)
    return ref, new


def test_frame_margin_kernel_bit_equal_to_numpy(fk):
    rng = np.random.default_rng(23)
    for trial in range(300):
        args = S.frame_case(rng, trial)
        ref, new = _checks(args, fk)
        N = args[0].shape[1]
        scale = (0.3, 1.0, 3.0)[trial % 3]  # well inside, at and outside the box
        Us = scale * rng.uniform(-1.0, 1.0, (7, 2, N))
        if trial % 4 == 0:
            Us[0] = 0.0  # signed zeros and robots at rest in the frame
            Us[1] = -0.0
        if trial % 6 == 1:
            Us[2] = new.state.Ub  # the backup (rest in the obstacle's frame)
        a, b = ref.margin(Us), new.margin(Us)
        assert b.shape == (7,) and _same(a, b), (trial, a, b)
        for k in range(7):
            x, y = ref.margin(Us[k]), new.margin(Us[k])
            assert isinstance(y, float) and _same(x, y), (trial, k, x, y)
            assert y == b[k]  # one input = its row of the stack


STATE = ("W", "Ub", "h_o", "t_o", "h_p", "t_p", "b2", "use2", "_ss", "_hyp", "_any2")


def test_frame_state_kernel_bit_equal_to_numpy(fk):
    """The per-cycle state terms (``w̃``, backup, barriers, targets, co-moving bounds, the
    check's pair distances) and the exact check's targets built on them."""
    rng = np.random.default_rng(37)
    for trial in range(300):
        args = S.frame_case(rng, trial)
        if trial % 9 == 4:  # a robot exactly at the obstacle's centre, one at rest in its frame
            args[0][:, 0] = args[7]
            args[1][:, -1] = args[8]
        ref, new = mv.FrameState(*args), mv.FrameState(*args, kernels=fk)
        for name in STATE:
            a, b = getattr(ref, name), getattr(new, name)
            assert np.asarray(a).dtype == np.asarray(b).dtype and _same(a, b), (trial, name)
        ca, cb = _checks(args, fk)
        assert _same(ca.target, cb.target) and _same(ca.h_pair, cb.h_pair), trial


def test_frame_state_kernel_refuses_coincident_robots(fk):
    """Two robots at one point: the numpy path's named error, with the kernels too."""
    from formation.errors import FormationError

    args = S.frame_case(np.random.default_rng(3), 1)
    args[0][:, 1] = args[0][:, 0]
    with pytest.raises(FormationError, match="robots 0 and 1 are at the same position"):
        mv.FrameState(*args, kernels=fk)


def test_frame_rows_kernel_bit_equal_to_numpy(fk):
    """The rows (every array, the sign of zeros included) at the backup, at a linearization
    point, as cutting planes (also at the backup itself, robots at rest, zero inputs) and after
    the exact check evaluated the same input (the numpy path then reuses its terms)."""
    rng = np.random.default_rng(31)
    for trial in range(300):
        args = S.frame_case(rng, trial)
        N = args[0].shape[1]
        ref, new = mv.FrameState(*args), mv.FrameState(*args, kernels=fk)
        U0 = (0.3, 1.0, 3.0)[trial % 3] * rng.uniform(-1.0, 1.0, (2, N))
        if trial % 4 == 0:
            U0[:, : N // 2] = (0.0, -0.0)[trial % 8 // 4]
        points = [{}, {"U0": U0}, {"U0": U0, "cut": True}, {"U0": ref.Ub, "cut": True}]
        for kw in points:
            _same_rows(ref.rows(**kw), new.rows(**kw), (trial, kw))
        # the numpy path's memo: check, then cut at the same input
        check = mv.FrameCheck(*args[:11], args[12], state=ref)
        check.margin(U0)
        _same_rows(ref.rows(U0, cut=True), new.rows(U0, cut=True), (trial, "memo"))


def test_frame_margin_kernel_nan_and_views(fk):
    """A NaN fails its own input only (-inf); strided and read-only inputs give the same."""
    rng = np.random.default_rng(4)
    args = S.frame_case(rng, 2)
    ref, new = _checks(args, fk)
    N = args[0].shape[1]
    Us = rng.uniform(-0.5, 0.5, (4, 2, N))
    Us[1, 1, -1] = np.nan
    Us[3, 0, 0] = np.inf
    with np.errstate(invalid="ignore"):
        a = ref.margin(Us)
    b = new.margin(Us)
    assert _same(a, b) and b[1] == -np.inf and np.isfinite(b[[0, 2]]).all()
    big = np.zeros((4, 2, 2 * N))
    big[:, :, ::2] = Us
    view = big[:, :, ::2]
    assert _same(new.margin(view), a)
    Us.setflags(write=False)
    assert _same(new.margin(Us), a) and _same(new.margin(Us[2]), a[2])


def test_frame_margin_kernel_sees_a_changed_expression(fk, monkeypatch):
    """The comparison above can fail: the rows' targets changed in their last bit change the
    margins."""
    rng = np.random.default_rng(7)
    args = S.frame_case(rng, 4)
    ref, new = _checks(args, fk)
    Us = rng.uniform(-1.0, 1.0, (7, 2, args[0].shape[1]))
    kargs = list(new._kargs)
    kargs[-2:] = [np.nextafter(x, np.inf) for x in kargs[-2:]]  # t_p, t_o one ulp up
    new._kargs = tuple(kargs)
    assert not _same(ref.margin(Us), new.margin(Us))


MOVING = [
    ("swap_moving", 6, 200, "zoh"),
    ("swap_chase", 6, 150, "zoh"),
    pytest.param("swap_moving", 6, 500, "euler", marks=pytest.mark.slow),
    pytest.param("swap_moving", 50, 60, "zoh", marks=pytest.mark.slow),
]


@pytest.mark.parametrize(("kind", "n", "steps", "integ"), MOVING)
def test_closed_loop_moving_numba_equals_previous_implementation(fk, kind, n, steps, integ):
    twins = []

    def make(**options):
        twins.append(T.Twin(kernels="numba", **options))
        return twins[-1]

    S.run(kind, n=n, steps=steps, integrator=integ, make_filter=make)
    (twin,) = twins
    assert twin.new.kernels_in_use == "numba"
    assert twin.calls == steps and twin.bit_equal == twin.calls, (twin.max_du, twin.max_dh)
    assert twin.statuses.get("optimal", 0) > 0, twin.statuses


def test_frame_kernels_copy_as_themselves_and_pickle_as_a_reload(fk):
    """A frame state holding the kernels can be deep-copied and pickled (the kernels are one
    object per process)."""
    import copy
    import pickle

    assert copy.copy(fk) is fk and copy.deepcopy(fk) is fk
    assert pickle.loads(pickle.dumps(fk)) is fk
    args = S.frame_case(np.random.default_rng(1), 1)
    st = pickle.loads(pickle.dumps(mv.FrameState(*args, kernels=fk)))
    assert st._kern is fk and _same(st.h_p, mv.FrameState(*args).h_p)
