"""Force and moment thresholds derived from the noise (``thresholds: auto``): the noise's
propagation through the reaction and friction removal, its dimension counting, and the
stated false rejection rate under Monte Carlo."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

from cgi_infer.core.fit import batch_from_samples
from cgi_infer.core.forces import wrench_criteria
from cgi_infer.core.infer import infer_segment
from cgi_infer.core.models import MODELS
from cgi_infer.core.noise import (
    NoiseLevels,
    wrench_noise_sources,
    wrench_thresholds_from_moments,
)
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.sim import NoiseModel, SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import PAPER_THRESHOLDS

#: Friction- and gravity-free segments with noise-free poses: the true model's wrench
#: errors are the sensor noise's alone.
CLEAN = SimulationOptions(noise=NoiseModel.none(), gravity=False, friction_force_n=0.0,
                          friction_moment_nm=0.0, duration_s=5.0)
SIGMA_F, L = 0.01, 0.1


def _truth(kind: str, seed: int = 3):
    sim = simulate_segment(kind, np.random.default_rng(seed), CLEAN)
    model = MODELS[kind]
    ref = (sim.truth.position[0], sim.truth.quat_xyzw[0])
    alpha = model.alpha_from_report(sim.params, reference_pose=ref)
    return sim, model, alpha


def _noise(sigma_m: float) -> NoiseLevels:
    return NoiseLevels(position_m=0.0, orientation_rad=0.0, force_n=SIGMA_F,
                       moment_nm=sigma_m, n_samples=100)


@pytest.mark.parametrize(("kind", "k"), [("fixed_point", 3), ("point_on_plane", 1),
                                         ("axial_rotation", 5), ("planar", 3)])
def test_residual_dimension_is_six_less_the_reaction(kind: str, k: int) -> None:
    """With the moment noise L times the force noise the weighted noise is isotropic and
    the residual an orthogonal projection: with no friction removal (every sample at
    rest) its covariance's trace is (6 - k) noise variances, k the reaction's columns;
    a wrong count of the reaction's dimensions fails."""
    sim, model, alpha = _truth(kind)
    batch = batch_from_samples(sim.samples)
    f, n = sim.samples.force, sim.samples.moment
    assert f is not None and n is not None
    crit = wrench_criteria(model, batch, alpha, f, n, gravity=False, moment_length=L,
                           rest_speed=1e9, noise_sources=wrench_noise_sources(
                               _noise(L * SIGMA_F), f, n, 0.0))
    assert crit.noise_moments is not None
    dims = crit.noise_moments[:, 0] / SIGMA_F**2 + crit.noise_moments[:, 2] / (L * SIGMA_F)**2
    np.testing.assert_allclose(dims, 6 - k, atol=1e-6)


def test_ball_joint_at_the_origin_counts_three_moment_and_no_force_dimensions() -> None:
    """A ball joint whose centre is the body origin carries every force and no moment:
    the force threshold is 0 and the moment threshold the chi(3) quantile of the moment
    noise (chi(2) or chi(1) would be too tight, chi(6) too loose)."""
    sim, model, alpha = _truth("fixed_point")
    # Move the body origin to the centre: the same motion, the point at s_bar = 0.
    centre = alpha[model.body_point_slice]
    rot = sim.samples.rotation
    samples = dataclasses.replace(
        sim.samples, position=sim.samples.position + np.einsum("nij,j->ni", rot, centre),
        velocity=sim.samples.velocity + np.cross(sim.samples.angular_velocity,
                                                 np.einsum("nij,j->ni", rot, centre)),
        moment=sim.samples.moment - np.cross(np.einsum("nij,j->ni", rot, centre),
                                             sim.samples.force))
    alpha0 = alpha.copy()
    alpha0[model.body_point_slice] = 0.0
    batch = batch_from_samples(samples)
    sigma_m = 2e-3
    crit = wrench_criteria(model, batch, alpha0, samples.force, samples.moment, gravity=False,
                           rest_speed=1e9, noise_sources=wrench_noise_sources(
                               _noise(sigma_m), samples.force, samples.moment, 0.0))
    assert crit.noise_moments is not None
    rate = 1e-3
    f_lim, n_lim = wrench_thresholds_from_moments(crit.noise_moments, rate)
    np.testing.assert_allclose(f_lim, 0.0, atol=1e-9)
    np.testing.assert_allclose(n_lim, sigma_m * np.sqrt(chi2.ppf(1 - rate, 3)), rtol=1e-6)


@pytest.mark.parametrize("rest_speed", [1e-3, 1e9])
@pytest.mark.parametrize("kind", ["axial_rotation", "fixed_point", "point_on_plane"])
def test_true_model_rejects_at_the_stated_rate(kind: str, rest_speed: float) -> None:
    """Monte Carlo: white sensor noise of known s.d. on a constraint-satisfying segment
    (true geometry; sequential friction removal along the exact velocities, or none, as
    at rest): the share of samples over the derived force and moment thresholds is the
    stated rate (1e-2 here, to be measurable: 40 draws of 600 samples), counted where
    the residual has a dimension (a moving hinge's friction removal takes its last)."""
    sim, model, alpha = _truth(kind)
    batch = batch_from_samples(sim.samples)
    f, n = sim.truth.force, sim.truth.moment
    assert f is not None and n is not None
    sigma_m = 1.5e-3
    rng = np.random.default_rng(11)
    rate = 1e-2
    over_f = over_n = 0
    live_f = live_n = 0
    for _ in range(40):
        fn = f + rng.normal(0.0, SIGMA_F, f.shape)
        nn = n + rng.normal(0.0, sigma_m, n.shape)
        crit = wrench_criteria(model, batch, alpha, fn, nn, gravity=False,
                               rest_speed=rest_speed,
                               noise_sources=wrench_noise_sources(_noise(sigma_m), fn, nn, 0.0))
        assert crit.noise_moments is not None
        f_lim, n_lim = wrench_thresholds_from_moments(crit.noise_moments, rate)
        lf, ln = f_lim > 1e-6, n_lim > 1e-9
        over_f += int(np.sum(crit.f_error[lf] > f_lim[lf]))
        over_n += int(np.sum(crit.n_error[ln] > n_lim[ln]))
        live_f += int(lf.sum())
        live_n += int(ln.sum())
        # where the reaction takes every dimension there is no error to reject
        assert np.all(crit.f_error[~lf] < 1e-6) and np.all(crit.n_error[~ln] < 1e-6)
    if rest_speed > 1.0:  # no removal: the residual has its 6 - k dimensions everywhere
        assert max(live_f, live_n) >= 5000
    for over, live in ((over_f, live_f), (over_n, live_n)):
        if live >= 5000:  # at least 50 rejections expected
            assert 0.6 * rate < over / live < 1.5 * rate, (over, live)


def test_auto_rejects_a_ball_joint_on_hinge_data() -> None:
    """The reason for deriving moment thresholds: Table 3's 0.2 N m lets a hinge's
    carried moments pass as a ball joint's; the noise-derived threshold does not."""
    sim = simulate_segment("axial_rotation", np.random.default_rng(1000 * 5 + 0),
                           SimulationOptions(duration_s=5.0))
    auto = infer_segment(sim.samples, PAPER_THRESHOLDS,
                         InferenceOptions(auto_thresholds=True, friction="joint"))
    assert auto.constraint == "axial_rotation"
    ball = next(c for c in auto.candidates if c.constraint == "fixed_point")
    hinge = next(c for c in auto.candidates if c.constraint == "axial_rotation")
    assert ball.position_ok.mean() > 0.9  # the positions do not tell them apart
    assert ball.moment_ok is not None and ball.moment_ok.mean() < 0.2
    assert ball.eligible.sum() < 0.2 * hinge.eligible.sum()
    table = infer_segment(sim.samples, PAPER_THRESHOLDS, InferenceOptions(friction="joint"))
    ball_t = next(c for c in table.candidates if c.constraint == "fixed_point")
    assert ball_t.moment_ok is not None and ball_t.moment_ok.mean() > 0.5
    info = auto.extra["thresholds_auto"]
    assert set(info["force"]) == set(info["moment"]) == set(info["position"])
    assert info["moment"]["fixed_point"]["median"] < 0.02


def test_replacing_rows_of_the_batched_solver_matches_a_fresh_one() -> None:
    """The joint fit's dropped frictions are re-solved in place for those samples only;
    the same residuals and coefficients as solving the changed systems afresh."""
    from cgi_infer.core.forces import _BatchedLstsq

    rng = np.random.default_rng(5)
    mats = rng.normal(size=(50, 6, 5))
    mats[3, :, 2] = 0.0  # rank deficient already: pinv
    changed = mats.copy()
    rows = np.array([1, 3, 7, 49], dtype=np.intp)
    changed[rows, :, 4] = 0.0
    solver = _BatchedLstsq(mats)
    solver.replace_rows(rows, changed[rows])
    fresh = _BatchedLstsq(changed)
    y = rng.normal(size=(50, 6))
    np.testing.assert_allclose(solver.coefficients(y), fresh.coefficients(y), atol=1e-10)
    np.testing.assert_allclose(solver.residual(y[:, :, None]), fresh.residual(y[:, :, None]),
                               atol=1e-10)
