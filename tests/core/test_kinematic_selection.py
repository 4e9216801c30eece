"""Kinematics-only criteria and selection (core/infer.py, core/models).

The hinge's cgi criteria (the body origin's circle, lever-free tilts) against closed-form
values, the models' rotation residuals against scipy's Rotation, the white orientation
noise estimate, the hinge's identifiability, and the selection by description length:
its report, a seeded classification matrix with gross outliers, the threshold rule it
replaced and the description-length formula re-evaluated from its docstring.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cgi_infer.core.fit import batch_from_samples, fit_model
from cgi_infer.core.infer import (
    CandidateResult,
    SegmentResult,
    infer_segment,
    motion_extent,
)
from cgi_infer.core.models import MODELS, ConstraintModel, PoseBatch
from cgi_infer.core.noise import rotation_noise_rad
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.samples import Samples
from cgi_infer.core.sim import (
    CONSTRAINT_TYPES,
    DOF,
    NoiseModel,
    SimulatedSegment,
    SimulationOptions,
    simulate_segment,
)
from cgi_infer.core.thresholds import DEFAULT_THRESHOLDS, PAPER_THRESHOLDS
from tests.core.test_robust_fit import angle_deg, inject_outliers

NOISE_FREE = SimulationOptions(noise=NoiseModel.none())
L = 0.1  # the criterion's characteristic length (InferenceOptions.moment_length_m)
HINGE = MODELS["axial_rotation"]
T0_NS = 1_700_000_000_000_000_000


def simulate(constraint: str, seed: int, options: SimulationOptions = NOISE_FREE
             ) -> SimulatedSegment:
    return simulate_segment(constraint, np.random.default_rng(seed), options)


def kinematics_only(samples: Samples) -> Samples:
    return dataclasses.replace(samples, force=None, moment=None)


def true_alpha(sim: SimulatedSegment, model: ConstraintModel | None = None) -> np.ndarray:
    model = MODELS[sim.constraint] if model is None else model
    ref = (sim.truth.position[0], sim.truth.quat_xyzw[0])
    return model.alpha_from_report(sim.params, reference_pose=ref)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def foot(point: np.ndarray, axis: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The foot of the perpendicular from ``x`` (..., 3) on the line (point, unit axis)."""
    return point + ((x - point) @ axis)[..., None] * axis


# -- 1. the hinge's criteria -------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hinge_criteria_vanish_on_noise_free_hinge_motion(seed: int) -> None:
    sim = simulate("axial_rotation", seed)
    batch = batch_from_samples(sim.truth)
    alpha = true_alpha(sim)
    assert np.max(HINGE.kinematic_error(batch, alpha)) < 1e-9
    assert np.max(HINGE.paper_kinematic_error(batch, alpha)) < 1e-9
    assert np.max(HINGE.orientation_error(batch, alpha, L)) < 1e-9
    rows = HINGE.criterion_residuals(batch, alpha, L)
    assert rows is not None and rows.shape == (len(batch), 4)
    assert np.max(np.abs(rows)) < 1e-9


def hinge_alpha(axis: np.ndarray, point: np.ndarray, r0: np.ndarray, q0: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A hinge alpha for the line (point, axis) through the reference pose (r0, q0), with
    what it means independently: s* = the foot of r0 on the line, s_bar = A0^T (s* - r0),
    t_bar perpendicular to s_bar and to the body image of the axis (up to sign)."""
    axis = unit(axis)
    alpha = HINGE.alpha_from_report({"axis_direction_world": axis.tolist(),
                                     "axis_point_world": point.tolist(), "radius": 0.0},
                                    reference_pose=(r0, q0))
    a0 = Rotation.from_quat(q0).as_matrix()
    s_star = foot(point, axis, r0)
    s_bar = a0.T @ (s_star - r0)
    t_bar = unit(np.cross(a0.T @ axis, s_bar))
    return alpha, s_star, s_bar, t_bar


@pytest.mark.parametrize("seed", [0, 3])
def test_hinge_criteria_match_their_formulas_off_the_truth(seed: int) -> None:
    """A hinge 3 degrees and a few mm off the true axis, on noise-free hinge motion."""
    sim = simulate("axial_rotation", seed)
    truth = sim.truth
    rng = np.random.default_rng(seed)
    a_true = np.asarray(sim.params["axis_direction_world"])
    axis = unit(Rotation.from_rotvec(np.deg2rad(3.0) * unit(rng.normal(size=3))).apply(a_true))
    point = np.asarray(sim.params["axis_point_world"]) + rng.normal(scale=0.004, size=3)
    alpha, s_star, s_bar, t_bar = hinge_alpha(axis, point, truth.position[0], truth.quat_xyzw[0])
    batch = batch_from_samples(truth)
    r, mats = truth.position, Rotation.from_quat(truth.quat_xyzw).as_matrix()
    # The body origin's circle: centre s*, radius |s_bar|, in the plane through s*
    # perpendicular to the axis; its nearest point to r is on the ray from the centre.
    rel = r - s_star
    radial = rel - (rel @ axis)[:, None] * axis
    nearest = s_star + np.linalg.norm(s_bar) * unit(radial)
    circle = np.linalg.norm(r - nearest, axis=1)
    np.testing.assert_allclose(HINGE.kinematic_error(batch, alpha), circle, rtol=1e-9,
                               atol=1e-12)
    # Table 2: the body point s* = r + A s_bar against the axis line.
    body_point = r + mats @ s_bar
    line = np.linalg.norm(np.cross(body_point - s_star, axis), axis=1)
    np.testing.assert_allclose(HINGE.paper_kinematic_error(batch, alpha), line, rtol=1e-9,
                               atol=1e-12)
    # The tilts: (A t_bar) . a and (A s_bar) . a / max(|s_bar|, L), times L.
    lever = max(float(np.linalg.norm(s_bar)), L)
    tilt = L * np.hypot((mats @ t_bar) @ axis, ((mats @ s_bar) @ axis) / lever)
    np.testing.assert_allclose(HINGE.orientation_error(batch, alpha, L), tilt, rtol=1e-9,
                               atol=1e-12)
    rows = HINGE.criterion_residuals(batch, alpha, L)
    assert rows is not None
    np.testing.assert_allclose(np.linalg.norm(rows, axis=1), np.hypot(circle, tilt),
                               rtol=1e-9, atol=1e-12)
    # The check can fail: the errors are far from zero here.
    assert circle.max() > 1e-3 and tilt.max() > 1e-3 and line.max() > 1e-3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_collar_motion_passes_the_papers_hinge_criterion_but_not_cgis(seed: int) -> None:
    """A collar (turns about and slides along the axis) under a hinge on the same axis:
    s* stays on the axis line (Table 2 passes it: 0 error) while the body origin leaves
    the plane of its circle by the slide (the cgi criterion rejects it)."""
    sim = simulate("concentric_cylinder", seed)
    truth = sim.truth
    axis = unit(np.asarray(sim.params["axis_direction_world"]))
    point = np.asarray(sim.params["axis_point_world"])
    r0, q0 = truth.position[0], truth.quat_xyzw[0]
    alpha, _, _, _ = hinge_alpha(axis, point, r0, q0)
    batch = batch_from_samples(truth)
    r = truth.position
    axial = (r - r0) @ axis  # the slide of the body origin along the axis
    dist = np.linalg.norm(np.cross(r - point, axis), axis=1)  # distance from the axis
    radial = dist - np.linalg.norm(np.cross(r0 - point, axis))
    expected = np.hypot(axial, radial)
    np.testing.assert_allclose(HINGE.kinematic_error(batch, alpha), expected, rtol=1e-9,
                               atol=1e-12)
    assert np.max(np.abs(radial)) < 1e-9  # the collar keeps its distance from the axis
    assert np.max(np.abs(axial)) > 0.02  # the simulated slide is 5-15 cm peak to peak
    assert np.max(HINGE.paper_kinematic_error(batch, alpha)) < 1e-9
    assert np.max(HINGE.orientation_error(batch, alpha, L)) < 1e-9  # it turns on the axis


def hand_made_hinge(radius: float, seed: int, n: int = 240
                    ) -> tuple[PoseBatch, np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free hinge motion of the given radius (scipy, independent of the simulator):
    (batch, alpha, axis, centre), turning 60 degrees about a random axis."""
    rng = np.random.default_rng(seed)
    axis = unit(rng.normal(size=3))
    centre = rng.normal(scale=0.3, size=3)
    arm0 = radius * unit(np.cross(axis, rng.normal(size=3)))
    r0 = centre + arm0
    rot0 = Rotation.random(random_state=seed)
    t = np.linspace(0.0, 4.0, n)
    theta = np.deg2rad(60.0) * np.sin(0.5 * np.pi * t / 4.0) ** 2
    dtheta = np.deg2rad(60.0) * 0.5 * np.pi / 4.0 * np.sin(np.pi * t / 4.0)
    turn = Rotation.from_rotvec(theta[:, None] * axis)
    position = centre + turn.apply(arm0)
    omega = dtheta[:, None] * axis
    batch = PoseBatch(r=position, A=(turn * rot0).as_matrix(),
                      v=np.cross(omega, position - centre), omega=omega)
    alpha, _, _, _ = hinge_alpha(axis, centre, r0, rot0.as_quat())
    return batch, alpha, axis, centre


def tilted(batch: PoseBatch, directions: np.ndarray, angle: float) -> PoseBatch:
    """Every orientation turned by ``angle`` about its own world direction (n, 3)."""
    turn = Rotation.from_rotvec(angle * unit(directions)).as_matrix()
    return PoseBatch(r=batch.r, A=turn @ batch.A, v=batch.v, omega=batch.omega)


def test_hinge_orientation_error_is_free_of_the_lever_arm() -> None:
    theta = 0.01
    radial_errors, tangent_errors, pose_rows = {}, {}, {}
    for radius in (0.05, 0.5):
        batch, alpha, axis, centre = hand_made_hinge(radius, seed=4)
        assert np.max(HINGE.orientation_error(batch, alpha, L)) < 1e-12
        radial = batch.r - foot(centre, axis, batch.r)
        tangent = np.cross(axis, radial)
        # About the radial direction: the tangent body vector tilts out of the plane by
        # theta, the lever stays in it: L sin(theta) whatever the radius.
        err = HINGE.orientation_error(tilted(batch, radial, theta), alpha, L)
        np.testing.assert_allclose(err, L * np.sin(theta), rtol=1e-9)
        radial_errors[radius] = float(np.mean(err))
        # About the tangent: the lever s_bar tilts by theta; divided by |s_bar| (floored
        # at L) it is the angle again, L sin(theta), once |s_bar| >= L.
        turned = tilted(batch, tangent, theta)
        err = HINGE.orientation_error(turned, alpha, L)
        np.testing.assert_allclose(err, L * radius * np.sin(theta) / max(radius, L),
                                   rtol=1e-9)
        tangent_errors[radius] = float(np.mean(err))
        # The pose equations' own point rows (r + A s_bar - P) carry the lever arm:
        # the body point moves by the chord 2 |s_bar| sin(theta / 2).
        phi = HINGE.phi(turned, alpha)
        pose_rows[radius] = float(np.mean(np.linalg.norm(phi[:, :3], axis=1)))
        np.testing.assert_allclose(np.linalg.norm(phi[:, :3], axis=1),
                                   2.0 * radius * np.sin(theta / 2.0), rtol=1e-9)
    assert radial_errors[0.05] == pytest.approx(radial_errors[0.5], rel=1e-9)
    assert radial_errors[0.5] == pytest.approx(L * theta, rel=1e-4)
    assert tangent_errors[0.5] == pytest.approx(L * theta, rel=1e-4)
    assert pose_rows[0.5] == pytest.approx(10.0 * pose_rows[0.05], rel=1e-9)


# -- 2. rotation residuals ---------------------------------------------------------------


@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
@pytest.mark.parametrize("seed", [0, 1])
def test_rotation_residual_vanishes_on_the_models_own_motion(constraint: str, seed: int
                                                             ) -> None:
    sim = simulate(constraint, seed)
    model = MODELS[constraint]
    batch = batch_from_samples(sim.truth)
    out = model.rotation_residual(batch, true_alpha(sim))
    if constraint in ("fixed_point", "point_on_plane", "point_on_line", "free"):
        assert out is None  # any rotation
        return
    width = 3 if constraint in ("prismatic", "rigid") else 2
    assert out is not None and out.shape == (len(batch), width)
    assert np.max(np.abs(out)) < 1e-9
    # The check can fail: the object does turn (except the drawer) and a wrong axis sees it.
    turn = (Rotation.from_quat(sim.truth.quat_xyzw)
            * Rotation.from_quat(sim.truth.quat_xyzw).mean().inv()).as_rotvec()
    if constraint not in ("prismatic", "rigid"):
        assert np.max(np.linalg.norm(turn, axis=1)) > np.deg2rad(10.0)


def turn_from_mean(quat_xyzw: np.ndarray) -> np.ndarray:
    """Rotation vectors (world) of each orientation relative to the chordal mean."""
    rot = Rotation.from_quat(quat_xyzw)
    return (rot * rot.mean().inv()).as_rotvec()


@pytest.mark.parametrize("seed", [0, 1])
def test_rotation_residual_of_a_drawer_on_a_hinge_is_the_whole_turn(seed: int) -> None:
    sim = simulate("axial_rotation", seed)
    batch = batch_from_samples(sim.truth)
    prismatic = MODELS["prismatic"]
    alpha = prismatic.initial_guesses(batch)[0]
    out = prismatic.rotation_residual(batch, alpha)
    assert out is not None
    expected = turn_from_mean(sim.truth.quat_xyzw)
    np.testing.assert_allclose(out, expected, atol=1e-9)
    assert np.max(np.linalg.norm(expected, axis=1)) > np.deg2rad(10.0)


def test_rotation_residual_about_a_wrong_axis_is_the_turn_off_that_axis() -> None:
    """A hinge motion under a plane whose normal is 20 degrees off the hinge axis: the
    residual is the part of the turn perpendicular to the normal (its norm)."""
    sim = simulate("axial_rotation", 2)
    batch = batch_from_samples(sim.truth)
    a_true = np.asarray(sim.params["axis_direction_world"])
    normal = Rotation.from_rotvec(np.deg2rad(20.0) * unit(np.cross(a_true, [1.0, 0.0, 0.0]))
                                  ).apply(a_true)
    planar = MODELS["planar"]
    alpha = planar.guess_for_direction(batch, normal)
    assert angle_deg(planar.direction(alpha), normal) < 1e-9
    out = planar.rotation_residual(batch, alpha)
    assert out is not None and out.shape == (len(batch), 2)
    turn = turn_from_mean(sim.truth.quat_xyzw)
    n_hat = unit(normal)
    off = turn - (turn @ n_hat)[:, None] * n_hat
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), np.linalg.norm(off, axis=1),
                               atol=1e-9)
    assert np.max(np.linalg.norm(off, axis=1)) > 0.02


# -- 3. white orientation noise ----------------------------------------------------------


def samples_with(quat_xyzw: np.ndarray, rate_hz: float = 120.0) -> Samples:
    n = quat_xyzw.shape[0]
    t_ns = T0_NS + np.round(np.arange(n) * 1e9 / rate_hz).astype(np.int64)
    zeros = np.zeros((n, 3))
    return Samples(t_ns=t_ns, position=zeros, quat_xyzw=quat_xyzw, velocity=zeros,
                   angular_velocity=zeros)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rotation_noise_of_a_still_object_is_the_noise(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sigma = 1e-3
    n = 720
    base = Rotation.random(random_state=seed)
    noisy = Rotation.from_rotvec(sigma * rng.normal(size=(n, 3))) * base
    estimate = rotation_noise_rad(samples_with(noisy.as_quat()))
    assert estimate == pytest.approx(sigma, rel=0.15)
    # Twice the noise, twice the estimate (it measures, it does not return a constant).
    louder = Rotation.from_rotvec(2 * sigma * rng.normal(size=(n, 3))) * base
    assert rotation_noise_rad(samples_with(louder.as_quat())) == pytest.approx(2 * sigma,
                                                                               rel=0.15)


def test_rotation_noise_ignores_smooth_fast_motion() -> None:
    """A noise-free tumble of +-1 rad at 0.5-1 Hz about all three axes (peak rates of
    several rad/s) sampled at 120 Hz: third differences see almost nothing."""
    sigma = 1e-3
    t = np.arange(720) / 120.0
    rv = np.stack([1.0 * np.sin(2 * np.pi * 0.7 * t), 0.8 * np.sin(2 * np.pi * 1.0 * t + 1.0),
                   0.6 * np.sin(2 * np.pi * 0.5 * t + 2.0)], axis=1)
    motion = Rotation.from_rotvec(rv) * Rotation.random(random_state=7)
    assert rotation_noise_rad(samples_with(motion.as_quat())) < 0.1 * sigma
    # With the noise added, it is the noise again.
    rng = np.random.default_rng(7)
    noisy = Rotation.from_rotvec(sigma * rng.normal(size=(720, 3))) * motion
    assert rotation_noise_rad(samples_with(noisy.as_quat())) == pytest.approx(sigma, rel=0.15)


# -- 4. identifiability ------------------------------------------------------------------


def swing_deg(batch: PoseBatch, axis: np.ndarray, point: np.ndarray) -> float:
    """The angle the body origin sweeps about the line (point, axis), 5th to 95th
    percentile, measured from the mean direction (valid below 180 degrees)."""
    axis = unit(axis)
    u = batch.r - foot(point, axis, batch.r)
    ref = unit(u.mean(axis=0))
    angle = np.arctan2(np.cross(ref, u) @ axis, u @ ref)
    lo, hi = np.percentile(angle, [5.0, 95.0])
    return float(np.degrees(hi - lo))


def fitted_line(model: ConstraintModel, alpha: np.ndarray, batch: PoseBatch
                ) -> tuple[np.ndarray, np.ndarray]:
    report = model.report_parameters(alpha, batch)
    return np.asarray(report["axis_direction_world"]), np.asarray(report["axis_point_world"])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_hinge_fitted_to_a_drawer_is_not_determined(seed: int) -> None:
    sim = simulate("prismatic", seed, SimulationOptions())
    samples = kinematics_only(sim.samples)
    batch = batch_from_samples(samples)
    # Directly with fit_model (the brief's case, seed 0): the fitted arc is a line.
    if seed == 0:
        fit = fit_model(HINGE, batch, rng=np.random.default_rng(0))
        swing = swing_deg(batch, *fitted_line(HINGE, fit.alpha, batch))
        assert swing < 10.0
        reason = HINGE.identifiable(batch, fit.alpha)
        assert isinstance(reason, str) and "swing" in reason
    # In the inference (kinematics only, the fit it selects with) on every seed.
    result = infer_segment(samples, PAPER_THRESHOLDS, InferenceOptions())
    assert result.constraint == "prismatic"
    hinge = candidate(result, "axial_rotation")
    assert swing_deg(batch, *fitted_line(HINGE, hinge.fit.alpha, batch)) < 10.0
    assert hinge.not_determined is not None and "swing" in hinge.not_determined
    assert hinge.description_length == float("inf")
    entry = hinge.to_report()
    assert entry["description_length"] is None
    assert "excluded" in entry


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_identifiable_agrees_with_the_swing(seed: int) -> None:
    """Wherever an (unconverged) fit of a hinge to a drawer stops, ``identifiable`` says
    why exactly when the independently measured swing is below 10 degrees."""
    sim = simulate("prismatic", seed, SimulationOptions())
    batch = batch_from_samples(sim.samples)
    fit = fit_model(HINGE, batch, rng=np.random.default_rng(0))
    swing = swing_deg(batch, *fitted_line(HINGE, fit.alpha, batch))
    assert abs(swing - 10.0) > 0.5  # not at the boundary, where the two may round apart
    assert (HINGE.identifiable(batch, fit.alpha) is not None) == (swing < 10.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_true_hinge_is_determined(seed: int) -> None:
    sim = simulate("axial_rotation", seed, SimulationOptions())
    batch = batch_from_samples(sim.samples)
    fit = fit_model(HINGE, batch, rng=np.random.default_rng(0))
    assert fit.success
    swing = swing_deg(batch, *fitted_line(HINGE, fit.alpha, batch))
    assert swing > 20.0  # the simulated swing is 30-90 degrees peak to peak
    assert HINGE.identifiable(batch, fit.alpha) is None
    assert HINGE.identifiable(batch, true_alpha(sim)) is None


# -- 5. selection by description length --------------------------------------------------


def candidate(result: SegmentResult, name: str) -> CandidateResult:
    return next(c for c in result.candidates if c.constraint == name)


def threshold_rule(result: SegmentResult, fraction: float = 0.9) -> str:
    """cgi's old rule, independently: the fewest-DOF converged model whose position
    criterion passes ``fraction`` of the samples (ties: more passing samples), "unknown"
    when none does or when every model has the same count (undecided ties)."""
    n = result.n_samples
    counts = {c.constraint: int(c.position_ok.sum()) for c in result.candidates}
    if len(set(counts.values())) == 1:
        return "unknown"
    passing = [c for c in result.candidates
               if c.fit.success and counts[c.constraint] >= fraction * n
               and counts[c.constraint] > 0]
    if not passing:
        return "unknown"
    return min(passing, key=lambda c: (DOF[c.constraint], -counts[c.constraint],
                                       float(np.mean(c.kinematic_error)))).constraint


@pytest.mark.parametrize(("constraint", "seed"), [("prismatic", 0), ("planar", 1),
                                                  ("axial_rotation", 2)])
def test_description_length_selection_report(constraint: str, seed: int) -> None:
    sim = simulate(constraint, seed, SimulationOptions())
    result = infer_segment(kinematics_only(sim.samples), PAPER_THRESHOLDS, InferenceOptions())
    assert result.mode == "kinematics"
    assert result.constraint == constraint
    sel = result.extra["kinematic_selection"]
    assert sel["method"] == "description_length"
    assert sel["winner"] == result.constraint
    lengths = sel["description_length"]
    assert set(lengths) == set(MODELS)
    assert lengths[constraint] is not None and np.isfinite(lengths[constraint])
    finite = {k: v for k, v in lengths.items() if v is not None}
    assert min(finite, key=lambda k: finite[k]) == constraint
    noise = sel["noise"]
    assert set(noise) >= {"position_m", "orientation_m"}
    assert 0.0 < noise["position_m"] <= noise["orientation_m"]
    assert sel["threshold_rule"] == threshold_rule(result)
    report = result.to_report()
    assert report["kinematic_selection"] == sel
    for c in result.candidates:
        entry = c.to_report()
        assert "description_length" in entry
        cannot_win = (not c.fit.success or c.not_determined is not None
                      or c.unsupported is not None)
        assert (entry["description_length"] is None) == cannot_win
        assert entry["description_length"] == lengths[c.constraint]
        if cannot_win:
            assert "excluded" in entry
    if constraint == "prismatic":  # the hinge's arc is a line here: it cannot win
        assert lengths["axial_rotation"] is None


AXIS_KEY = {"prismatic": "axis_direction_world", "axial_rotation": "axis_direction_world",
            "concentric_cylinder": "axis_direction_world", "planar": "plane_normal_world",
            "point_on_line": "line_direction_world"}
RATES = (10.0, 30.0, 120.0)
#: Every type but the screw: at 2 mm noise a screw that advances a few mm is a hinge to
#: the description length (benchmarks/kinematics_matrix.py: 34 of 60 right); kinematics
#: only at the default noise it wins (tests/core/test_models.py). Nor the null model
#: and rigid: at 2 mm noise a pen tip's plane through a free carry sometimes fits within
#: the null test's noise (the benchmark: free 43 of 60; at the default noise free wins,
#: tests/core/test_null_models.py), and a still object is ``static`` or, where the 2 mm
#: noise moves it more than ``min_motion_m``, rigid to the poses (36 of 60): without
#: wrenches the poses cannot tell an object pressed against a fixture from one held still.
MATRIX_TYPES = tuple(c for c in CONSTRAINT_TYPES if c not in ("screw", "free", "rigid"))
MATRIX_NOISE = NoiseModel(position_m=2e-3, orientation_rad=5e-3)


@pytest.fixture(scope="module")
def matrix() -> list[dict[str, Any]]:
    """Every type, kinematics only, 2 mm / 0.005 rad noise, 3 % gross outliers with the
    velocities differentiated from the corrupted poses, 6 s at 10, 30 and 120 Hz, two
    seeded trials per type and rate: 6 inferences a type."""
    rows = []
    for rate in RATES:
        for k, constraint in enumerate(MATRIX_TYPES):
            for trial in range(2):
                seed = 7000 + 100 * k + 10 * trial + RATES.index(rate) + 1
                options = SimulationOptions(rate_hz=rate, duration_s=6.0, noise=MATRIX_NOISE)
                sim = simulate(constraint, seed, options)
                corrupted, _ = inject_outliers(sim.samples, 0.03,
                                               np.random.default_rng(seed + 50_000))
                result = infer_segment(kinematics_only(corrupted), PAPER_THRESHOLDS,
                                       InferenceOptions())
                axis_error = None
                if result.constraint == constraint and constraint in AXIS_KEY:
                    win = result.winner
                    assert win is not None
                    key = AXIS_KEY[constraint]
                    axis_error = angle_deg(win.parameters[key], sim.params[key])
                rows.append({"rate": rate, "constraint": constraint, "trial": trial,
                             "answer": result.constraint, "axis_deg": axis_error})
    return rows


def test_matrix_true_type_wins(matrix: list[dict[str, Any]]) -> None:
    assert len(matrix) == 6 * len(MATRIX_TYPES)
    wrong = [r for r in matrix if r["answer"] != r["constraint"]]
    assert len(wrong) <= 1, wrong


def test_matrix_axes_are_right(matrix: list[dict[str, Any]]) -> None:
    right = [r for r in matrix if r["axis_deg"] is not None]
    assert len(right) >= 6 * len(AXIS_KEY) - 1  # at most one wrong answer
    bad = [r for r in right if r["axis_deg"] > 3.0]
    assert not bad, bad


@pytest.mark.parametrize("seed", [0, 3])
def test_pen_tip_at_default_noise_wins_kinematics_only(seed: int) -> None:
    """At 0.1 mm noise a wrong model's errors are ~100 noise levels: every sample is an
    outlier to it. An outlier must cost at least what coding its dimension freely costs
    (plus the bits that say it is one), else the model that constrains more dimensions
    wins with every sample an outlier (it did, with a cap of 4.5 nats a dimension, below
    the 5.4 of a free degree of freedom here)."""
    sim = simulate("point_on_plane", seed, SimulationOptions())
    samples = kinematics_only(sim.samples)
    result = infer_segment(samples, PAPER_THRESHOLDS, InferenceOptions())
    sel = result.extra["kinematic_selection"]
    # A winner must explain the motion: its position errors at the noise level.
    win = result.winner
    assert win is not None
    p = win.model.kinematic_error(batch_from_samples(samples), win.fit.alpha)
    assert np.median(p) < 5.0 * sel["noise"]["position_m"], (result.constraint, sel)
    assert result.constraint == "point_on_plane", sel


# -- 6. the threshold rule ---------------------------------------------------------------


def test_kinematics_threshold_is_the_old_rule() -> None:
    sim = simulate("planar", 4, SimulationOptions())
    samples = kinematics_only(sim.samples)
    result = infer_segment(samples, PAPER_THRESHOLDS,
                           InferenceOptions(selection="kinematics_threshold"))
    assert result.mode == "kinematics_threshold"
    assert "kinematic_selection" not in result.extra
    for c in result.candidates:
        assert c.description_length is None
        assert "description_length" not in c.to_report()
        np.testing.assert_array_equal(
            c.position_ok, c.kinematic_error <= DEFAULT_THRESHOLDS[c.constraint].position)
    assert result.constraint == threshold_rule(result)
    assert result.constraint == "planar"
    # The planar segment passes the pen tip's criterion too: the rule takes fewer DOF.
    n = result.n_samples
    assert candidate(result, "point_on_plane").position_ok.sum() >= 0.9 * n
    # At the strictest fraction (every sample) the rule still is the same rule.
    strict = infer_segment(samples, PAPER_THRESHOLDS,
                           InferenceOptions(selection="kinematics_threshold",
                                            kinematic_fraction=1.0))
    assert strict.constraint == threshold_rule(strict, 1.0)


# -- 7. the description-length formula ---------------------------------------------------


def description_lengths(result: SegmentResult, samples: Samples
                        ) -> tuple[dict[str, float], float, float, float, dict[str, int]]:
    """The docstring's formula of ``kinematic_description_lengths``, re-evaluated:

        DL_m = sum_i 1/2 min(p_i^2 / s_p^2 + o_i^2 / s_o^2, c (k_p + k_o))
               + n dof_m l + 1/2 P_m log n,   l = log(E / (s_p sqrt(2 pi e))),
        c = max(9, 2 (l + log 20))

    p the cgi kinematic error (k_p = the criterion's position dimensions), o the
    rotation residual times L (k_o its width), E the motion extent, P the free geometric
    parameters (alpha less its parameter equations); s_p the second smallest (the
    smallest with one model) per-dimension trimmed (smallest 90 %) mean square position
    error over the models that can win, floored at 10 um; s_o the white orientation
    noise times L and at least s_p.
    Returns (lengths, s_p, s_o, the per-DOF cost, the samples at the cap)."""
    batch = batch_from_samples(samples)
    n = len(samples)
    errors = {}
    for c in result.candidates:
        p2 = c.model.kinematic_error(batch, c.fit.alpha) ** 2
        kp, _ = c.model.criterion_dimensions()
        turn = c.model.rotation_residual(batch, c.fit.alpha)
        o2 = np.zeros(n) if turn is None else L**2 * np.sum(turn**2, axis=1)
        ko = 0 if turn is None else turn.shape[1]
        errors[c.constraint] = (c, p2, o2, kp, ko)
    keep = int(np.ceil(0.9 * n))
    per_dim = sorted(np.mean(np.sort(p2)[:keep]) / kp for c, p2, _, kp, _ in errors.values()
                     if kp and c.fit.success and c.not_determined is None)
    s_p = max(float(np.sqrt(per_dim[1] if len(per_dim) > 1 else per_dim[0])), 1e-5)
    s_o = max(s_p, L * rotation_noise_rad(samples))
    per_dof = float(np.log(motion_extent(samples) / (s_p * np.sqrt(2 * np.pi * np.e))))
    lengths, capped = {}, {}
    for name, (c, p2, o2, kp, ko) in errors.items():
        z2 = p2 / s_p**2 + o2 / s_o**2
        cap = max(9.0, 2.0 * (max(per_dof, 1.0) + np.log(20.0))) * (kp + ko)
        capped[name] = int(np.count_nonzero(z2 > cap))
        free = c.model.n_params - len(c.model.parameter_equations(c.fit.alpha)[0])
        lengths[name] = (0.5 * float(np.sum(np.minimum(z2, cap)))
                         + n * c.model.dof * per_dof + 0.5 * free * np.log(n))
    return lengths, s_p, s_o, per_dof, capped


@pytest.mark.parametrize(("seed", "outliers"), [(0, 0.0), (5, 0.02)])
def test_description_length_formula(seed: int, outliers: float) -> None:
    """On a clean hinge segment, and on one with 2 % gross outliers (so that the cap of
    the per-sample cost is reached too)."""
    sim = simulate("axial_rotation", seed, SimulationOptions())
    samples = kinematics_only(sim.samples)
    if outliers:
        samples, _ = inject_outliers(samples, outliers, np.random.default_rng(seed))
    result = infer_segment(samples, PAPER_THRESHOLDS, InferenceOptions())
    assert result.constraint == "axial_rotation"
    sel = result.extra["kinematic_selection"]
    lengths, s_p, s_o, per_dof, capped = description_lengths(result, samples)
    assert (min(capped["axial_rotation"], capped["planar"]) > 0) == (outliers > 0)
    assert sel["noise"]["position_m"] == pytest.approx(s_p, rel=1e-9)
    assert sel["noise"]["orientation_m"] == pytest.approx(s_o, rel=1e-9)
    assert per_dof > 1.0  # above the code's floor of one nat: the docstring's formula holds
    for name in ("axial_rotation", "planar"):
        c = candidate(result, name)
        assert c.fit.success and c.not_determined is None
        assert sel["description_length"][name] == pytest.approx(lengths[name], rel=1e-6)
        assert c.description_length == pytest.approx(lengths[name], rel=1e-6)
    # The algebra: the length difference is the error terms' difference plus the coding of
    # (3 - 1) free DOF per sample over the extent, plus the parameters' difference.
    n = result.n_samples
    free = {"axial_rotation": 11 - 2, "planar": 6 - 1}  # alpha less its parameter equations
    costs = {name: lengths[name] - n * DOF[name] * per_dof - 0.5 * free[name] * np.log(n)
             for name in free}
    hinge, plane = candidate(result, "axial_rotation"), candidate(result, "planar")
    assert plane.description_length is not None and hinge.description_length is not None
    difference = plane.description_length - hinge.description_length
    dof_term = n * (3 - 1) * np.log(
        motion_extent(samples) / (sel["noise"]["position_m"] * np.sqrt(2 * np.pi * np.e)))
    parameter_term = 0.5 * (free["planar"] - free["axial_rotation"]) * np.log(n)
    assert difference == pytest.approx(costs["planar"] - costs["axial_rotation"] + dof_term
                                       + parameter_term, rel=1e-6)
    # On a hinge the plane's errors are at the noise too (the body origin moves in the
    # circle's plane and turns about its normal): the difference is about the DOF term.
    assert abs(costs["planar"] - costs["axial_rotation"]) < 0.1 * dof_term
    assert difference == pytest.approx(dof_term, rel=0.1)
