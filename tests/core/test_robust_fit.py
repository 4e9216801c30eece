"""Robust (Tukey IRLS) kinematic fit, outlier reporting and convergence (core/fit.py).

Gross outliers are injected into simulated segments as a real tracker produces them:
single-frame position jumps (0.05-0.5 m) and orientation flips (10-45 degrees), with the
velocities then differentiated from the corrupted poses by the loader's own
Savitzky-Golay (``cgi_infer.io.sync.pose_velocities``), so an outlier's neighbours carry
corrupted velocities too. The expected geometry is the simulator's (independent of the
fit); directions are compared up to sign and axis lines where the object moves.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cgi_infer.core.errors import CoreError
from cgi_infer.core.fit import (
    OUTLIER_SCALES,
    batch_from_samples,
    fit_model,
    fit_sample_indices,
    objective,
    refine_fit,
    robust_scale,
    sample_residual_norms,
    sample_residual_parts,
)
from cgi_infer.core.infer import infer_segment
from cgi_infer.core.models import MODELS
from cgi_infer.core.options import PAPER_OPTIONS, InferenceOptions
from cgi_infer.core.samples import Samples
from cgi_infer.core.select import Votes, select_by_votes
from cgi_infer.core.sim import (
    CONSTRAINT_TYPES,
    SimulatedSegment,
    SimulationOptions,
    simulate_segment,
)
from cgi_infer.core.thresholds import PAPER_THRESHOLDS
from cgi_infer.io.streams import PoseStream
from cgi_infer.io.sync import SyncOptions, pose_velocities
from tests.core.test_fit import line_distance

DEFAULT = SimulationOptions()  # 120 Hz, 6 s, default noise (0.1 mm, 5e-4 rad)
OUTLIER_FRACTION = 0.05


# -- helpers ---------------------------------------------------------------------------


def inject_outliers(samples: Samples, fraction: float, rng: np.random.Generator
                    ) -> tuple[Samples, np.ndarray]:
    """``samples`` with ``fraction`` of the frames gross outliers, and their indices.

    Half of them (at random) are position jumps of 0.05-0.5 m in a random direction, the
    others orientation flips by 10-45 degrees about a random axis. Velocities and angular
    velocities are then differentiated from the corrupted poses (every sample), as the
    loader does on a real stream. The wrench is kept as it is.
    """
    n = len(samples)
    k = max(1, round(fraction * n))
    idx = np.sort(rng.choice(np.arange(3, n - 3), size=k, replace=False))
    jump = rng.random(k) < 0.5
    dirs = rng.normal(size=(k, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    position = samples.position.copy()
    quat = samples.quat_xyzw.copy()
    position[idx[jump]] += rng.uniform(0.05, 0.5, size=int(jump.sum()))[:, None] * dirs[jump]
    angles = np.deg2rad(rng.uniform(10.0, 45.0, size=int((~jump).sum())))
    flipped = (Rotation.from_rotvec(angles[:, None] * dirs[~jump])
               * Rotation.from_quat(quat[idx[~jump]])).as_quat()
    signs = np.sign(np.einsum("ni,ni->n", flipped, quat[idx[~jump]]))
    quat[idx[~jump]] = flipped * signs[:, None]  # keep the stream sign-continuous
    stream = PoseStream("/object", samples.t_ns, position, quat)
    v, omega, valid = pose_velocities(stream, SyncOptions(max_gap_s=1.0))
    assert np.all(valid)
    out = replace(samples, position=position, quat_xyzw=quat, velocity=v, angular_velocity=omega)
    return out, idx


def simulate(constraint: str, seed: int, options: SimulationOptions = DEFAULT
             ) -> SimulatedSegment:
    return simulate_segment(constraint, np.random.default_rng(seed), options)


def corrupted(constraint: str, seed: int, fraction: float = OUTLIER_FRACTION
              ) -> tuple[SimulatedSegment, Samples, np.ndarray]:
    sim = simulate(constraint, seed)
    samples, idx = inject_outliers(sim.samples, fraction, np.random.default_rng(10_000 + seed))
    return sim, samples, idx


def angle_deg(a: Any, b: Any) -> float:
    """Angle between two directions up to sign (degrees)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = abs(float(a @ b)) / float(np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(min(1.0, c))))


def geometry_error(constraint: str, fitted: dict[str, Any], truth: dict[str, Any],
                   near: np.ndarray) -> dict[str, float]:
    """The errors the brief asks for: point (m), normal / axis (deg), axis line (m)."""
    if constraint == "fixed_point":
        return {"point": float(np.linalg.norm(np.subtract(fitted["point_world"],
                                                          truth["point_world"])))}
    if constraint == "planar":
        return {"normal": angle_deg(fitted["plane_normal_world"], truth["plane_normal_world"])}
    assert constraint == "axial_rotation"
    return {
        "axis": angle_deg(fitted["axis_direction_world"], truth["axis_direction_world"]),
        "line": line_distance(truth["axis_point_world"], truth["axis_direction_world"],
                              fitted["axis_point_world"], fitted["axis_direction_world"], near),
    }


TOLERANCE = {"point": 2e-3, "normal": 1.0, "axis": 1.0, "line": 3e-3}


# -- 1. gross outliers do not move a robust fit ------------------------------------------

# Cases that failed while one robust scale covered the pose and the velocity rows (the
# corrupted velocities of an outlier's neighbours inflated it): kept to show they pass now.
FAILING = {("fixed_point", 1), ("fixed_point", 3),
           ("axial_rotation", 0), ("axial_rotation", 1), ("axial_rotation", 3)}
NOT_NAMED = {("fixed_point", 0), ("fixed_point", 1), ("planar", 1),
             ("axial_rotation", 0), ("axial_rotation", 1)}
ROBUST_MODELS = ("fixed_point", "planar", "axial_rotation")
SEEDS = range(6)


def fit_errors(constraint: str, sim: SimulatedSegment, samples: Samples, seed: int
               ) -> dict[str, dict[str, float]]:
    """Geometry errors (see :func:`geometry_error`) of the robust and the plain fit."""
    model = MODELS[constraint]
    batch = batch_from_samples(samples)
    near = sim.truth.position.mean(axis=0)
    errors = {}
    for loss in ("tukey", "linear"):
        fit = fit_model(model, batch, loss=loss, rng=np.random.default_rng(seed))
        assert fit.loss == loss
        errors[loss] = geometry_error(constraint, model.report_parameters(fit.alpha, batch),
                                      dict(sim.params), near)
    return errors


def assert_robust_recovers_and_plain_does_not(errors: dict[str, dict[str, float]],
                                              share: float = 1.0) -> None:
    """The robust fit within ``share`` of the tolerances; least squares on the same data
    clearly worse: beyond the tolerance, or five times the robust error, in the worst
    of the geometry's measures (so the test shows that the robust loss matters)."""
    robust, plain = errors["tukey"], errors["linear"]
    bad = {k: e for k, e in robust.items() if e > share * TOLERANCE[k]}
    assert not bad, f"robust fit off: {robust} (least squares: {plain})"
    worst = max(plain, key=lambda k: plain[k] / TOLERANCE[k])
    assert plain[worst] > TOLERANCE[worst] or plain[worst] > 5.0 * robust[worst], (robust, plain)


@pytest.mark.parametrize(("constraint", "seed"), [(c, s) for c in ROBUST_MODELS for s in SEEDS])
def test_gross_outliers_do_not_move_the_robust_fit(constraint: str, seed: int) -> None:
    """5 % outlier frames, velocities differentiated from the corrupted poses."""
    sim, samples, _ = corrupted(constraint, seed)
    assert_robust_recovers_and_plain_does_not(fit_errors(constraint, sim, samples, seed))


@pytest.mark.parametrize("constraint", ROBUST_MODELS)
@pytest.mark.parametrize("seed", SEEDS)
def test_pose_outliers_alone_do_not_move_the_robust_fit(constraint: str, seed: int) -> None:
    """The same corrupted poses with the simulator's own velocities (the corruption not
    spread to the neighbours): the robust fit is within a tenth of the tolerances on
    every seed, the failing ones above included, and least squares is not."""
    sim, samples, _ = corrupted(constraint, seed)
    samples = replace(samples, velocity=sim.samples.velocity,
                      angular_velocity=sim.samples.angular_velocity)
    assert_robust_recovers_and_plain_does_not(fit_errors(constraint, sim, samples, seed),
                                              share=0.1)


@pytest.mark.parametrize(("constraint", "seed"), sorted(FAILING | NOT_NAMED))
def test_spread_velocity_corruption_would_inflate_one_shared_scale(constraint: str, seed: int
                                                                   ) -> None:
    """Why the pose and the velocity rows keep their own robust scales: at the TRUE
    geometry the scale of the combined residual norms is several times larger with the
    velocities differentiated from the corrupted poses than with clean ones (no longer
    the noise level), while the pose rows' own scale is not."""
    sim, dirty, _ = corrupted(constraint, seed)
    clean = replace(dirty, velocity=sim.samples.velocity,
                    angular_velocity=sim.samples.angular_velocity)
    model = MODELS[constraint]
    ref = (sim.truth.position[0], sim.truth.quat_xyzw[0])
    alpha = model.alpha_from_report(sim.params, reference_pose=ref)
    scales = [robust_scale(sample_residual_norms(model, batch_from_samples(s), alpha))
              for s in (clean, dirty)]
    assert scales[1] > 3.0 * scales[0], scales
    pose = [robust_scale(sample_residual_parts(model, batch_from_samples(s), alpha)[0])
            for s in (clean, dirty)]
    assert pose[1] < 1.5 * pose[0], pose


# -- 2. the robust fit names its outliers ------------------------------------------------


def tainted(n: int, idx: np.ndarray, half: int) -> np.ndarray:
    """Samples within ``half`` of an injected frame (their velocities are corrupted)."""
    out = np.zeros(n, dtype=bool)
    for i in idx:
        out[max(0, i - half): i + half + 1] = True
    return out


@pytest.mark.parametrize(("constraint", "seed"), [(c, s) for c in ROBUST_MODELS
                                                   for s in range(4)])
def test_robust_fit_names_its_outliers(constraint: str, seed: int) -> None:
    _, samples, idx = corrupted(constraint, seed)
    n = len(samples)
    model = MODELS[constraint]
    rng = np.random.default_rng(3)
    take = fit_sample_indices(n, 300, rng)
    batch = batch_from_samples(samples.select(take))
    fit = fit_model(model, batch, rng=rng)
    injected = np.isin(take, idx)  # the injected frames that landed in the fit batch
    assert injected.sum() >= 5
    # Per sample: n_outliers counts the samples beyond OUTLIER_SCALES robust scales of the
    # pose-row residual norms (module docstring): the injected frames (the neighbours'
    # corrupted velocities are weighted in their own group, not counted).
    rho, _ = sample_residual_parts(model, batch, fit.alpha)
    scale = 1.4826 * float(np.median(rho))
    assert fit.scale == pytest.approx(scale, rel=1e-12)
    flagged = rho > OUTLIER_SCALES * scale
    assert fit.n_outliers == int(flagged.sum())
    near = tainted(n, idx, 6)[take]
    assert np.count_nonzero(flagged & ~near) <= 0.01 * take.size
    assert fit.n_outliers >= 0.8 * injected.sum()
    assert flagged[injected].mean() >= 0.8, f"scale {scale:.2e} m"


@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
def test_robust_fit_flags_almost_nothing_on_clean_data(constraint: str) -> None:
    sim = simulate(constraint, 20)
    batch = batch_from_samples(sim.samples)
    fit = fit_model(MODELS[constraint], batch, rng=np.random.default_rng(0))
    assert fit.loss == "tukey" and fit.success
    assert fit.n_outliers <= 0.01 * len(batch)
    assert fit_model(MODELS[constraint], batch, loss="linear").n_outliers == 0


@pytest.mark.parametrize("constraint", ["planar", "axial_rotation"])
def test_inference_reports_the_winners_outliers(constraint: str) -> None:
    sim, samples, idx = corrupted(constraint, 0)
    result = infer_segment(samples, PAPER_THRESHOLDS, InferenceOptions())
    assert result.constraint == constraint
    win = result.winner
    assert win is not None
    # Indices into the segment (all of it, not just the fit samples).
    assert win.outliers.dtype.kind == "i"
    assert np.all((win.outliers >= 0) & (win.outliers < len(samples)))
    assert np.all(np.diff(win.outliers) > 0)
    assert np.isin(idx, win.outliers).mean() >= 0.8
    report = win.to_report()["outliers"]
    assert report["count"] == win.outliers.size
    times = report["times"]
    assert 0 < len(times) <= report["count"]
    expected = [int(t) * 1e-9 for t in samples.t_ns[win.outliers[: len(times)]]]
    np.testing.assert_allclose(times, expected, rtol=0, atol=1e-6)
    assert times[0] >= samples.t_ns[0] * 1e-9 - 1e-6
    # The whole segment report carries it too.
    entry = next(c for c in result.to_report()["candidates"] if c["constraint"] == constraint)
    assert entry["outliers"]["count"] == win.outliers.size
    # On the clean segment the same inference names (almost) none.
    clean = infer_segment(sim.samples, PAPER_THRESHOLDS, InferenceOptions())
    assert clean.constraint == constraint and clean.winner is not None
    assert clean.winner.outliers.size <= 0.01 * len(sim.samples)


# -- 3. on clean data robustness costs no accuracy ---------------------------------------


def geometry_difference(constraint: str, a: dict[str, Any], b: dict[str, Any],
                        near: np.ndarray) -> tuple[float, float]:
    """(largest direction difference in degrees, largest length difference in m)."""
    degrees, metres = [0.0], [0.0]
    for key in ("plane_normal_world", "axis_direction_world", "normal_body"):
        if key in a:
            degrees.append(angle_deg(a[key], b[key]))
    if "plane_offset" in a:
        sign = np.sign(np.dot(a["plane_normal_world"], b["plane_normal_world"]))
        metres.append(abs(a["plane_offset"] - sign * b["plane_offset"]))
    for key in ("point_world", "point_body"):
        if key in a:
            metres.append(float(np.linalg.norm(np.subtract(a[key], b[key]))))
    if "axis_point_world" in a:
        metres.append(line_distance(a["axis_point_world"], a["axis_direction_world"],
                                    b["axis_point_world"], b["axis_direction_world"], near))
    if "radius" in a:
        metres.append(abs(a["radius"] - b["radius"]))
    return max(degrees), max(metres)


@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
def test_robust_fit_equals_least_squares_on_clean_data(constraint: str) -> None:
    sim = simulate(constraint, 30)
    model = MODELS[constraint]
    batch = batch_from_samples(sim.samples)
    robust = fit_model(model, batch, loss="tukey", rng=np.random.default_rng(0))
    plain = fit_model(model, batch, loss="linear", rng=np.random.default_rng(0))
    degrees, metres = geometry_difference(
        constraint, model.report_parameters(robust.alpha, batch),
        model.report_parameters(plain.alpha, batch), sim.truth.position.mean(axis=0))
    assert degrees < 0.05 and metres < 1e-4, (degrees, metres)
    # Both are at the least-squares optimum: the robust one within a part in a thousand.
    assert objective(model, batch, robust.alpha) <= 1.001 * objective(model, batch, plain.alpha)


# -- 4. convergence ----------------------------------------------------------------------


@pytest.mark.parametrize(("motion", "name"), [("axial_rotation", "axial_rotation"),
                                              ("fixed_point", "axial_rotation"),
                                              ("fixed_point", "concentric_cylinder")])
@pytest.mark.parametrize("loss", ["tukey", "linear"])
def test_refine_fit_converges_what_a_short_budget_did_not(motion: str, name: str, loss: str
                                                          ) -> None:
    sim = simulate(motion, 5)
    model = MODELS[name]
    batch = batch_from_samples(sim.samples)
    short = fit_model(model, batch, loss=loss, max_nfev=2, rng=np.random.default_rng(0))
    assert not short.success
    assert "not converge" in short.message
    refined = refine_fit(model, batch, short)
    assert refined.success, refined.message
    assert refined.loss == loss
    before = objective(model, batch, short.alpha)
    after = objective(model, batch, refined.alpha)
    assert refined.cost == pytest.approx(after, rel=1e-12)
    # A robust fit minimises the weighted objective, so at a point the short run already
    # reached it may end a hair higher in the plain one (parts in 1e9); never more.
    assert after <= before * (1.0 + (1e-6 if loss == "tukey" else 1e-12))
    if motion != name:  # a wrong model crawls: the refinement still gains
        assert after < 0.99 * before
    assert refine_fit(model, batch, refined) is refined  # nothing to do for a converged fit


@pytest.mark.parametrize("constraint", ["planar", "axial_rotation"])
def test_inference_refines_the_winner_under_a_tiny_budget(constraint: str) -> None:
    sim = simulate(constraint, 3)
    batch = batch_from_samples(sim.samples)
    assert not fit_model(MODELS[constraint], batch, max_nfev=2).success
    result = infer_segment(sim.samples, PAPER_THRESHOLDS, InferenceOptions(fit_max_nfev=2))
    assert result.constraint == constraint
    win = result.winner
    assert win is not None and win.fit.success
    assert "not converge" not in win.fit.message
    assert win.to_report()["fit"]["success"] is True
    assert "excluded" not in win.to_report()
    # The fits the budget left unconverged are reported as excluded and cannot vote.
    stuck = [c for c in result.candidates if not c.fit.success]
    assert stuck, "expected some fits left unconverged by fit_max_nfev=2"
    for c in stuck:
        report = c.to_report()
        assert report["fit"]["success"] is False
        assert "excluded" in report and "converge" in report["excluded"]
        assert c.votes().converged is False
    for c in result.candidates:
        if c.fit.success:  # can vote, unless the motion does not support it (a screw on a
            # hinge: its pitch advances it by noise)
            assert c.votes().converged is (c.unsupported is None)


def test_votes_of_an_unconverged_fit_never_win() -> None:
    def votes(name: str, dof: int, eligible: int, converged: bool) -> Votes:
        return Votes(constraint=name, dof=dof, position_ok=eligible, force_ok=eligible,
                     moment_ok=eligible, eligible=eligible, fit_error_mean=1e-4,
                     converged=converged)

    stuck = votes("fixed_point", 3, 1000, False)
    table = [stuck, votes("planar", 3, 10, True), votes("point_on_plane", 5, 500, True)]
    for order in (table, table[::-1]):
        assert select_by_votes(order, 1000, 0.0) == "point_on_plane"
    # Fewer DOF does not help it either, nor being alone.
    stuck1 = votes("prismatic", 1, 1000, False)
    assert select_by_votes([stuck1, votes("planar", 3, 1, True)], 1000, 0.0) == "planar"
    assert select_by_votes([stuck, stuck1], 1000, 0.0) == "unknown"
    # The check can fail: converged, the same votes win.
    assert select_by_votes([replace(stuck, converged=True), *table[1:]], 1000, 0.0) \
        == "fixed_point"


# -- 5. options --------------------------------------------------------------------------


def test_bad_loss_and_budget_are_rejected() -> None:
    with pytest.raises(ValueError, match="loss"):
        InferenceOptions(loss="nope")
    with pytest.raises(ValueError, match="fit_max_nfev"):
        InferenceOptions(fit_max_nfev=0)
    with pytest.raises(ValueError, match="fit_max_nfev"):
        InferenceOptions(fit_max_nfev=-3)
    assert InferenceOptions(fit_max_nfev=1).fit_max_nfev == 1
    assert InferenceOptions().loss == "tukey"
    sim = simulate("planar", 0, SimulationOptions(duration_s=1.0))
    batch = batch_from_samples(sim.samples)
    with pytest.raises(CoreError, match="loss"):
        fit_model(MODELS["planar"], batch, loss="nope")


def test_paper_options_are_the_papers_method() -> None:
    assert PAPER_OPTIONS.loss == "linear"
    assert PAPER_OPTIONS.kinematic_criteria == "paper"
    assert PAPER_OPTIONS.angle_weight_m == 1.0
    assert PAPER_OPTIONS.min_motion_m == 0
    assert PAPER_OPTIONS.undecided_ties is False
