"""Constraint models: analytic derivatives against finite differences, and the
kinematic identities of the paper's appendix, at random configurations."""

from __future__ import annotations

import numpy as np
import pytest

from cgi_infer.core.models import MODELS, PoseBatch
from cgi_infer.core.rotations import (
    g_matrices_xyzw,
    matrices_from_quats_xyzw,
    matrices_from_rotvecs,
    normalize_quats_xyzw,
    quats_xyzw_from_rotvecs,
)

NAMES = list(MODELS)


def random_batch(rng: np.random.Generator, n: int = 7) -> tuple[PoseBatch, np.ndarray]:
    q = normalize_quats_xyzw(rng.normal(size=(n, 4)))
    batch = PoseBatch(
        r=rng.normal(scale=0.5, size=(n, 3)),
        A=matrices_from_quats_xyzw(q),
        v=rng.normal(scale=0.2, size=(n, 3)),
        omega=rng.normal(scale=1.0, size=(n, 3)),
    )
    return batch, q


def random_alpha(name: str, rng: np.random.Generator) -> np.ndarray:
    model = MODELS[name]
    alpha = rng.normal(scale=0.3, size=model.n_params)
    return alpha


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_phi_r_matches_finite_differences(name: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    model = MODELS[name]
    batch, _ = random_batch(rng)
    alpha = random_alpha(name, rng)
    ev = model.evaluate(batch, alpha)
    h = 1e-6
    for i in range(3):
        dr = np.zeros(3)
        dr[i] = h
        plus = model.phi(PoseBatch(batch.r + dr, batch.A, batch.v, batch.omega), alpha)
        minus = model.phi(PoseBatch(batch.r - dr, batch.A, batch.v, batch.omega), alpha)
        np.testing.assert_allclose(ev.phi_r[:, :, i], (plus - minus) / (2 * h), atol=1e-7)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_phi_pi_is_derivative_by_world_virtual_rotation(name: str, seed: int) -> None:
    """A world-frame virtual rotation d_pi turns A into exp(skew(d_pi)) A."""
    rng = np.random.default_rng(seed)
    model = MODELS[name]
    batch, _ = random_batch(rng)
    alpha = random_alpha(name, rng)
    ev = model.evaluate(batch, alpha)
    h = 1e-6
    for i in range(3):
        dpi = np.zeros(3)
        dpi[i] = h
        plus = model.phi(PoseBatch(batch.r, matrices_from_rotvecs(dpi) @ batch.A, batch.v,
                                   batch.omega), alpha)
        minus = model.phi(PoseBatch(batch.r, matrices_from_rotvecs(-dpi) @ batch.A, batch.v,
                                    batch.omega), alpha)
        np.testing.assert_allclose(ev.phi_pi[:, :, i], (plus - minus) / (2 * h), atol=1e-7)


@pytest.mark.parametrize("name", NAMES)
def test_appendix_identity_phi_pi_from_phi_q(name: str) -> None:
    """Phi_pi = Phi_q (1/2) G^T A^T, with Phi_q the derivative by the quaternion of the
    appendix's A(q) formula (taken by finite differences in each component)."""
    rng = np.random.default_rng(5)
    model = MODELS[name]
    batch, q = random_batch(rng)
    alpha = random_alpha(name, rng)
    h = 1e-6
    phi_q = np.zeros((len(batch), model.n_rows, 4))
    for j in range(4):
        dq = np.zeros(4)
        dq[j] = h
        plus = model.phi(PoseBatch(batch.r, matrices_from_quats_xyzw(q + dq), batch.v,
                                   batch.omega), alpha)
        minus = model.phi(PoseBatch(batch.r, matrices_from_quats_xyzw(q - dq), batch.v,
                                    batch.omega), alpha)
        phi_q[:, :, j] = (plus - minus) / (2 * h)
    g = g_matrices_xyzw(q)
    expected = 0.5 * np.einsum("nkj,nij,nli->nkl", phi_q, g, batch.A)
    np.testing.assert_allclose(model.evaluate(batch, alpha).phi_pi, expected, atol=1e-7)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_parameter_jacobians_match_finite_differences(name: str, seed: int) -> None:
    rng = np.random.default_rng(seed + 10)
    model = MODELS[name]
    batch, _ = random_batch(rng)
    alpha = random_alpha(name, rng)
    ev = model.evaluate(batch, alpha)
    pres, pjac = model.parameter_equations(alpha)
    h = 1e-6
    for j in range(model.n_params):
        da = np.zeros(model.n_params)
        da[j] = h
        ep, em = model.evaluate(batch, alpha + da), model.evaluate(batch, alpha - da)
        np.testing.assert_allclose(ev.jac_phi[:, :, j], (ep.phi - em.phi) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(
            ev.jac_delta_phi[:, :, j], (ep.delta_phi - em.delta_phi) / (2 * h), atol=1e-7
        )
        if pres.size:
            fd = (model.parameter_equations(alpha + da)[0]
                  - model.parameter_equations(alpha - da)[0]) / (2 * h)
            np.testing.assert_allclose(pjac[:, j], fd, atol=1e-7)


@pytest.mark.parametrize("name", NAMES)
def test_delta_phi_is_time_derivative_along_a_motion(name: str) -> None:
    """delta_Phi = Phi_r v + Phi_pi omega is dPhi/dt along any smooth motion."""
    rng = np.random.default_rng(3)
    model = MODELS[name]
    alpha = random_alpha(name, rng)
    r0, v = rng.normal(size=3), rng.normal(scale=0.3, size=3)
    omega = rng.normal(size=3)
    a0 = matrices_from_quats_xyzw(quats_xyzw_from_rotvecs(rng.normal(size=3)))
    h = 1e-6

    def pose_at(t: float) -> PoseBatch:
        return PoseBatch(
            r=(r0 + v * t)[None, :],
            A=(matrices_from_rotvecs(omega * t) @ a0)[None, :, :],
            v=v[None, :],
            omega=omega[None, :],
        )

    fd = (model.phi(pose_at(h), alpha) - model.phi(pose_at(-h), alpha)) / (2 * h)
    np.testing.assert_allclose(model.delta_phi(pose_at(0.0), alpha), fd, atol=1e-7)


@pytest.mark.parametrize("name", NAMES)
def test_registry_entry_is_consistent(name: str) -> None:
    model = MODELS[name]
    assert model.name == name
    rng = np.random.default_rng(0)
    batch, _ = random_batch(rng)
    ev = model.evaluate(batch, random_alpha(name, rng))
    assert ev.phi.shape == (len(batch), model.n_rows)
    # Removed DOF = number of pose equations (the parameter equations remove none).
    assert model.dof == 6 - model.n_rows


@pytest.mark.parametrize("name", NAMES)
def test_frozen_parameter_record_round_trips_through_alpha(name: str) -> None:
    """Report parameters -> frozen record -> alpha -> record again, on a simulated motion."""
    import dataclasses

    from cgi_infer.core.fit import batch_from_samples
    from cgi_infer.core.sim import NoiseModel, SimulationOptions, simulate_segment

    model = MODELS[name]
    sim = simulate_segment(name, np.random.default_rng(21),
                           SimulationOptions(noise=NoiseModel.none(), duration_s=2.0))
    record = model.parameters_type.from_report(sim.params)
    assert dataclasses.is_dataclass(record) and record.to_report().keys() == sim.params.keys()
    if dataclasses.fields(record):
        with pytest.raises(dataclasses.FrozenInstanceError):
            record.__setattr__(dataclasses.fields(record)[0].name, 0.0)
    else:  # the null model: nothing to report, nothing to fit
        assert model.n_params == 0 and sim.params == {} and record.to_report() == {}
    truth = sim.truth
    alpha = model.alpha_from_parameters(record, (truth.position[0], truth.quat_xyzw[0]))
    batch = batch_from_samples(truth)
    assert np.abs(model.phi(batch, alpha)).max(initial=0.0) < 1e-9
    again = model.parameters(alpha, batch).to_report()
    for key, want in record.to_report().items():
        got = np.asarray(again[key])
        want_arr = np.asarray(want)
        if key.endswith(("_direction_world", "normal_world", "normal_body")):
            sign = np.sign(got @ want_arr)  # directions compare up to sign
            np.testing.assert_allclose(sign * got, want_arr, atol=1e-9)
        elif key == "plane_offset":
            n_got = np.asarray(again["plane_normal_world"])
            n_want = np.asarray(record.to_report()["plane_normal_world"])
            np.testing.assert_allclose(np.sign(n_got @ n_want) * got, want_arr, atol=1e-9)
        else:
            np.testing.assert_allclose(got, want_arr, atol=1e-9)


def test_registry_covers_the_contract_types_in_order() -> None:
    from cgi_infer.core.constraint_types import CONSTRAINT_TYPES

    assert tuple(MODELS) == CONSTRAINT_TYPES


# -- the models cgi adds: kinematic support ---------------------------------------------


def test_misfit_ratio_tells_noise_from_a_smooth_misfit() -> None:
    from cgi_infer.core.models.base import MISFIT_RATIO, misfit_ratio, misfit_reason

    rng = np.random.default_rng(0)
    noise = rng.normal(scale=2e-3, size=(600, 2))
    assert 0.8 < misfit_ratio(noise) < 1.2
    assert misfit_reason(noise, "rows") is None
    t = np.linspace(0.0, 6.0, 600)
    smooth = noise + 4e-3 * np.stack([np.sin(2.0 * t), np.cos(1.3 * t)], axis=1)
    assert misfit_ratio(smooth) > MISFIT_RATIO
    reason = misfit_reason(smooth, "rows")
    assert reason is not None and reason.startswith("rows are not noise")
    # gross outliers count in neither the spread nor the white noise
    spiked = noise.copy()
    spiked[rng.choice(600, 18, replace=False)] += 0.3
    assert misfit_ratio(spiked) < 1.3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_point_on_line_is_supported_by_its_own_motion_not_by_a_pen_tip(seed: int) -> None:
    """On a bead's noisy motion the fitted line's residuals are noise; on a pen tip's
    planar path the best line (some body point kept near a line) is a smooth misfit."""
    from cgi_infer.core.fit import batch_from_samples, fit_model
    from cgi_infer.core.sim import SimulationOptions, simulate_segment

    model = MODELS["point_on_line"]
    for constraint, supported in (("point_on_line", True), ("point_on_plane", False)):
        sim = simulate_segment(constraint, np.random.default_rng(seed), SimulationOptions())
        batch = batch_from_samples(sim.samples)
        fit = fit_model(model, batch, rng=np.random.default_rng(seed))
        reason = model.kinematic_support(batch, fit.alpha)
        assert (reason is None) == supported, (constraint, reason)
        assert model.identifiable(batch, fit.alpha) is None or not supported


@pytest.mark.parametrize("seed", [0, 1])
def test_a_line_through_a_ball_joint_is_not_determined(seed: int) -> None:
    """A body point that stays put lies on every line through it: the point-on-line fit
    to a ball joint's motion is marked not determined; a bead's is determined."""
    from cgi_infer.core.fit import batch_from_samples
    from cgi_infer.core.sim import SimulationOptions, simulate_segment

    model = MODELS["point_on_line"]
    for constraint, determined in (("fixed_point", False), ("point_on_line", True)):
        sim = simulate_segment(constraint, np.random.default_rng(seed), SimulationOptions())
        batch = batch_from_samples(sim.samples)
        s_bar = np.asarray(sim.params["point_body"], float)
        centre = (batch.r + batch.A @ s_bar).mean(axis=0)
        alpha = model.alpha_from_report({"line_direction_world": [0.0, 0.6, 0.8],
                                         "line_point_world": centre.tolist(),
                                         "point_body": s_bar.tolist()})
        if determined:
            alpha = model.alpha_from_report(sim.params)
        reason = model.identifiable(batch, alpha)
        assert (reason is None) == determined, reason
        if not determined:
            assert "every line through it fits" in str(reason)


# -- the screw: the turn along the motion, its anchoring, its support -------------------


def _screw_segment(seed: int, noise: bool = False):  # type: ignore[no-untyped-def]
    from cgi_infer.core.sim import NoiseModel, SimulationOptions, simulate_segment

    options = SimulationOptions() if noise else SimulationOptions(noise=NoiseModel.none())
    return simulate_segment("screw", np.random.default_rng(seed), options)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_screw_equations_hold_over_several_turns_on_any_time_ordered_subset(seed: int
                                                                           ) -> None:
    """Phi = 0 on the true helix however many turns it makes, and the same equations on
    every time-ordered subset (the turn is anchored to the thread, not to the first
    sample); a wrong pitch violates them."""
    from cgi_infer.core.fit import batch_from_samples
    from cgi_infer.core.models.screw import PITCH, turn_angles

    sim = _screw_segment(seed)
    model = MODELS["screw"]
    truth = sim.truth
    alpha = model.alpha_from_report(sim.params, (truth.position[0], truth.quat_xyzw[0]))
    batch = batch_from_samples(truth)
    assert np.abs(model.phi(batch, alpha)).max(initial=0.0) < 1e-9
    assert np.abs(model.delta_phi(batch, alpha)).max() < 1e-9
    theta = turn_angles(batch, alpha)
    assert np.ptp(theta) > np.pi  # more than half a turn: the angle is unwrapped
    rng = np.random.default_rng(seed)
    for start in (1, len(batch) // 3, len(batch) // 2):
        index = np.sort(rng.choice(np.arange(start, len(batch)), 80, replace=False))
        sub = batch.take(index)
        np.testing.assert_allclose(model.phi(sub, alpha), model.phi(batch, alpha)[index],
                                   atol=1e-9)
    wrong = alpha.copy()
    wrong[PITCH] *= 1.1
    assert np.abs(model.phi(batch, wrong)[:, 2]).max() > 1e-4


def test_screw_pitch_sign_is_the_handedness_and_survives_a_flipped_axis() -> None:
    """Right-handed (p > 0): turning positively about a advances along a; the report's
    axis flipped gives the same pitch and the same equations."""
    from cgi_infer.core.fit import batch_from_samples
    from cgi_infer.core.rotations import rotvecs_from_matrices

    model = MODELS["screw"]
    for seed in range(6):
        sim = _screw_segment(seed)
        truth = sim.truth
        batch = batch_from_samples(truth)
        a = np.asarray(sim.params["axis_direction_world"])
        advance = (truth.position[-1] - truth.position[0]) @ a
        rel = np.einsum("nij,kj->nik", batch.A, batch.A[0])
        turn = np.unwrap(rotvecs_from_matrices(rel) @ a)
        pitch = float(sim.params["pitch_m_per_rad"])  # type: ignore[arg-type]
        assert advance == pytest.approx(pitch * (turn[-1] - turn[0]), abs=1e-9)
        flipped = dict(sim.params, axis_direction_world=(-a).tolist())
        alpha = model.alpha_from_report(flipped, (truth.position[0], truth.quat_xyzw[0]))
        assert np.abs(model.phi(batch, alpha)).max(initial=0.0) < 1e-9
        assert model.report_parameters(alpha, batch)["pitch_m_per_rad"] == pytest.approx(pitch)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_screw_pitch_is_recovered_at_the_default_noise(seed: int) -> None:
    from cgi_infer.core.fit import batch_from_samples, fit_model

    sim = _screw_segment(seed + 40, noise=True)
    model = MODELS["screw"]
    batch = batch_from_samples(sim.samples)
    fit = fit_model(model, batch, rng=np.random.default_rng(seed))
    got = model.report_parameters(fit.alpha, batch)["pitch_m_per_rad"]
    want = float(sim.params["pitch_m_per_rad"])  # type: ignore[arg-type]
    assert got == pytest.approx(want, rel=0.02)
    assert model.kinematic_support(batch, fit.alpha) is None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_screw_fitted_to_a_hinge_is_a_hinge(seed: int) -> None:
    """On a hinge's motion the screw's pitch advances it by noise only: not supported, so
    the hinge (the same DOF, one parameter fewer) keeps the segment."""
    from cgi_infer.core.fit import batch_from_samples, fit_model
    from cgi_infer.core.sim import SimulationOptions, simulate_segment

    sim = simulate_segment("axial_rotation", np.random.default_rng(seed), SimulationOptions())
    model = MODELS["screw"]
    batch = batch_from_samples(sim.samples)
    fit = fit_model(model, batch, rng=np.random.default_rng(seed))
    reason = model.kinematic_support(batch, fit.alpha)
    assert reason is not None and reason.endswith("a hinge")


def test_point_on_line_batched_frames_are_the_models_frames() -> None:
    """The candidate search's batched R(d) is the model's exp(skew([wx, wy, 0])) of d."""
    from cgi_infer.core.models._terms import Frame
    from cgi_infer.core.models.point_on_line import _frames_of
    from cgi_infer.core.rotations import exp_coords_from_axis

    rng = np.random.default_rng(0)
    d = rng.normal(size=(50, 3))
    d[:, 2] = np.abs(d[:, 2])
    d = np.vstack([d, [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]])
    want = np.stack([Frame.from_w(exp_coords_from_axis(x)).R for x in d])
    np.testing.assert_allclose(_frames_of(d), want, atol=1e-12)
