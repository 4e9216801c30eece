"""The chosen model's geometry refit (Tukey 4.685), the planar model's identifiability and
the kinematics-only noise level (issue 9: axes within 2 degrees, the pen wins)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import cgi_infer.core.infer as infer_module
from cgi_infer.core.fit import GEOMETRY_TUKEY_C, TUKEY_C, batch_from_samples, fit_model, tighten_fit
from cgi_infer.core.infer import infer_segment
from cgi_infer.core.models import MODELS
from cgi_infer.core.models.base import turn_about
from cgi_infer.core.noise import position_noise_m
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.samples import Samples
from cgi_infer.core.sim import NoiseModel, SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import PAPER_THRESHOLDS
from cgi_infer.core.uncertainty import parameter_errors
from tests.core.test_kinematic_selection import MATRIX_NOISE, kinematics_only
from tests.core.test_robust_fit import angle_deg, inject_outliers

MATRIX_30HZ = SimulationOptions(rate_hz=30.0, duration_s=6.0, noise=MATRIX_NOISE)
AXIS = {"prismatic": "axis_direction_world", "planar": "plane_normal_world",
        "axial_rotation": "axis_direction_world"}


def corrupted(constraint: str, seed: int) -> tuple[dict[str, object], Samples]:
    sim = simulate_segment(constraint, np.random.default_rng(seed), MATRIX_30HZ)
    samples, _ = inject_outliers(sim.samples, 0.03, np.random.default_rng(seed + 500))
    return dict(sim.params), samples


@pytest.mark.parametrize("constraint", sorted(AXIS))
def test_tightened_geometry_is_closer_to_the_truth(constraint: str) -> None:
    """12 seeded 30 Hz segments, 2 mm noise, 3 % gross outliers: refitting at Tukey
    4.685 from the wide fit cuts the summed axis error by at least a fifth (measured:
    0.41 -> 0.30, 0.35 -> 0.26, 0.46 -> 0.18 degrees mean) and keeps every axis within a
    degree. A refit that changed nothing would fail."""
    assert GEOMETRY_TUKEY_C < TUKEY_C
    model, key = MODELS[constraint], AXIS[constraint]
    before, after = [], []
    for seed in range(12):
        truth, samples = corrupted(constraint, seed)
        batch = batch_from_samples(samples)
        wide = fit_model(model, batch, angle_weight_m=0.1, rng=np.random.default_rng(0))
        tight = tighten_fit(model, batch, wide, angle_weight_m=0.1)
        assert wide.success and tight.success
        assert "geometry refitted at Tukey 4.685" in tight.message
        before.append(angle_deg(model.report_parameters(wide.alpha, batch)[key], truth[key]))
        after.append(angle_deg(model.report_parameters(tight.alpha, batch)[key], truth[key]))
    assert sum(after) <= 0.8 * sum(before), (before, after)
    assert max(after) < 1.0, after


def test_tighten_leaves_plain_and_unconverged_fits_alone() -> None:
    _, samples = corrupted("prismatic", 1)
    batch = batch_from_samples(samples)
    model = MODELS["prismatic"]
    plain = fit_model(model, batch, loss="linear")
    assert tighten_fit(model, batch, plain) is plain
    stopped = replace(fit_model(model, batch), success=False)
    assert tighten_fit(model, batch, stopped) is stopped


def test_inference_reports_the_tightened_winner() -> None:
    """infer_segment refits the winner's geometry and keeps it (the answer unchanged)."""
    truth, samples = corrupted("axial_rotation", 3)
    result = infer_segment(kinematics_only(samples), PAPER_THRESHOLDS, InferenceOptions())
    assert result.constraint == "axial_rotation"
    win = result.winner
    assert win is not None and "geometry refitted" in win.fit.message
    assert angle_deg(win.parameters["axis_direction_world"],
                     truth["axis_direction_world"]) < 1.0
    plain = infer_segment(kinematics_only(samples), PAPER_THRESHOLDS,
                          InferenceOptions(loss="linear"))
    assert all("geometry refitted" not in c.fit.message for c in plain.candidates)


# -- the planar model's geometry on a line --------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_a_plane_through_a_drawers_line_is_not_determined(seed: int) -> None:
    sim = simulate_segment("prismatic", np.random.default_rng(seed), SimulationOptions())
    batch = batch_from_samples(sim.samples)
    model = MODELS["planar"]
    fit = fit_model(model, batch)
    reason = model.identifiable(batch, fit.alpha)
    assert reason is not None and "line" in reason
    turn, wide, narrow, noise = model.motion_spread(batch, fit.alpha)
    assert turn < np.deg2rad(1.0) and narrow < 10.0 * noise and narrow < 0.1 * wide


@pytest.mark.parametrize("seed", range(3))
def test_a_true_plane_is_determined(seed: int) -> None:
    sim = simulate_segment("planar", np.random.default_rng(seed), SimulationOptions())
    batch = batch_from_samples(sim.samples)
    model = MODELS["planar"]
    fit = fit_model(model, batch)
    assert model.identifiable(batch, fit.alpha) is None


def test_planar_turn_is_the_rotation_about_the_normal() -> None:
    """A body turning 40 degrees about the plane normal while its origin runs along a
    line: the turn alone determines the plane."""
    n = 200
    t = np.linspace(0.0, 1.0, n)
    angle = np.deg2rad(40.0) * t
    quat = np.stack([np.zeros(n), np.zeros(n), np.sin(angle / 2), np.cos(angle / 2)], axis=1)
    position = np.stack([0.3 * t, np.zeros(n), np.full(n, 0.5)], axis=1)
    samples = Samples((t * 1e9).astype(np.int64), position, quat,
                      np.tile([0.3, 0.0, 0.0], (n, 1)),
                      np.tile([0.0, 0.0, np.deg2rad(40.0)], (n, 1)))
    batch = batch_from_samples(samples)
    model = MODELS["planar"]
    alpha = model.alpha_from_report({"plane_normal_world": [0.0, 0.0, 1.0],
                                     "plane_offset": 0.5, "normal_body": [0.0, 0.0, 1.0]})
    turn, wide, narrow, _ = model.motion_spread(batch, alpha)
    assert turn == pytest.approx(np.deg2rad(40.0 * 0.9), rel=1e-6)
    assert wide == pytest.approx(0.3 * 0.9, rel=1e-6) and narrow < 1e-12
    assert model.identifiable(batch, alpha) is None
    still = Samples(samples.t_ns, position, np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
                    samples.velocity, np.zeros((n, 3)))
    assert model.identifiable(batch_from_samples(still), alpha) is not None


# -- the kinematics-only noise level ---------------------------------------------------


@pytest.mark.parametrize("sigma", [2e-4, 2e-3])
def test_position_noise_is_the_white_noise(sigma: float) -> None:
    options = SimulationOptions(rate_hz=30.0, duration_s=6.0,
                                noise=NoiseModel(position_m=sigma, orientation_rad=5e-3))
    sim = simulate_segment("planar", np.random.default_rng(2), options)
    assert position_noise_m(sim.samples) == pytest.approx(sigma, rel=0.2)


def pen(seed: int) -> Samples:
    sim = simulate_segment("point_on_plane", np.random.default_rng(seed), MATRIX_30HZ)
    samples, _ = inject_outliers(sim.samples, 0.03, np.random.default_rng(seed + 1))
    return kinematics_only(samples)


def test_pen_tips_win_with_outliers_at_30_hz() -> None:
    """20 seeded pens, 30 Hz, 2 mm noise, 3 % gross outliers: every one wins, and the
    noise level used is the tip's (2 mm plus the orientation noise over the lever), not
    a wrong model's misfit."""
    for seed in range(20):
        result = infer_segment(pen(seed), PAPER_THRESHOLDS, InferenceOptions())
        sel = result.extra["kinematic_selection"]
        assert result.constraint == "point_on_plane", (seed, sel)
        assert sel["noise"]["position_m"] < 2.5 * MATRIX_NOISE.position_m, (seed, sel)


def test_the_second_best_error_as_noise_loses_a_pen(monkeypatch: pytest.MonkeyPatch) -> None:
    """Seed 19: when the noise level was the second smallest model error (a wrong model's
    11 mm misfit for 2 mm noise), the hinge won; with the best error, at least twice the
    white noise, the pen wins at 4 mm. (Among the paper's six models, as when it was
    found: the line model's misfit would be the second smallest error here.)"""
    from cgi_infer.core.constraint_types import PAPER_CONSTRAINT_TYPES

    samples = pen(19)
    six = InferenceOptions(models=PAPER_CONSTRAINT_TYPES)
    monkeypatch.setattr(infer_module, "_WHITE_FACTOR", 1e6)  # = the second smallest
    old = infer_segment(samples, PAPER_THRESHOLDS, six)
    assert old.constraint != "point_on_plane"
    assert old.extra["kinematic_selection"]["noise"]["position_m"] > 8e-3
    monkeypatch.undo()
    new = infer_segment(samples, PAPER_THRESHOLDS, six)
    assert new.constraint == "point_on_plane"
    assert infer_segment(samples, PAPER_THRESHOLDS, InferenceOptions()).constraint == \
        "point_on_plane"


# -- the collar's axis, body points that run off, the turn about an axis -----------------


def test_a_collar_that_only_slides_does_not_place_its_axis() -> None:
    """A collar fitted to a drawer's run (no turn about the axis): every parallel axis
    fits; a true collar, which turns on its shaft, is determined."""
    model = MODELS["concentric_cylinder"]
    drawer = simulate_segment("prismatic", np.random.default_rng(0), SimulationOptions())
    batch = batch_from_samples(drawer.samples)
    reason = model.identifiable(batch, fit_model(model, batch).alpha)
    assert reason is not None and ("parallel axis" in reason or "runs off" in reason)
    collar = simulate_segment("concentric_cylinder", np.random.default_rng(0),
                              SimulationOptions())
    batch = batch_from_samples(collar.samples)
    assert model.identifiable(batch, fit_model(model, batch).alpha) is None


def test_a_body_point_metres_away_is_not_determined() -> None:
    sim = simulate_segment("fixed_point", np.random.default_rng(0), SimulationOptions())
    batch = batch_from_samples(sim.samples)
    model = MODELS["fixed_point"]
    alpha = fit_model(model, batch).alpha
    assert model.identifiable(batch, alpha) is None
    far = alpha.copy()
    far[model.body_point_slice] = [3.0, 0.0, 0.0]
    reason = model.identifiable(batch, far)
    assert reason is not None and "runs off to 3 m" in reason


def test_turn_about_by_hand() -> None:
    """A body turning 40 degrees about z at a steady rate: the 5th-95th percentile of the
    swept angle is 90 % of it, for any body vector normal to the axis; none about x."""
    n = 101
    angle = np.deg2rad(40.0) * np.linspace(0.0, 1.0, n)
    quat = np.stack([np.zeros(n), np.zeros(n), np.sin(angle / 2), np.cos(angle / 2)], axis=1)
    samples = Samples(np.arange(n, dtype=np.int64) * 10_000_000, np.zeros((n, 3)), quat,
                      np.zeros((n, 3)), np.zeros((n, 3)))
    batch = batch_from_samples(samples)
    z = np.array([0.0, 0.0, 1.0])
    for v in ([1.0, 0.0, 0.0], [0.3, -0.7, 0.0]):
        assert turn_about(batch, np.array(v), z) == pytest.approx(np.deg2rad(36.0), rel=1e-9)
    assert turn_about(batch, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])) < 1e-9


# -- kinematics only: the geometry from every sample's pose equations ------------------


def _pen(rate_hz: float, seed: int, noise: NoiseModel) -> tuple[dict[str, object], Samples]:
    sim = simulate_segment("point_on_plane", np.random.default_rng(seed),
                           SimulationOptions(rate_hz=rate_hz, duration_s=6.0, noise=noise))
    return dict(sim.params), kinematics_only(sim.samples)


def test_kinematic_geometry_ignores_the_differentiated_velocities() -> None:
    """Exact 10 Hz poses with the velocities a Savitzky-Golay filter differentiates from
    them (as the loader does): the velocities carry no information the poses do not, only
    the filter's error on a curved path, so the poses alone place the plane, exactly. The
    fit of the pose and velocity equations carries that error (0.15 degrees here at the
    fit's default velocity weight); the winner's geometry does not."""
    truth, exact = _pen(10.0, 107_010, NoiseModel.none())
    samples, _ = inject_outliers(exact, 0.0, np.random.default_rng(0))
    model = MODELS["point_on_plane"]
    batch = batch_from_samples(samples)
    candidate = fit_model(model, batch, angle_weight_m=0.1, rng=np.random.default_rng(0))
    pulled = angle_deg(model.report_parameters(candidate.alpha, batch)["plane_normal_world"],
                       truth["plane_normal_world"])
    assert pulled > 0.1
    result = infer_segment(samples, PAPER_THRESHOLDS, InferenceOptions())
    assert result.constraint == "point_on_plane"
    assert result.winner is not None
    assert angle_deg(result.winner.parameters["plane_normal_world"],
                     truth["plane_normal_world"]) < 0.01


def test_kinematic_geometry_uses_every_sample_of_the_segment() -> None:
    """At 120 Hz the candidates are fitted on ``fit_samples`` = 200 of the segment's 720;
    the winner's geometry and its standard error come from all of them: the reported
    normal is the one a fit on every sample gives, and its standard error shrinks about as
    sqrt(200 / 720) against the subset's."""
    _, samples = _pen(120.0, 1, MATRIX_NOISE)
    subset = infer_segment(samples, PAPER_THRESHOLDS, InferenceOptions())
    every = infer_segment(samples, PAPER_THRESHOLDS, InferenceOptions(fit_samples=0))
    assert subset.constraint == every.constraint == "point_on_plane"
    assert subset.winner is not None and every.winner is not None
    assert angle_deg(subset.winner.parameters["plane_normal_world"],
                     every.winner.parameters["plane_normal_world"]) < 0.2
    se = subset.extra["parameters_se"]["plane_normal_world_deg"]
    assert se == pytest.approx(every.extra["parameters_se"]["plane_normal_world_deg"],
                               rel=0.05)
    batch = batch_from_samples(samples.select(np.arange(0, len(samples), 4)[:200]))
    model = MODELS["point_on_plane"]
    fit = subset.winner.fit
    few, _ = parameter_errors(model, batch, fit.alpha, 0.1)
    assert se < 0.7 * few["plane_normal_world_deg"]
