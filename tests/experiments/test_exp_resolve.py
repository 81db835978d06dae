import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from experiments.config import load_config
from experiments.registry import EXPERIMENTS
from experiments.resolve import desired_shape, resolve_config, rotation, single_variable_start
from formation import variables
from formation.errors import ConfigError

# A hexagon-like layout (2, 6) [m]: the corners and side midpoints of a 1 x 1 square.
SQUARE6 = np.array([[-0.5, 0.5, 0.5, 0.5, -0.5, -0.5], [-0.5, -0.5, 0.0, 0.5, 0.5, 0.0]])
TARGET = {"g_d": [0.3, -0.2], "s_d": 1.2, "theta_d": 0.4}


def _start(scenario, **kw):
    initial = {
        "scenario": scenario,
        "delta_g": [0.0, 0.0],
        "theta0_rad": 0.0,
        "s0": 1.0,
        "deformation": [[1.0, 0.0], [0.0, 1.0]],
    }
    initial.update(kw)
    return single_variable_start(SQUARE6, TARGET, initial)


def _vars(P):
    return variables(P, np.zeros_like(P), SQUARE6)


def test_rotation_start_changes_theta_only():
    fv = _vars(_start("rotation", theta0_rad=2.9))
    assert fv.theta == pytest.approx(0.4 + 2.9 - 2 * np.pi)  # wrapped into (-pi, pi]
    assert fv.s == pytest.approx(1.2)
    np.testing.assert_allclose(fv.g, TARGET["g_d"], atol=1e-15)
    assert fv.gamma == pytest.approx(0.0, abs=1e-28)


def test_scale_start_changes_s_only():
    fv = _vars(_start("scale", s0=0.6))
    assert fv.s == pytest.approx(0.6 * 1.2)
    assert fv.theta == pytest.approx(0.4)
    np.testing.assert_allclose(fv.g, TARGET["g_d"], atol=1e-15)
    assert fv.gamma == pytest.approx(0.0, abs=1e-28)


def test_translation_start_changes_g_only():
    fv = _vars(_start("translation", delta_g=[-1.5, 1.0]))
    np.testing.assert_allclose(fv.g, [0.3 - 1.5, -0.2 + 1.0], atol=1e-15)
    assert (fv.s, fv.theta) == pytest.approx((1.2, 0.4))
    assert fv.gamma == pytest.approx(0.0, abs=1e-28)


@given(
    a=st.floats(0.6, 1.6),
    b=st.floats(0.6, 1.6),
    shear=st.floats(-0.4, 0.4),
)
def test_shape_start_changes_gamma_only(a, b, shear):
    D = [[a, shear], [0.0, b]]
    fv = _vars(_start("shape", deformation=D))
    assert fv.s == pytest.approx(1.2, rel=1e-12)
    assert fv.theta == pytest.approx(0.4, abs=1e-12)
    np.testing.assert_allclose(fv.g, TARGET["g_d"], atol=1e-14)
    # gamma is the least-squares residual of the affine part that is not a similarity
    Dm = np.array(D)
    similar = abs(Dm[0, 1]) < 1e-9 and abs(a - b) < 1e-9
    assert (fv.gamma > 0) or similar


def test_shape_start_known_gamma():
    # D = diag(1.25, 0.8) on the centred layout; H' = h1 I with h1 = tr(D Pb Pb^T) / tr(Pb Pb^T).
    Pb = SQUARE6 - SQUARE6.mean(1, keepdims=True)
    sxx, syy = np.sum(Pb[0] ** 2), np.sum(Pb[1] ** 2)
    h1 = (1.25 * sxx + 0.8 * syy) / (sxx + syy)
    # gamma = 1/2 || s_d R (D/h1 - I) Pb ||^2
    #       = 1/2 s_d^2 [ (1.25/h1 - 1)^2 sxx + (0.8/h1 - 1)^2 syy ]
    gamma = 0.5 * 1.2**2 * ((1.25 / h1 - 1) ** 2 * sxx + (0.8 / h1 - 1) ** 2 * syy)
    fv = _vars(_start("shape", deformation=[[1.25, 0.0], [0.0, 0.8]]))
    assert fv.gamma == pytest.approx(gamma, rel=1e-12)


def test_desired_shape_taper_known_answer():
    rect = np.array([[-0.2, 0.2, 0.2, -0.2], [-0.3, -0.3, 0.3, 0.3]])
    Pd = desired_shape({"shape": None, "linear_map": [[1, 0], [0, 1]], "taper": 0.5}, rect)
    # bottom keeps 0.4 m, top shrinks to 0.2 m; then the centroid is removed (y unchanged: 0)
    raw = np.array([[-0.2, 0.2, 0.1, -0.1], [-0.3, -0.3, 0.3, 0.3]])
    np.testing.assert_allclose(Pd, raw - raw.mean(1, keepdims=True), atol=1e-15)


def test_desired_shape_linear_map_and_points():
    pts = {
        "shape": [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]],
        "linear_map": [[0, -1], [1, 0]],
        "taper": 0.0,
    }
    Pd = desired_shape(pts, np.zeros((2, 3)))
    base = np.array([[1.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    base -= base.mean(1, keepdims=True)
    np.testing.assert_allclose(Pd, rotation(np.pi / 2) @ base, atol=1e-15)


@pytest.mark.parametrize("eid", ["fig2-transport-v1", "fig3-obstacles-v1"])
def test_robotarium_poses_project_onto_the_start(eid):
    cfg = resolve_config(load_config(EXPERIMENTS[eid].config).data)
    x = np.array(cfg["initial"]["poses"])
    ell = cfg["robotarium"]["projection_distance_m"]
    proj = x[:2] + ell * np.vstack([np.cos(x[2]), np.sin(x[2])])
    P0 = np.array(cfg["initial"]["positions"])
    np.testing.assert_allclose(proj, P0, atol=1e-15)
    np.testing.assert_allclose(P0.mean(1), cfg["initial"]["centroid"], atol=1e-15)


def test_fig3_links_and_d_max_from_ratio():
    cfg = resolve_config(load_config(EXPERIMENTS["fig3-obstacles-v1"].config).data)
    opts = cfg["safety"]["options"]
    assert opts["links"] == [[0, 1], [1, 2], [2, 3], [3, 0]]
    P0 = np.array(cfg["initial"]["positions"])
    rest = np.linalg.norm(P0[:, [1, 2, 3, 0]] - P0, axis=0)  # the start is the undeformed sheet
    np.testing.assert_allclose(opts["d_max"], 1.15 * rest, rtol=1e-12)
    assert sorted(np.round(rest, 12)) == [0.45, 0.45, 0.56, 0.56]


def test_bad_sheet_option_names_file_and_key():
    from formation.errors import UnknownOptionError

    path = EXPERIMENTS["fig1-scale-v1"].config
    data = load_config(path, ["sheet.options.stiffnes=3"]).data
    data["_source"] = str(path)
    with pytest.raises(
        UnknownOptionError,
        match=r"fig1-scale-v1\.yaml: sheet\.options: .*"
        r"'stiffnes' \(did you mean 'stiffness'\?\)",
    ):
        resolve_config(data)
    data = load_config(path, ["sheet.options.stiffness=-3"]).data
    with pytest.raises(ConfigError, match=r"sheet\.options: stiffness must be > 0"):
        resolve_config(data)


def test_bad_safety_option_names_the_key():
    path = EXPERIMENTS["fig3-obstacles-v1"].config
    data = load_config(path, ["safety.options.accel_mx=0.3"]).data
    with pytest.raises(TypeError, match=r"safety\.options: .*accel_mx.*did you mean 'accel_max'"):
        resolve_config(data)


def test_bad_safety_option_is_refused_even_when_the_filter_is_off():
    path = EXPERIMENTS["fig2-transport-v1"].config
    data = load_config(path, ["safety.options.solver=piqq"]).data
    assert data["safety"]["enabled"] is False
    with pytest.raises(ConfigError, match=r"safety\.options: solver .*did you mean 'piqp'"):
        resolve_config(data)


def test_zero_gain_is_refused_at_load_naming_the_file_and_key():
    path = EXPERIMENTS["fig2-transport-v1"].config
    with pytest.raises(ConfigError, match=r"^--set gains\.k1g=0: expected a value > 0"):
        load_config(path, ["gains.k1g=0"])
    assert load_config(path, ["gains.alphaG=0"]).data["gains"]["alphaG"] == 0.0


def test_shape_start_with_non_affine_offsets_known_gamma():
    # O orthogonal to every affine map of SQUARE6 (rows sum to 0, orthogonal to x and y): the
    # similarity of P_db + O^T is the identity, so gamma = 1/2 s_d^2 sum |O|^2 exactly.
    O = np.array([[-0.075, 0], [0.075, 0], [-0.15, 0], [0.075, 0], [-0.075, 0], [0.15, 0]])
    Pb = SQUARE6 - SQUARE6.mean(1, keepdims=True)
    assert np.allclose(O.T @ np.vstack([Pb, np.ones(6)]).T, 0.0)
    fv = _vars(_start("shape", offsets=O.tolist()))
    assert fv.gamma == pytest.approx(0.5 * 1.2**2 * np.sum(O**2), rel=1e-12)
    assert fv.s == pytest.approx(1.2, rel=1e-12)
    assert fv.theta == pytest.approx(0.4, abs=1e-12)
    np.testing.assert_allclose(fv.g, TARGET["g_d"], atol=1e-14)


def test_shape_start_offsets_keep_only_gamma_for_any_displacement():
    rng = np.random.default_rng(3)
    O = 0.1 * rng.standard_normal((6, 2))
    fv = _vars(_start("shape", deformation=[[1.1, 0.1], [0.0, 0.9]], offsets=O.tolist()))
    assert fv.s == pytest.approx(1.2, rel=1e-12) and fv.theta == pytest.approx(0.4, abs=1e-12)
    np.testing.assert_allclose(fv.g, TARGET["g_d"], atol=1e-14)
    assert fv.gamma > 0


def test_offsets_must_have_one_point_per_robot(tmp_path):
    import yaml

    raw = yaml.safe_load(EXPERIMENTS["fig1-shape-v1"].config.read_text())
    raw["initial"]["offsets"] = [[0.0, 0.0]] * 5
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="initial.offsets: expected n_robots = 6 points, got 5"):
        load_config(path)


def test_shape_affine_second_case_config_loads_and_differs_only_in_the_start():
    from experiments.registry import CONFIG_DIR

    affine = load_config(CONFIG_DIR / "fig1-shape-affine-v1.yaml").data
    main = load_config(EXPERIMENTS["fig1-shape-v1"].config).data
    assert affine["initial"]["deformation"] == [[1.25, 0.0], [0.0, 0.8]]
    assert affine["initial"]["offsets"] is None
    for key in ("gains", "target", "sheet", "dt_s", "duration_s", "integrator"):
        assert affine[key] == main[key], key
