"""Resolve a validated config into the explicit data a script needs (shapes, starts, sheet).

``resolve_config`` adds ``target.points`` (the desired shape P_d, (2, N) as nested lists),
``initial.positions`` (Fig. 1: P(0), (2, N)) or ``initial.poses`` (Robotarium: (3, N) unicycle
poses whose projected points are P(0)), and ``script``. The result stays plain JSON-able data.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from formation.errors import ConfigError, HarnessError, UnknownOptionError

__all__ = [
    "DEFAULT_SCRIPTS",
    "build_sheet",
    "check_safety_options",
    "desired_shape",
    "resolve_config",
    "rotation",
    "single_variable_start",
]

DEFAULT_SCRIPTS = {
    "double_integrator": "experiments.scripts.double_integrator_uncoupling",
    "robotarium": "experiments.scripts.robotarium_transport",
}

_S = np.array([[0.0, -1.0], [1.0, 0.0]])


def rotation(theta: float) -> np.ndarray:
    """R(θ) (2, 2), counter-clockwise by ``theta`` [rad]."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def _centred(P: np.ndarray) -> np.ndarray:
    return P - P.mean(axis=1, keepdims=True)


def build_sheet(config: dict[str, Any]):
    """The sheet model of ``config["sheet"]`` (MassSpringSheet or ArapSheet) for N robots.

    Raises
    ------
    ConfigError
        If the sheet model rejects ``sheet.options`` (the message names the config key).
    """
    from robot_models.sheet import ArapSheet, MassSpringSheet, rectangle_mesh

    sheet = config["sheet"]
    where = config.get("_source", config["id"])
    cls = MassSpringSheet if sheet["model"] == "mass_spring" else ArapSheet
    try:
        mesh = rectangle_mesh(sheet["width_m"], sheet["height_m"], sheet["nx"], sheet["ny"])
    except HarnessError as exc:
        raise ConfigError(f"{where}: sheet: {exc}") from None
    try:
        return cls(mesh, config["n_robots"], **sheet["options"])
    except UnknownOptionError as exc:
        raise UnknownOptionError(f"{where}: sheet.options: {exc}") from None
    except HarnessError as exc:
        raise ConfigError(f"{where}: sheet.options: {exc}") from None


def check_safety_options(config: dict[str, Any]) -> None:
    """Build the safety filter once so a bad ``safety.options`` fails here, naming the file.

    Checked whether or not ``safety.enabled``: a typo in a disabled section would otherwise
    surface only when someone turns it on.

    Raises
    ------
    ConfigError
        Wrapping the filter's own message (unknown option with a hint, bad value).
    """
    if config.get("kind") != "robotarium":
        return
    from formation.safety import SafetyFilter

    where = config.get("_source", config["id"])
    opts = config["safety"]["options"]
    radii = [float(ob["radius_m"]) for ob in config.get("obstacles", [])]
    for name in ("obstacle_d_min", "sheet_d_min"):
        value = opts.get(name)
        if value is not None and radii and float(value) <= max(radii):
            k = int(np.argmax(radii))
            raise ConfigError(
                f"{where}: safety.options.{name}: {value} m is not above the radius "
                f"{radii[k]} m of obstacles.{k}; an explicit D_min must exceed every obstacle's "
                f"radius (leave {name} out to derive it from each obstacle's radius)"
            )
    try:
        SafetyFilter(**opts)
    except UnknownOptionError as exc:
        raise UnknownOptionError(f"{where}: safety.options: {exc}") from None
    except HarnessError as exc:
        raise ConfigError(f"{where}: safety.options: {exc}") from None


def desired_shape(
    target: dict[str, Any], rest_grasp_xy: np.ndarray, where: str = "<config>"
) -> np.ndarray:
    """The desired shape P_d (2, N) [m], centred: the given points or the rest grasp layout,
    mapped by ``linear_map`` and then tapered into a trapezoid by ``taper``.

    Raises
    ------
    ConfigError
        If the shape is degenerate (coincident or collinear points, see
        :func:`experiments.config.shape_degeneracy`), naming ``where`` (the config file) and
        the key at fault: ``target.shape`` (or the sheet's grasp layout when it is null),
        ``target.linear_map`` when the map makes it degenerate, ``target.taper`` only when the
        taper does.
    """
    from experiments.config import shape_degeneracy

    given = target["shape"] is not None
    base = np.asarray(target["shape"], float).T if given else np.asarray(rest_grasp_xy, float)
    source = "target.shape" if given else "the sheet's grasp layout (target.shape is null)"
    problem = shape_degeneracy(base)
    if problem:
        raise ConfigError(f"{where}: {source}: degenerate target shape: {problem}")
    P = np.asarray(target["linear_map"], float) @ _centred(base)
    problem = shape_degeneracy(P)
    if problem:
        raise ConfigError(
            f"{where}: target.linear_map: degenerate target shape after the map: {problem}"
        )
    taper = target["taper"]
    if taper:
        y = P[1]
        span = y.max() - y.min()
        if span <= 0:  # unreachable after the checks above: a 2-D shape has extent along y
            raise ConfigError(f"{where}: target.taper: the shape has no extent along y")
        P = P.copy()
        P[0] *= 1.0 - taper * (y - y.min()) / span
        problem = shape_degeneracy(P)
        if problem:
            raise ConfigError(
                f"{where}: target.taper: degenerate target shape after the taper: {problem}"
            )
    return _centred(P)


def _similarity(Q: np.ndarray, Pdb: np.ndarray) -> np.ndarray:
    """The Procrustes similarity H = h1 I + h2 S fitting Q_b ≈ H P_db (eq. 4), (2, 2)."""
    Qb = _centred(Q)
    cs = float(np.sum(Pdb * Pdb))
    h1 = float(np.sum(Qb * Pdb)) / cs
    h2 = float(np.sum(Qb * (_S @ Pdb))) / cs
    return h1 * np.eye(2) + h2 * _S


def single_variable_start(
    Pd: np.ndarray, target: dict[str, Any], initial: dict[str, Any], where: str = "<config>"
) -> np.ndarray:
    """P(0) (2, N) [m] that differs from P_T = s_d R(θ_d) P_db + g_d 1ᵀ in one variable only.

    Method-notes §E.1: rotation ``R(θ_d + θ0) s_d P_db``, scale ``s0 s_d R(θ_d) P_db``,
    translation ``P_T + Δg 1ᵀ``, shape ``s_d R(θ_d) H'⁻¹ (D P_db + Oᵀ)`` with ``O`` the optional
    ``offsets`` (N, 2) [m] and ``H'`` the similarity (eq. 4) of that deformed shape, so that
    H(0) = s_d R(θ_d) and γ(0) > 0.
    """
    Pdb = _centred(np.asarray(Pd, float))
    g_d = np.asarray(target["g_d"], float)[:, None]
    s_d, th_d = target["s_d"], target["theta_d"]
    scenario = initial["scenario"]
    if scenario == "rotation":
        return s_d * rotation(th_d + initial["theta0_rad"]) @ Pdb + g_d
    if scenario == "scale":
        return initial["s0"] * s_d * rotation(th_d) @ Pdb + g_d
    if scenario == "translation":
        return s_d * rotation(th_d) @ Pdb + g_d + np.asarray(initial["delta_g"], float)[:, None]
    D = np.asarray(initial["deformation"], float)
    deformed = D @ Pdb
    if initial.get("offsets") is not None:  # a non-affine part (E_gamma modes, not E_GH)
        deformed = _centred(deformed + np.asarray(initial["offsets"], float).T)  # g(0) = g_d
    H = _similarity(deformed, Pdb)
    if abs(np.linalg.det(H)) < 1e-12:
        raise ConfigError(
            f"{where}: initial.deformation: the deformed shape has no similarity part (s = 0); "
            "expected a deformation that keeps some scale and rotation"
        )
    return s_d * rotation(th_d) @ np.linalg.solve(H, deformed) + g_d


def resolve_config(config: dict[str, Any], sheet=None) -> dict[str, Any]:
    """Return a copy of the validated ``config`` with the explicit shapes and initial state.

    Parameters
    ----------
    config
        Output of :func:`experiments.config.validate_config`.
    sheet
        The sheet model (built from the config when ``None``); only ``rest_grasp_xy`` is read.
    """
    out = copy.deepcopy(config)
    if sheet is None:
        sheet = build_sheet(config)
    rest = np.asarray(sheet.rest_grasp_xy, float)
    n = config["n_robots"]
    if rest.shape != (2, n):
        raise ConfigError(
            f"{config['id']}: sheet grasp layout has shape {rest.shape}, expected (2, {n})"
        )
    Pd = desired_shape(config["target"], rest, config.get("_source", config["id"]))
    out["target"]["points"] = Pd.tolist()
    out["script"] = config["script"] or DEFAULT_SCRIPTS[config["kind"]]
    if config["kind"] == "double_integrator":
        where = config.get("_source", config["id"])
        P0 = single_variable_start(Pd, config["target"], config["initial"], where)
        out["initial"]["positions"] = P0.tolist()
    else:
        ini = config["initial"]
        P0 = rotation(ini["rotation_rad"]) @ _centred(rest) + np.asarray(ini["centroid"])[:, None]
        heading = np.full(n, float(ini["heading_rad"]))
        ell = config["robotarium"]["projection_distance_m"]
        poses = np.vstack([P0[0] - ell * np.cos(heading), P0[1] - ell * np.sin(heading), heading])
        out["initial"]["positions"] = P0.tolist()
        out["initial"]["poses"] = poses.tolist()
        ratio = config["safety"]["d_max_ratio"]
        if ratio is not None:
            given = {"d_max", "links"} & set(config["safety"]["options"])
            if given:
                raise ConfigError(
                    f"{config.get('_source', config['id'])}: safety: d_max_ratio sets "
                    f"options.d_max and options.links; remove options.{sorted(given)[0]}"
                )
            # explicit links, so each D_max is paired with its link whatever the filter's default
            out["safety"]["options"]["links"] = [[i, (i + 1) % n] for i in range(n)]
            out["safety"]["options"]["d_max"] = (ratio * _link_rest_lengths(rest)).tolist()
        opts = out["safety"]["options"]
        if opts.get("cbf_form", "backup") in ("backup", "sampled") and "sample_time" not in opts:
            # the discrete-time forms need the control period: the experiment's step
            opts["sample_time"] = float(config["dt_s"])
        check_safety_options(out)
    return out


def _link_rest_lengths(rest: np.ndarray) -> np.ndarray:
    """Rest distances [m] (N,) between contour-consecutive grasp points (i, i+1 mod N)."""
    return np.linalg.norm(np.roll(rest, -1, axis=1) - rest, axis=0)
