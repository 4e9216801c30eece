"""Kinematic fitting (core/fit.py) on simulated motion of every constraint type.

Ground truth comes from the independent simulator (core/sim): its report parameters,
turned into ``alpha`` with the model's ``alpha_from_report``, must satisfy the
constraint exactly on noise-free motion, and ``fit_model`` must recover them.
Directions are compared up to sign (docs/format.md), plane offsets after aligning
the sign of the normal, and axis lines by their distance where the motion happens.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from cgi_infer.core.errors import CoreError
from cgi_infer.core.fit import (
    batch_from_samples,
    fit_model,
    fit_sample_indices,
    objective,
)
from cgi_infer.core.models import MODELS, PoseBatch
from cgi_infer.core.sim import (
    CONSTRAINT_TYPES,
    NoiseModel,
    SimulatedSegment,
    SimulationOptions,
    simulate_segment,
)
from tests.contract import CONTRACT_PARAMETERS, DIRECTION_PARAMETERS

NOISE_FREE = SimulationOptions(noise=NoiseModel.none(), duration_s=4.0)
DEFAULT_NOISE = SimulationOptions()  # 0.1 mm, 5e-4 rad, 1e-3 m/s, 5e-3 rad/s, 6 s at 120 Hz
SEEDS = [0, 1, 2, 3, 4]


def simulate(constraint: str, seed: int, options: SimulationOptions) -> SimulatedSegment:
    return simulate_segment(constraint, np.random.default_rng(seed), options)


def true_alpha(sim: SimulatedSegment) -> np.ndarray:
    model = MODELS[sim.constraint]
    ref = (sim.truth.position[0], sim.truth.quat_xyzw[0])
    return model.alpha_from_report(sim.params, reference_pose=ref)


def angle_deg(a: Any, b: Any) -> float:
    """Angle between two directions up to sign (degrees)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = abs(float(a @ b)) / float(np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(min(1.0, c))))


def line_distance(p_true: Any, d_true: Any, p_fit: Any, d_fit: Any, near: np.ndarray) -> float:
    """Distance (m) from the true line's point nearest ``near`` to the fitted line.

    Two nearly parallel lines have no useful closest-approach distance; what matters is
    how far apart they are where the object moves (``near`` = mean position).
    """
    p_true, p_fit = np.asarray(p_true, float), np.asarray(p_fit, float)
    d_true = np.asarray(d_true, float) / np.linalg.norm(d_true)
    d_fit = np.asarray(d_fit, float) / np.linalg.norm(d_fit)
    c = p_true + ((near - p_true) @ d_true) * d_true
    rel = c - p_fit
    return float(np.linalg.norm(rel - (rel @ d_fit) * d_fit))


def parameter_errors(sim: SimulatedSegment, fitted: dict[str, Any]) -> dict[str, float]:
    """Errors of fitted report parameters against the simulation's: degrees for
    directions, metres for points, offsets and radii."""
    truth: dict[str, Any] = dict(sim.params)
    near = sim.truth.position.mean(axis=0)
    errors: dict[str, float] = {}
    for key in ("plane_normal_world", "axis_direction_world", "normal_body",
                "line_direction_world"):
        if key in truth:
            errors[key] = angle_deg(fitted[key], truth[key])
    if "plane_offset" in truth:
        sign = np.sign(np.dot(fitted["plane_normal_world"], truth["plane_normal_world"]))
        errors["plane_offset"] = abs(sign * fitted["plane_offset"] - float(truth["plane_offset"]))
    if "rotation_vector_world" in truth:  # rigid: the angle between the orientations
        from cgi_infer.core.rotations import matrices_from_rotvecs, rotvecs_from_matrices

        rel = (matrices_from_rotvecs(np.asarray(fitted["rotation_vector_world"], float))
               @ matrices_from_rotvecs(np.asarray(truth["rotation_vector_world"], float)).T)
        errors["rotation_vector_world"] = float(np.degrees(np.linalg.norm(
            rotvecs_from_matrices(rel))))
    for key in ("point_world", "point_body", "position_world"):
        if key in truth:
            errors[key] = float(np.linalg.norm(np.subtract(fitted[key], truth[key])))
    if "axis_point_world" in truth:
        errors["axis_point_world"] = line_distance(
            truth["axis_point_world"], truth["axis_direction_world"],
            fitted["axis_point_world"], fitted["axis_direction_world"], near)
    if "line_point_world" in truth:
        errors["line_point_world"] = line_distance(
            truth["line_point_world"], truth["line_direction_world"],
            fitted["line_point_world"], fitted["line_direction_world"], near)
    if "radius" in truth:
        errors["radius"] = abs(float(fitted["radius"]) - float(truth["radius"]))
    if "pitch_m_per_rad" in truth:  # m/rad: compared in metres per radian of turn
        errors["pitch_m_per_rad"] = abs(float(fitted["pitch_m_per_rad"])
                                        - float(truth["pitch_m_per_rad"]))
    return errors


EXPECTED_KEYS = CONTRACT_PARAMETERS
DIRECTION_KEYS = DIRECTION_PARAMETERS | {"rotation_vector_world"}  # in degrees


def assert_recovered(sim: SimulatedSegment, fitted: dict[str, Any], deg: float, metres: float
                     ) -> None:
    errors = parameter_errors(sim, fitted)
    assert set(errors) == EXPECTED_KEYS[sim.constraint]
    bad = {k: e for k, e in errors.items() if e > (deg if k in DIRECTION_KEYS else metres)}
    assert not bad, f"{sim.constraint}: errors above tolerance {bad} (all: {errors})"


# -- the true parameters satisfy the constraint -----------------------------------------


@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
@pytest.mark.parametrize("seed", SEEDS)
def test_true_parameters_satisfy_constraint_on_noise_free_motion(constraint: str, seed: int
                                                                 ) -> None:
    sim = simulate(constraint, seed, NOISE_FREE)
    model = MODELS[constraint]
    batch = batch_from_samples(sim.truth)
    alpha = true_alpha(sim)
    ev = model.evaluate(batch, alpha)
    assert np.max(np.abs(ev.phi), initial=0.0) < 1e-9
    assert np.max(np.abs(ev.delta_phi), initial=0.0) < 1e-9
    pres, _ = model.parameter_equations(alpha)
    assert np.all(np.abs(pres) < 1e-9)
    assert np.max(model.kinematic_error(batch, alpha)) < 1e-9
    assert np.max(model.orientation_error(batch, alpha, 0.1)) < 1e-9
    # And the report round trip is the identity.
    back = model.report_parameters(alpha, batch)
    errors = parameter_errors(sim, back)
    assert set(errors) == EXPECTED_KEYS[constraint]
    assert max(errors.values(), default=0.0) < 1e-9, errors


@pytest.mark.parametrize("constraint", [c for c in CONSTRAINT_TYPES if MODELS[c].n_params])
def test_wrong_parameters_violate_the_constraint(constraint: str) -> None:
    """The check above can fail: shifted parameters leave a visible residual (every
    model with parameters; the free model has none to shift)."""
    sim = simulate(constraint, 0, NOISE_FREE)
    model = MODELS[constraint]
    batch = batch_from_samples(sim.truth)
    alpha = true_alpha(sim) + 1e-3 * np.random.default_rng(0).normal(size=model.n_params)
    ev = model.evaluate(batch, alpha)
    assert max(np.max(np.abs(ev.phi)), np.max(np.abs(ev.delta_phi))) > 1e-5


# -- parameter recovery ---------------------------------------------------------------


@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
@pytest.mark.parametrize("seed", SEEDS)
def test_fit_recovers_parameters_without_noise(constraint: str, seed: int) -> None:
    sim = simulate(constraint, seed, NOISE_FREE)
    model = MODELS[constraint]
    batch = batch_from_samples(sim.samples)
    fit = fit_model(model, batch, rng=np.random.default_rng(seed))
    assert fit.model == constraint
    assert fit.cost < 1e-12
    assert fit.n_fit_samples == len(batch)
    # Far tighter than the noisy tolerances: 0.001 deg and 10 micrometres.
    assert_recovered(sim, model.report_parameters(fit.alpha, batch), deg=1e-3, metres=1e-5)


# Regression: fit_model used to flag an exact fit (cost ~5e-29, prismatic seeds 2 and 3)
# success=False, "final run did not improve", when the final run's objective differed
# from the screened one by rounding only.
@pytest.mark.parametrize(
    ("constraint", "seed"),
    [(c, s) for c in CONSTRAINT_TYPES for s in SEEDS],
)
def test_exact_fit_reports_success(constraint: str, seed: int) -> None:
    sim = simulate(constraint, seed, NOISE_FREE)
    batch = batch_from_samples(sim.samples)
    fit = fit_model(MODELS[constraint], batch, rng=np.random.default_rng(seed))
    assert fit.cost < 1e-12
    assert fit.success, fit.message


# With the paper's objective (delta_Phi in m/s weighted like Phi in m) the simulator's
# default velocity noise (1e-3 m/s, ten times the 0.1 mm position noise) dominated the
# fit: point_on_plane seed 0 (simulator seed 100) came out with the plane offset 1.47 mm
# and the contact point 0.87 mm off although the fit beat the truth's objective. The
# core now weighs delta_Phi by velocity_weight_s (0.1 s); see the paper-weight test below.
NOISY_CASES = [(c, s) for c in CONSTRAINT_TYPES for s in SEEDS]


@pytest.mark.parametrize(("constraint", "seed"), NOISY_CASES)
def test_fit_recovers_parameters_with_default_noise(constraint: str, seed: int) -> None:
    sim = simulate(constraint, seed + 100, DEFAULT_NOISE)
    model = MODELS[constraint]
    batch = batch_from_samples(sim.samples)
    fit = fit_model(model, batch, rng=np.random.default_rng(seed))
    assert np.isfinite(fit.cost)
    # The fit is at least as good as the truth on the noisy data (it found the optimum).
    assert fit.cost <= objective(model, batch, true_alpha(sim)) * (1 + 1e-9)
    assert_recovered(sim, model.report_parameters(fit.alpha, batch), deg=0.5, metres=1e-3)


def test_paper_velocity_weight_is_worse_on_noisy_velocities() -> None:
    """The departure matters: on the segment above, the paper's weight (1 s) puts the
    pen-tip plane more than 1 mm off; the default weight recovers it within 1 mm."""
    sim = simulate("point_on_plane", 100, DEFAULT_NOISE)
    model = MODELS["point_on_plane"]
    batch = batch_from_samples(sim.samples)
    worst = {}
    for weight in (1.0, 0.1):
        fit = fit_model(model, batch, rng=np.random.default_rng(0), velocity_weight_s=weight)
        errors = parameter_errors(sim, model.report_parameters(fit.alpha, batch))
        worst[weight] = max(errors["plane_offset"], errors["point_body"])
    assert worst[1.0] > 1e-3
    assert worst[0.1] < 1e-3
    assert worst[0.1] < 0.5 * worst[1.0]


def test_bfgs_reaches_a_comparable_objective() -> None:
    sim = simulate("planar", 7, DEFAULT_NOISE)
    model = MODELS["planar"]
    batch = batch_from_samples(sim.samples)
    lm = fit_model(model, batch, optimizer="least_squares")
    bfgs = fit_model(model, batch, optimizer="bfgs")
    assert bfgs.model == lm.model == "planar"
    assert bfgs.cost <= 1.01 * lm.cost
    assert_recovered(sim, model.report_parameters(bfgs.alpha, batch), deg=0.5, metres=1e-3)


def test_random_restarts_are_counted_and_reproducible() -> None:
    sim = simulate("axial_rotation", 3, DEFAULT_NOISE)
    model = MODELS["axial_rotation"]
    batch = batch_from_samples(sim.samples)
    few = fit_model(model, batch, restarts=0, rng=np.random.default_rng(1))
    many = fit_model(model, batch, restarts=4, rng=np.random.default_rng(1))
    assert many.starts == few.starts + 4
    assert many.nfev > few.nfev
    again = fit_model(model, batch, restarts=4, rng=np.random.default_rng(1))
    np.testing.assert_array_equal(again.alpha, many.alpha)


# -- sample selection and input checks ------------------------------------------------


def test_fit_sample_indices_all_or_random_subset() -> None:
    n = 1000
    np.testing.assert_array_equal(fit_sample_indices(n, 0, np.random.default_rng(0)),
                                  np.arange(n))
    np.testing.assert_array_equal(fit_sample_indices(n, n, np.random.default_rng(0)),
                                  np.arange(n))
    np.testing.assert_array_equal(fit_sample_indices(n, -5, np.random.default_rng(0)),
                                  np.arange(n))
    a = fit_sample_indices(n, 200, np.random.default_rng(1))
    b = fit_sample_indices(n, 200, np.random.default_rng(1))
    c = fit_sample_indices(n, 200, np.random.default_rng(2))
    np.testing.assert_array_equal(a, b)  # reproducible from the seed
    assert not np.array_equal(a, c)  # but random
    for idx in (a, c):
        assert idx.size == 200
        assert np.unique(idx).size == 200
        assert np.all(np.diff(idx) > 0)  # sorted
        assert idx.min() >= 0 and idx.max() < n
    # Spread over the whole segment, not a contiguous block (paper Figure 6).
    assert a.max() - a.min() > 0.8 * n
    assert np.max(np.diff(a)) < 0.2 * n


def _batch_with(name: str, value: float) -> PoseBatch:
    sim = simulate("fixed_point", 0, NOISE_FREE)
    batch = batch_from_samples(sim.truth)
    arrays = {k: getattr(batch, k).copy() for k in ("r", "A", "v", "omega")}
    arrays[name].reshape(-1)[7] = value
    return PoseBatch(**arrays)


@pytest.mark.parametrize("name", ["r", "A", "v", "omega"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_input_raises_core_error(name: str, value: float) -> None:
    batch = _batch_with(name, value)
    with pytest.raises(CoreError, match=name):
        fit_model(MODELS["fixed_point"], batch)


def test_bad_arguments_raise_core_error() -> None:
    sim = simulate("planar", 0, NOISE_FREE)
    batch = batch_from_samples(sim.truth)
    with pytest.raises(CoreError, match="optimizer"):
        fit_model(MODELS["planar"], batch, optimizer="newton")
    with pytest.raises(CoreError, match="1 sample"):
        fit_model(MODELS["planar"], batch.take(np.array([0])))
