"""Standard errors of the report parameters and the not-observable flag (issue 10)."""

from __future__ import annotations

import numpy as np
import pytest

from cgi_infer.core.fit import batch_from_samples, fit_model
from cgi_infer.core.infer import infer_segment
from cgi_infer.core.models import MODELS
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.sim import NoiseModel, SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import PAPER_THRESHOLDS
from cgi_infer.core.uncertainty import (
    DIRECTION_CONFIDENCE,
    DIRECTION_TOLERANCE_DEG,
    MAX_DIRECTION_SE_DEG,
    parameter_errors,
)
from tests.core.test_robust_fit import angle_deg

KEY = {"planar": "plane_normal_world", "prismatic": "axis_direction_world",
       "axial_rotation": "axis_direction_world"}


def fitted(constraint: str, seed: int, noise: NoiseModel, model: str | None = None
           ) -> tuple[dict[str, float | None], dict[str, str], float]:
    sim = simulate_segment(constraint, np.random.default_rng(seed),
                           SimulationOptions(noise=noise))
    m = MODELS[model or constraint]
    batch = batch_from_samples(sim.samples)
    fit = fit_model(m, batch, angle_weight_m=0.1)
    errors, unobservable = parameter_errors(m, batch, fit.alpha, 0.1)
    key = KEY.get(constraint)
    err = angle_deg(m.report_parameters(fit.alpha, batch)[key], sim.params[key]) if key and \
        model is None else float("nan")
    return errors, unobservable, err


@pytest.mark.parametrize("constraint", sorted(KEY))
def test_standard_errors_follow_the_noise(constraint: str) -> None:
    """Ten times the mocap noise: about ten times the standard errors."""
    quiet = NoiseModel(position_m=2e-4, orientation_rad=1e-3)
    loud = NoiseModel(position_m=2e-3, orientation_rad=1e-2)
    a, _, _ = fitted(constraint, 1, quiet)
    b, _, _ = fitted(constraint, 1, loud)
    key = f"{KEY[constraint]}_deg"
    assert 5.0 < b[key] / a[key] < 20.0, (a, b)
    assert all(v > 0.0 and np.isfinite(v) for v in b.values())


@pytest.mark.parametrize("constraint", sorted(KEY))
def test_standard_errors_match_the_errors_they_predict(constraint: str) -> None:
    """Over 12 seeded segments at 2 mm / 10 mrad noise the RMS axis error and the RMS
    stated standard error agree within a factor of 2.5 (measured ratios 0.4-1.5: the
    errors are the pose equations', the velocity rows and the robust weights make the
    fit differ a little)."""
    noise = NoiseModel(position_m=2e-3, orientation_rad=1e-2)
    errs, ses = [], []
    for seed in range(12):
        errors, _, err = fitted(constraint, 100 + seed, noise)
        errs.append(err)
        ses.append(errors[f"{KEY[constraint]}_deg"])
    ratio = float(np.sqrt(np.mean(np.square(errs))) / np.sqrt(np.mean(np.square(ses))))
    assert 0.3 < ratio < 2.5, (errs, ses)


def test_a_plane_through_a_drawers_line_is_flagged_not_observable() -> None:
    """A plane fitted to a drawer's straight run without noise: its normal may turn about
    the line freely (with its body twin), there is no information: no standard error, a
    flag. (With noise the orientation noise gives that direction a little spurious
    curvature: the identifiability check of the model says it then, see
    ``test_geometry_refit``.)"""
    errors, unobservable, _ = fitted("prismatic", 2, NoiseModel.none(), model="planar")
    assert errors["plane_normal_world_deg"] is None
    assert "no information" in unobservable["plane_normal_world"]
    # The offset turns with the normal (the line is off the origin); the body normal is
    # its twin.
    assert errors["plane_offset_m"] is None and errors["normal_body_deg"] is None


def test_the_winner_reports_its_standard_errors() -> None:
    sim = simulate_segment("axial_rotation", np.random.default_rng(3), SimulationOptions())
    result = infer_segment(sim.samples, PAPER_THRESHOLDS, InferenceOptions())
    se = result.extra["parameters_se"]
    assert set(se) == {"axis_direction_world_deg", "axis_point_world_m", "radius_m"}
    assert 0.0 < se["axis_direction_world_deg"] < 0.5
    assert "not_observable" not in result.extra
    assert result.to_report()["parameters_se"] == se


def test_the_flag_is_two_degrees_at_95_percent() -> None:
    """A direction's angular error with standard error (RMS) ``MAX_DIRECTION_SE_DEG``
    exceeds ``DIRECTION_TOLERANCE_DEG`` in 5 % of draws: two Gaussian components of
    variance se^2 / 2 each (Monte Carlo, 200,000 draws)."""
    assert abs(MAX_DIRECTION_SE_DEG - 1.1555) < 1e-4
    rng = np.random.default_rng(0)
    e = np.hypot(*(rng.normal(scale=MAX_DIRECTION_SE_DEG / np.sqrt(2.0), size=(2, 200_000))))
    assert np.sqrt(np.mean(e**2)) == pytest.approx(MAX_DIRECTION_SE_DEG, rel=0.01)
    assert np.mean(e > DIRECTION_TOLERANCE_DEG) == pytest.approx(1.0 - DIRECTION_CONFIDENCE,
                                                                abs=0.003)
