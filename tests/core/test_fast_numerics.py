"""The numerics written for speed (issue 12) against the library routines they replace:
the Levenberg-Marquardt of the fit against MINPACK's (``scipy.optimize.least_squares``),
the batched multiplier solve against ``np.linalg.pinv``, the residual-only evaluations
and the per-batch products against the full evaluation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from cgi_infer.core.fit import (
    _TOL,
    _Cache,
    _normal_equations,
    _residuals,
    _stack_scale,
    batch_from_samples,
    levenberg_marquardt,
    median,
    objective,
    quantile,
    sample_residual_norms,
    sample_residual_parts,
)
from cgi_infer.core.forces import _BatchedLstsq
from cgi_infer.core.models import MODELS
from cgi_infer.core.models.base import rotvecs_of
from cgi_infer.core.rotations import matrices_from_rotvecs, rotvecs_from_matrices, skew
from cgi_infer.core.sim import SimulationOptions, simulate_segment

SIM = SimulationOptions(duration_s=3.0)


def _batch(constraint: str, seed: int, count: int = 150):
    sim = simulate_segment(constraint, np.random.default_rng(seed), SIM)
    full = batch_from_samples(sim.samples)
    idx = np.sort(np.random.default_rng(seed).choice(len(full), count, replace=False))
    return full.take(idx)


def _rosenbrock(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    res = np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0], 0.5 * (x[2] - x[1])])
    jac = np.array([[-20.0 * x[0], 10.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -0.5, 0.5]])
    return res, jac


def test_levenberg_marquardt_matches_minpack_on_rosenbrock() -> None:
    calls = []

    def normal(x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        calls.append(x.copy())
        res, jac = _rosenbrock(x)
        return float(res @ res), jac.T @ jac, jac.T @ res

    x0 = np.array([-1.2, 1.0, 3.0])
    sol = least_squares(lambda x: _rosenbrock(x)[0], x0, jac=lambda x: _rosenbrock(x)[1],
                        method="lm", xtol=_TOL, ftol=_TOL, gtol=_TOL, max_nfev=200)
    x, ok, msg = levenberg_marquardt(normal, x0, max_nfev=200)
    assert ok and sol.success
    np.testing.assert_allclose(x, [1.0, 1.0, 1.0], atol=1e-7)
    np.testing.assert_allclose(x, sol.x, atol=1e-9)
    # The same trust-region path (one evaluation a trial step; the last steps onto
    # the exact zero residual may differ by rounding).
    assert abs(len(calls) - sol.nfev) <= 2
    # A budget too small to converge: not converged, scipy's message.
    _, ok, msg = levenberg_marquardt(normal, x0, max_nfev=3)
    assert not ok and "maximum number of function evaluations" in msg


# Every model with parameters (the free model has none: nothing to iterate).
@pytest.mark.parametrize("name", sorted(n for n in MODELS if MODELS[n].n_params))
@pytest.mark.parametrize("constraint", ["axial_rotation", "planar", "prismatic"])
def test_levenberg_marquardt_matches_minpack_on_model_fits(name: str, constraint: str) -> None:
    """From the model's data-driven start and a rotated restart, 6 and 40 evaluations:
    the same convergence verdict and objective as scipy's MINPACK (up to rounding; the
    plane through a drawer's line is ill-posed and left out)."""
    if name == "point_on_plane" and constraint == "prismatic":
        pytest.skip("ill-posed: the fit crawls along a valley, rounding decides where")
    model = MODELS[name]
    batch = _batch(constraint, 3)
    scale = _stack_scale(model, 0.1, 1.0)
    root_n = np.sqrt(len(batch))

    def jac(alpha: np.ndarray) -> np.ndarray:
        ev = model.evaluate(batch, alpha, basis=False)
        assert ev.jac is not None
        _, pjac = model.parameter_equations(alpha)
        return np.concatenate([(ev.jac * scale[..., None]).reshape(-1, model.n_params),
                               root_n * pjac])

    start = model.initial_guesses(batch)[0]
    starts = [start, *model.restart_guesses(batch, start, np.random.default_rng(1), 1)]
    for alpha0 in starts:
        for budget in (6, 40):
            sol = least_squares(lambda a: _residuals(model, batch, a, 0.1), alpha0, jac=jac,
                                method="lm", xtol=_TOL, ftol=_TOL, gtol=_TOL,
                                max_nfev=budget)
            cache = _Cache(model, batch, 0.1, 1.0)
            x, ok, _ = levenberg_marquardt(cache.normal_equations, alpha0, max_nfev=budget)
            assert ok == sol.success
            want = float(sol.fun @ sol.fun)
            got = _normal_equations(model, batch, x, scale)[0]
            assert got == pytest.approx(want, rel=1e-6)


def test_normal_equations_are_those_of_the_stacked_residuals() -> None:
    model = MODELS["axial_rotation"]
    batch = _batch("axial_rotation", 5)
    alpha = model.initial_guesses(batch)[0] + 0.01
    sqrt_w = np.random.default_rng(0).uniform(0.2, 1.0, size=(len(batch), 2))
    scale = _stack_scale(model, 0.1, 0.1) * sqrt_w.T[:, :, None]
    cost, h, g = _normal_equations(model, batch, alpha, scale)
    ev = model.evaluate(batch, alpha)
    pres, pjac = model.parameter_equations(alpha)
    root_n = np.sqrt(len(batch))
    res = np.concatenate([(ev.rows * scale).ravel(), root_n * pres])
    jac = np.concatenate([(ev.jac * scale[..., None]).reshape(-1, model.n_params),
                          root_n * pjac])
    assert cost == pytest.approx(float(res @ res), rel=1e-12)
    np.testing.assert_allclose(h, jac.T @ jac, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(g, jac.T @ res, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("constraint", sorted(MODELS))
def test_pose_only_normal_equations_are_those_at_velocity_weight_zero(constraint: str) -> None:
    """``pose_only`` leaves the velocity rows out: the same cost and normal equations as
    the stacked rows with the velocity weight 0 (the winner's geometry refit)."""
    model = MODELS[constraint]
    batch = _batch(constraint, 3)
    alpha = model.initial_guesses(batch)[0] + 0.01
    sqrt_w = np.random.default_rng(1).uniform(0.2, 1.0, size=(len(batch), 2))
    scale = _stack_scale(model, 0.0, 0.1) * sqrt_w.T[:, :, None]
    full = _normal_equations(model, batch, alpha, scale)
    pose = _normal_equations(model, batch, alpha, scale, pose_only=True)
    assert pose[0] == pytest.approx(full[0], rel=1e-12)
    np.testing.assert_allclose(pose[1], full[1], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(pose[2], full[2], rtol=1e-12, atol=1e-16)
    weighted = _normal_equations(model, batch, alpha,
                                 _stack_scale(model, 0.1, 0.1) * sqrt_w.T[:, :, None],
                                 pose_only=True)
    assert weighted[0] == pytest.approx(pose[0], rel=1e-12)  # only the pose rows count


def test_batched_lstsq_is_the_pseudo_inverse() -> None:
    """Full-rank samples through Gram-Schmidt, rank-deficient ones (a zero column, two
    equal columns) through the SVD: both as ``np.linalg.pinv(rcond=1e-9)``."""
    rng = np.random.default_rng(4)
    mats = rng.normal(size=(300, 6, 5))
    mats[:20, :, 4] = 0.0  # a friction direction at rest
    mats[20:40, :, 3] = mats[20:40, :, 1]  # dependent columns
    mats[40:60, :, 2] *= 1e-4  # badly scaled but of full rank
    y = rng.normal(size=(300, 6))
    solver = _BatchedLstsq(mats)
    assert set(solver.bad) >= set(range(40))
    pinv = np.linalg.pinv(mats, rcond=1e-9)
    np.testing.assert_allclose(solver.coefficients(y), np.einsum("nkj,nj->nk", pinv, y),
                               atol=1e-8)
    many = rng.normal(size=(300, 6, 3))
    want = many - mats @ (pinv @ many)
    np.testing.assert_allclose(solver.residual(many), want, atol=1e-10)
    # More columns than rows: every sample through the pseudo-inverse.
    wide = rng.normal(size=(50, 6, 7))
    np.testing.assert_allclose(_BatchedLstsq(wide).coefficients(y[:50]),
                               np.einsum("nkj,nj->nk", np.linalg.pinv(wide, rcond=1e-9),
                                         y[:50]), atol=1e-10)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_evaluation_without_jacobians_or_basis_has_the_same_rows(name: str) -> None:
    model = MODELS[name]
    batch = _batch("fixed_point", 6, 40)
    alpha = model.initial_guesses(batch)[0]
    full = model.evaluate(batch, alpha)
    rows = model.evaluate(batch, alpha, jacobians=False, basis=False)
    np.testing.assert_array_equal(full.rows, rows.rows)
    assert rows.jac is None and rows.basis_r is None
    with pytest.raises(ValueError, match="Jacobians"):
        _ = rows.jac_phi
    # delta Phi is Phi_r v + Phi_pi omega.
    dphi = (np.einsum("nkj,nj->nk", full.phi_r, batch.v)
            + np.einsum("nkj,nj->nk", full.phi_pi, batch.omega))
    np.testing.assert_allclose(full.delta_phi, dphi, atol=1e-12)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_evaluation_without_velocity_rows_has_the_same_pose_rows(name: str) -> None:
    """``velocity=False`` (a fit of the pose equations alone): Phi, its Jacobian and the
    wrench basis exactly those of the full evaluation, the velocity rows and their
    Jacobian 0; and the full evaluation (products shared between terms) agrees with a
    finite difference of Phi along the motion (delta Phi) and of alpha (the Jacobian)."""
    model = MODELS[name]
    batch = _batch("concentric_cylinder", 12, 60)
    alpha = model.initial_guesses(batch)[0] + 0.002
    full = model.evaluate(batch, alpha)
    pose = model.evaluate(batch, alpha, velocity=False)
    np.testing.assert_array_equal(pose.rows[0], full.rows[0])
    np.testing.assert_array_equal(pose.jac_phi, full.jac_phi)
    np.testing.assert_array_equal(pose.phi_r, full.phi_r)
    np.testing.assert_array_equal(pose.phi_pi, full.phi_pi)
    assert not np.any(pose.rows[1]) and not np.any(pose.jac_delta_phi)
    rows_only = model.evaluate(batch, alpha, jacobians=False, basis=False, velocity=False)
    np.testing.assert_array_equal(rows_only.rows, pose.rows)
    step = 1e-7
    for j in range(model.n_params):
        da = np.zeros(model.n_params)
        da[j] = step
        up = model.evaluate(batch, alpha + da, jacobians=False, basis=False).rows
        down = model.evaluate(batch, alpha - da, jacobians=False, basis=False).rows
        np.testing.assert_allclose((up - down) / (2 * step), full.jac[:, :, :, j],
                                   atol=1e-6, rtol=1e-5)


def test_pose_only_cache_values_are_the_functions_at_velocity_weight_zero() -> None:
    """The winner's geometry refit (velocity weight 0): the cache's objective and
    residual parts, evaluated without velocity rows, are :func:`objective` and
    :func:`sample_residual_parts` at velocity weight 0, to the bit."""
    model = MODELS["axial_rotation"]
    batch = _batch("axial_rotation", 13)
    alpha = model.initial_guesses(batch)[0] + 0.004
    cache = _Cache(model, batch, 0.0, 1.0)
    pose, vel = sample_residual_parts(model, batch, alpha, 0.0, 1.0)
    np.testing.assert_array_equal(cache.parts(alpha)[0], pose)
    np.testing.assert_array_equal(cache.parts(alpha)[1], vel)
    assert not np.any(vel)
    assert cache.objective(alpha) == objective(model, batch, alpha, 0.0, 1.0)


def test_pose_batch_products() -> None:
    batch = _batch("planar", 7, 30)
    b = np.array([0.1, -0.2, 0.3])
    np.testing.assert_allclose(batch.body_to_world(b), batch.A @ b, atol=1e-15)
    np.testing.assert_allclose(batch.world_to_body(b), np.einsum("nji,j->ni", batch.A, b),
                               atol=1e-15)
    np.testing.assert_allclose(batch.wa, skew(batch.omega) @ batch.A, atol=1e-15)
    np.testing.assert_allclose((batch.wa_rows @ b).reshape(-1, 3),
                               np.cross(batch.omega, batch.A @ b), atol=1e-14)
    np.testing.assert_allclose((batch.wat_rows @ b).reshape(-1, 3),
                               np.einsum("nji,j->ni", batch.wa, b), atol=1e-14)


def test_median_and_quantile_are_numpys() -> None:
    rng = np.random.default_rng(8)
    for n in (1, 2, 3, 10, 199, 200, 201):
        for _ in range(50):
            x = rng.standard_exponential(n) * 10.0 ** rng.uniform(-6.0, 0.0)
            assert median(x) == np.median(x)
            for q in (0.0, 0.25, 0.5, 0.9, 1.0):
                assert quantile(x, q) == np.quantile(x, q)


def test_cache_residual_parts_are_the_functions() -> None:
    model = MODELS["concentric_cylinder"]
    batch = _batch("concentric_cylinder", 9)
    alpha = model.initial_guesses(batch)[0] + 0.003
    cache = _Cache(model, batch, 0.1, 0.1)
    cache.set_sample_weights(np.full((len(batch), 2), 0.5))  # weights do not enter them
    pose, vel = sample_residual_parts(model, batch, alpha, 0.1, 0.1)
    np.testing.assert_array_equal(cache.parts(alpha)[0], pose)
    np.testing.assert_array_equal(cache.parts(alpha)[1], vel)
    np.testing.assert_allclose(cache.norms(alpha), sample_residual_norms(model, batch, alpha,
                                                                         0.1, 0.1))
    assert cache.objective(alpha) == objective(model, batch, alpha, 0.1, 0.1)
    res = _residuals(model, batch, alpha, 0.1, 0.1)
    assert cache.objective(alpha) == pytest.approx(float(res @ res), rel=1e-12)


def test_rotvecs_of_is_the_log_map() -> None:
    """The skew-part log map against the quaternion one, small turns, half turns (the
    general path) and everything between."""
    rng = np.random.default_rng(10)
    axes = rng.normal(size=(400, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0.0, np.pi, 300), [0.0, 1e-9, 1e-5],
                             np.pi - rng.uniform(0.0, 1e-3, 97)])
    rv = axes * angles[:, None]
    mats = matrices_from_rotvecs(rv)
    got = rotvecs_of(mats)
    np.testing.assert_allclose(got, rotvecs_from_matrices(mats), atol=1e-9)
    # Away from the half turn (where the sign of the axis is a convention): the input.
    keep = angles < np.pi - 1e-3
    np.testing.assert_allclose(got[keep], rv[keep], atol=1e-9)
