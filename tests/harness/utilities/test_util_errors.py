"""Bad input to harness.utilities: named errors that say which argument, what, and what was
expected (rps asserts, or fails deep inside numpy)."""

import numpy as np
import pytest

from formation.errors import (
    ConfigError,
    HarnessError,
    NonFiniteError,
    RangeError,
    RobotIdError,
    ShapeError,
    SolverError,
)
from harness.utilities import barrier_certificates as hb
from harness.utilities import controllers as hc
from harness.utilities import graph as hg
from harness.utilities import misc as hm
from harness.utilities import transformations as ht

POSES = np.zeros((3, 4))
DXU = np.zeros((2, 4))


@pytest.mark.parametrize(
    ("factory", "kwargs", "error", "match"),
    [
        (
            ht.create_si_to_uni_dynamics,
            {"linear_velocity_gain": 0},
            RangeError,
            r"create_si_to_uni_dynamics: linear_velocity_gain must be > 0.0, got 0.0",
        ),
        (
            ht.create_si_to_uni_mapping,
            {"angular_velocity_limit": -1},
            RangeError,
            r"create_si_to_uni_mapping: angular_velocity_limit must be >= 0.0, got -1.0",
        ),
        (
            ht.create_uni_to_si_dynamics,
            {"projection_distance": float("nan")},
            NonFiniteError,
            r"projection_distance must be finite, got nan",
        ),
        (
            hb.create_single_integrator_barrier_certificate,
            {"safety_radius": 0.1},
            RangeError,
            r"safety_radius must be >= 0.12, got 0.1",
        ),
        (
            hb.create_unicycle_barrier_certificate,
            {"magnitude_limit": 0.3},
            RangeError,
            r"magnitude_limit must be <= 0.2, got 0.3",
        ),
        (
            hb.create_unicycle_barrier_certificate_with_boundary,
            {"barrier_gain": "100"},
            RangeError,
            r"barrier_gain must be a real number, got '100'",
        ),
        (
            hb.create_unicycle_barrier_certificate_with_boundary,
            {"boundary_points": [1.6, -1.6, -1, 1]},
            ShapeError,
            r"boundary_points must be \[x_min, x_max, y_min, y_max\] with x_min < x_max",
        ),
        (
            hb.create_si_barrier_certificate_with_boundary,
            {"boundary_points": [0, 1, 2]},
            ShapeError,
            r"boundary_points must have shape \(4\), got shape \(3,\)",
        ),
        (
            hb.create_unicycle_differential_drive_barrier_certificate,
            {"max_num_robots": 0},
            RangeError,
            r"max_num_robots must be an integer in \[1, inf\], got 0",
        ),
        (
            hc.create_si_position_controller,
            {"velocity_magnitude_limit": -0.1},
            RangeError,
            r"velocity_magnitude_limit must be >= 0.0, got -0.1",
        ),
        (
            hc.create_hybrid_unicycle_pose_controller,
            {"rotation_error": np.inf},
            NonFiniteError,
            r"rotation_error must be finite, got inf",
        ),
        (
            hm.generate_initial_conditions,
            {"N": 0},
            RangeError,
            r"generate_initial_conditions: N must be an integer in \[1, inf\], got 0",
        ),
        (
            hm.generate_initial_conditions,
            {"N": 3, "rng": 7},
            RangeError,
            r"rng must be a numpy.random.Generator or RandomState, got int",
        ),
        (hg.completeGL, {"N": 2.0}, RangeError, r"completeGL: N must be an integer, got 2.0"),
        (
            hg.random_connectedGL,
            {"v": 4, "e": -1},
            RangeError,
            r"random_connectedGL: e must be an integer in \[0, inf\], got -1",
        ),
    ],
)
def test_bad_parameters(factory, kwargs, error, match):
    with pytest.raises(error, match=match) as info:
        factory(**kwargs)
    assert isinstance(info.value, HarnessError)


@pytest.mark.parametrize(
    ("fn", "args", "error", "match"),
    [
        (
            ht.create_si_to_uni_mapping()[0],
            (np.zeros((3, 4)), POSES),
            ShapeError,
            r"si_to_uni_dyn: dxi must have shape \(2, any\), got shape \(3, 4\)",
        ),
        (
            ht.create_si_to_uni_mapping()[1],
            (np.zeros(3),),
            ShapeError,
            r"uni_to_si_states: poses must have shape \(3, any\), got shape \(3,\)",
        ),
        (
            ht.create_uni_to_si_dynamics(),
            (np.zeros((2, 3)), POSES),
            ShapeError,
            r"uni_to_si_dyn: dxu and poses must have the same number of columns",
        ),
        (
            hb.create_unicycle_barrier_certificate_with_boundary(),
            (np.array([[0.1, np.nan, 0, 0], [0, 0, 0, 0]]), POSES),
            NonFiniteError,
            r"dxu must be finite, got nan at index \(0, 1\)",
        ),
        (
            hb.create_single_integrator_barrier_certificate(),
            ("fast", np.zeros((2, 1))),
            ShapeError,
            r"dxi must be a numeric array, got 'fast'",
        ),
        (
            hb.create_uni_barrier_certificate_with_boundary(),
            (DXU, POSES, np.zeros((3, 2))),
            ShapeError,
            r"obstacles must have shape \(2, any\), got shape \(3, 2\)",
        ),
        (
            hb.create_unicycle_differential_drive_barrier_certificate(max_num_robots=2),
            (DXU, POSES),
            RangeError,
            r"at most max_num_robots=2 robots, got 4 columns",
        ),
        (
            hc.create_si_position_controller(),
            (np.zeros((2, 4)), np.zeros((2, 5))),
            ShapeError,
            r"xi and positions must have the same number of columns",
        ),
        (
            hc.create_hybrid_unicycle_pose_controller(),
            (POSES, POSES, np.ones(3)),
            ShapeError,
            r"input_approach_state must have one entry per robot \(4\), got shape \(3,\)",
        ),
        (
            hm.at_pose,
            (POSES, np.zeros((2, 4))),
            ShapeError,
            r"at_pose: poses must have shape \(3, any\), got shape \(2, 4\)",
        ),
        (
            hg.topological_neighbors,
            (np.zeros((3, 2)), 0),
            ShapeError,
            r"L must be square \(N, N\), got shape \(3, 2\)",
        ),
        (
            hg.topological_neighbors,
            (hg.completeGL(3), 1.0),
            RobotIdError,
            r"agent must be an integer index, got 1.0",
        ),
        (hm.determine_font_size, (object(), 0.1), ConfigError, r"no axes"),
    ],
)
def test_bad_arrays(fn, args, error, match):
    with pytest.raises(error, match=match):
        fn(*args)


def test_solver_errors_name_the_solver():
    with pytest.raises(SolverError, match=r"solver must be a qpsolvers solver name or a callable"):
        hb.create_si_barrier_certificate(solver=3)
    with pytest.raises(SolverError, match="solver_options must be a mapping"):
        hb.create_si_barrier_certificate(solver_options=[("eps_abs", 1)])

    def broken(P, q, G, h, lb, ub):
        raise ValueError("boom")

    with pytest.raises(SolverError, match=r"the solver callable raised ValueError\('boom'\)"):
        hb.create_si_barrier_certificate(solver=broken)(np.zeros((2, 2)), np.eye(2))


def test_errors_are_also_builtin_errors():
    with pytest.raises(ValueError):
        ht.create_si_to_uni_dynamics(-1)
    with pytest.raises(IndexError):
        hg.delta_disk_neighbors(POSES, 9, 0.1)
