"""Force and moment criteria (core/forces.py) against the simulator's wrench decomposition.

The simulator assembles the applied wrench from a carried part (a smooth element of the
constraint's reaction space), a friction part along +v / +omega and minus the weight; it
returns each part separately, so the criteria's decomposition can be checked term by
term. All checks use the TRUE parameters (``alpha_from_report``), so a failure is in the
criteria, not in the fit.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cgi_infer.core.errors import NonFiniteInputError
from cgi_infer.core.fit import batch_from_samples
from cgi_infer.core.forces import (
    GravityEstimate,
    WrenchCriteria,
    constraint_wrench_basis,
    estimate_gravity,
    gravity_wrench_matrix,
    wrench_criteria,
)
from cgi_infer.core.models import MODELS, PoseBatch
from cgi_infer.core.sim import (
    CONSTRAINT_TYPES,
    NoiseModel,
    SimulatedSegment,
    SimulationOptions,
    simulate_segment,
)
from cgi_infer.core.thresholds import PAPER_THRESHOLDS

SEEDS = [0, 1, 2]
REST_SPEED = 1e-3  # wrench_criteria's default

# Noise-free, and the applied wrench is exactly the carried one.
CARRIED_ONLY = SimulationOptions(noise=NoiseModel.none(), gravity=False, friction_force_n=0.0,
                                 friction_moment_nm=0.0, duration_s=4.0)
WITH_FRICTION = SimulationOptions(noise=NoiseModel.none(), gravity=False, duration_s=4.0)
WITH_GRAVITY = SimulationOptions(noise=NoiseModel.none(), friction_force_n=0.0,
                                 friction_moment_nm=0.0, duration_s=4.0)


def simulate(constraint: str, seed: int, options: SimulationOptions) -> SimulatedSegment:
    return simulate_segment(constraint, np.random.default_rng(seed), options)


def true_alpha(sim: SimulatedSegment) -> np.ndarray:
    ref = (sim.truth.position[0], sim.truth.quat_xyzw[0])
    return MODELS[sim.constraint].alpha_from_report(sim.params, reference_pose=ref)


def criteria(sim: SimulatedSegment, *, noisy: bool = False, **kwargs: object) -> WrenchCriteria:
    samples = sim.samples if noisy else sim.truth
    assert samples.force is not None and samples.moment is not None
    return wrench_criteria(MODELS[sim.constraint], batch_from_samples(samples), true_alpha(sim),
                           samples.force, samples.moment, **kwargs)  # type: ignore[arg-type]


def speeds(sim: SimulatedSegment) -> tuple[np.ndarray, np.ndarray]:
    return (np.linalg.norm(sim.truth.velocity, axis=1),
            np.linalg.norm(sim.truth.angular_velocity, axis=1))


# -- the constraint wrenches do no work -----------------------------------------------


@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
@pytest.mark.parametrize("seed", SEEDS)
def test_constraint_wrenches_do_no_work_on_the_true_motion(constraint: str, seed: int) -> None:
    """v . f + omega . n = 0 for f, n = J lambda with ANY multipliers (virtual work)."""
    sim = simulate(constraint, seed, CARRIED_ONLY)
    model = MODELS[constraint]
    batch = batch_from_samples(sim.truth)
    basis = constraint_wrench_basis(model.evaluate(batch, true_alpha(sim)))
    assert basis.shape == (len(batch), 6, model.n_rows)
    if model.n_rows == 0:  # the null model: no reaction at all, nothing carried
        assert np.all(sim.carried_force == 0.0) and np.all(sim.carried_moment == 0.0)
        return
    if model.dof == 0:  # rigid: no allowed motion, and the reaction spans every wrench
        assert np.all(sim.truth.velocity == 0.0) and np.all(sim.truth.angular_velocity == 0.0)
        assert np.all(np.linalg.matrix_rank(basis) == 6)
    lam = np.random.default_rng(seed).normal(scale=5.0, size=(len(batch), model.n_rows))
    wrench = np.einsum("nik,nk->ni", basis, lam)
    power = (np.einsum("ni,ni->n", sim.truth.velocity, wrench[:, :3])
             + np.einsum("ni,ni->n", sim.truth.angular_velocity, wrench[:, 3:]))
    scale = np.linalg.norm(wrench, axis=1) * (1.0 + np.linalg.norm(sim.truth.velocity, axis=1))
    assert np.max(np.abs(power) / scale) < 1e-10
    # The simulator's carried wrench (built without the models) does no work either, and
    # lies in the span of J: the two descriptions of the reaction space agree.
    carried = np.concatenate([sim.carried_force, sim.carried_moment], axis=1)
    carried_power = (np.einsum("ni,ni->n", sim.truth.velocity, sim.carried_force)
                     + np.einsum("ni,ni->n", sim.truth.angular_velocity, sim.carried_moment))
    assert np.max(np.abs(carried_power)) < 1e-10
    coef = np.linalg.lstsq(basis[0], carried[0], rcond=None)[0]
    np.testing.assert_allclose(basis[0] @ coef, carried[0], atol=1e-10)


def test_a_working_wrench_is_detected() -> None:
    """The no-work check can fail: the friction wrench does positive work."""
    sim = simulate("concentric_cylinder", 0, WITH_FRICTION)
    assert sim.friction_force is not None and sim.friction_moment is not None
    power = (np.einsum("ni,ni->n", sim.truth.velocity, sim.friction_force)
             + np.einsum("ni,ni->n", sim.truth.angular_velocity, sim.friction_moment))
    assert np.max(power) > 1e-3


# -- the true model explains the carried wrench --------------------------------------


@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
@pytest.mark.parametrize("seed", SEEDS)
def test_carried_wrench_is_fully_explained(constraint: str, seed: int) -> None:
    """Applied = carried: zero errors and f_react / n_react reproduce it (sign included:
    f_react is the part of the APPLIED force the constraint carries)."""
    sim = simulate(constraint, seed, CARRIED_ONLY)
    crit = criteria(sim, gravity=False)
    assert crit.gravity is None
    np.testing.assert_allclose(crit.f_react, sim.carried_force, atol=1e-10)
    np.testing.assert_allclose(crit.n_react, sim.carried_moment, atol=1e-10)
    np.testing.assert_allclose(crit.f_residual, 0.0, atol=1e-10)
    np.testing.assert_allclose(crit.n_residual, 0.0, atol=1e-10)
    assert np.max(crit.f_error) < 1e-10
    assert np.max(crit.n_error) < 1e-10
    assert crit.multipliers.shape == (len(sim.truth), MODELS[constraint].n_rows)


@pytest.mark.parametrize("constraint", [c for c in CONSTRAINT_TYPES if c != "free"])
def test_wrong_model_leaves_an_error(constraint: str) -> None:
    """The check above can fail: a 1-DOF-more-constrained model cannot carry the wrench
    of a looser constraint (here: the prismatic model on any other type's wrench, or the
    point-on-plane model on a prismatic one)."""
    sim = simulate(constraint, 0, CARRIED_ONLY)
    other = "point_on_plane" if constraint == "prismatic" else "prismatic"
    batch = batch_from_samples(sim.truth)
    # Give the other model parameters it fits kinematically as well as it can.
    from cgi_infer.core.fit import fit_model

    fit = fit_model(MODELS[other], batch)
    assert sim.truth.force is not None and sim.truth.moment is not None
    crit = wrench_criteria(MODELS[other], batch, fit.alpha, sim.truth.force, sim.truth.moment,
                           gravity=False)
    assert np.median(np.hypot(crit.f_error, crit.n_error / 0.1)) > 1e-2


# The simulator's friction is a force along the body-origin velocity v and a moment along
# omega. The criteria remove the reaction first (weighted least squares on J), then the
# residual's components along v_hat and omega_hat. Where (v_hat, 0) or (0, omega_hat) is
# not Euclidean-orthogonal to the columns of J (only the twist-wrench pairing is zero),
# the reaction fit absorbs part of the friction and leaves the rest off the motion
# directions, so the true model keeps a friction error. Measured on these seeds (noise
# free, gravity off, the default 0.3 N / 0.01 N m friction, samples with |v| > 2e-3 m/s):
#   fixed_point          n_error up to 0.012 N m (threshold 0.2: harmless);
#   point_on_plane       f_error up to 0.092 N (threshold 0.05): 1-15 % of samples fail;
#   concentric_cylinder  f_error up to 0.096 N (threshold 0.02): ~70 % of the TRUE model's
#                        samples fail its thresholds.
# Planar, prismatic and axial_rotation remove the friction exactly (for the hinge the
# absorbed friction force leaves a moment along the axis, removed as friction moment).
# Fitting friction jointly with the multipliers (columns (v_hat, 0), (0, omega_hat)
# appended to J) would remove it exactly.
# The screw too (like the hinge); point_on_line leaks like point_on_plane.
EXACT_SEQUENTIAL = ("planar", "prismatic", "axial_rotation", "screw")
# No friction to remove: the free object touches nothing, the rigid one does not move.
NO_FRICTION = ("free", "rigid")


@pytest.mark.parametrize("constraint", NO_FRICTION)
def test_free_and_rigid_segments_have_no_friction(constraint: str) -> None:
    sim = simulate(constraint, 0, WITH_FRICTION)
    assert sim.friction_force is not None and sim.friction_moment is not None
    assert np.all(sim.friction_force == 0.0) and np.all(sim.friction_moment == 0.0)
    if constraint == "free":  # it moves (friction would act if it touched something)
        assert np.max(np.linalg.norm(sim.truth.velocity, axis=1)) > 0.05


def _worst_friction_errors(constraint: str, friction: str) -> tuple[float, float]:
    worst_f = worst_n = 0.0
    for seed in SEEDS:
        sim = simulate(constraint, seed, WITH_FRICTION)
        crit = criteria(sim, gravity=False, friction=friction)
        speed, spin = speeds(sim)
        moving, turning = speed > 2 * REST_SPEED, spin > 2 * REST_SPEED
        assert moving.sum() > 0.5 * len(speed)
        worst_f = max(worst_f, float(np.max(crit.f_error[moving])))
        if turning.any():
            worst_n = max(worst_n, float(np.max(crit.n_error[turning & moving])))
    return worst_f, worst_n


@pytest.mark.parametrize("constraint", EXACT_SEQUENTIAL)
def test_friction_is_removed_on_moving_samples(constraint: str) -> None:
    worst_f, worst_n = _worst_friction_errors(constraint, "sequential")
    assert worst_f < 1e-6, f"f_error up to {worst_f:.3g} N"
    assert worst_n < 1e-8, f"n_error up to {worst_n:.3g} N m"


@pytest.mark.parametrize("constraint", [c for c in CONSTRAINT_TYPES
                                        if c not in EXACT_SEQUENTIAL + NO_FRICTION])
def test_sequential_friction_removal_leaks_where_the_paper_says_remove_after(
    constraint: str,
) -> None:
    """The paper's order (reaction first, then friction along v_hat / omega_hat) leaves part
    of the friction as error for these types (see the comment above); fitting the friction
    magnitudes jointly with the multipliers (``friction="joint"``) removes it exactly."""
    seq_f, seq_n = _worst_friction_errors(constraint, "sequential")
    assert max(seq_f, 10 * seq_n) > 1e-3  # the documented leak is there
    joint_f, joint_n = _worst_friction_errors(constraint, "joint")
    # Not to rounding: where the body barely turns (|omega| under rest_speed) the
    # simulator's ramped friction moment (~2e-4 N m) has no direction to be fitted along.
    assert joint_f < 1e-3 < seq_f or joint_f < 1e-6, f"joint: f_error up to {joint_f:.3g} N"
    assert joint_n < 1e-4, f"joint: n_error up to {joint_n:.3g} N m"


@pytest.mark.parametrize("constraint", ["planar", "prismatic"])
def test_friction_part_matches_the_simulated_friction(constraint: str) -> None:
    """Where the reaction space is orthogonal to the friction directions, the criteria's
    friction part is the simulator's friction, and the reaction the carried wrench."""
    sim = simulate(constraint, 1, WITH_FRICTION)
    crit = criteria(sim, gravity=False)
    assert sim.friction_force is not None and sim.friction_moment is not None
    speed, spin = speeds(sim)
    moving = speed > REST_SPEED
    np.testing.assert_allclose(crit.f_friction[moving], sim.friction_force[moving], atol=1e-10)
    turning = spin > REST_SPEED
    np.testing.assert_allclose(crit.n_friction[turning], sim.friction_moment[turning],
                               atol=1e-12)
    np.testing.assert_allclose(crit.f_react, sim.carried_force, atol=1e-10)
    np.testing.assert_allclose(crit.n_react, sim.carried_moment, atol=1e-10)


def test_samples_at_rest_give_finite_errors_and_no_friction() -> None:
    sim = simulate("axial_rotation", 2, WITH_FRICTION)
    speed, spin = speeds(sim)
    assert speed[0] == 0.0 and spin[0] == 0.0  # the simulator starts at rest
    crit = criteria(sim, gravity=True)
    for arr in (crit.multipliers, crit.f_react, crit.n_react, crit.f_error, crit.n_error,
                crit.f_friction, crit.n_friction):
        assert np.all(np.isfinite(arr))
    rest = speed <= REST_SPEED
    assert rest.any()
    np.testing.assert_array_equal(crit.f_friction[rest], 0.0)
    np.testing.assert_array_equal(crit.n_friction[spin <= REST_SPEED], 0.0)


def test_a_segment_entirely_at_rest_is_finite() -> None:
    """No motion at all: no friction direction, gravity partly unobservable - still finite."""
    sim = simulate("point_on_plane", 0, WITH_GRAVITY)
    t = sim.truth
    n = len(t)
    batch = PoseBatch(r=np.broadcast_to(t.position[0], (n, 3)).copy(),
                      A=np.broadcast_to(t.rotation[0], (n, 3, 3)).copy(),
                      v=np.zeros((n, 3)), omega=np.zeros((n, 3)))
    assert t.force is not None and t.moment is not None
    force = np.broadcast_to(t.force[0], (n, 3)).copy()
    moment = np.broadcast_to(t.moment[0], (n, 3)).copy()
    crit = wrench_criteria(MODELS["point_on_plane"], batch, true_alpha(sim), force, moment)
    assert crit.gravity is not None
    assert np.isfinite(crit.gravity.mass_kg) and np.all(np.isfinite(crit.gravity.com_body))
    assert np.all(np.isfinite(crit.f_error)) and np.all(np.isfinite(crit.n_error))


def test_non_finite_wrench_raises() -> None:
    sim = simulate("planar", 0, CARRIED_ONLY)
    assert sim.truth.force is not None and sim.truth.moment is not None
    force = sim.truth.force.copy()
    force[3, 1] = np.nan
    with pytest.raises(NonFiniteInputError, match="force"):
        wrench_criteria(MODELS["planar"], batch_from_samples(sim.truth), true_alpha(sim), force,
                        sim.truth.moment)


# -- gravity (departure a) --------------------------------------------------------------

# point_on_plane: the constraint carries only a force along the normal through the contact
# point (one multiplier). With the pen tilting about all three axes the weight's force
# (in-plane part) and its moment about the body origin, (A c) x m g, change with the
# orientation in ways one normal force cannot absorb, so all four of theta = (m, m c)
# show in the residual. Seeds 0, 3, 5 have a plane far from horizontal
# (|n_z| = 0.35, 0.39, 0.06), so even the in-plane force part of the weight is large.
GENERIC_PLANE_SEEDS = [0, 3, 5]


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_gravity_estimate_is_exact_without_friction(seed: int) -> None:
    sim = simulate("point_on_plane", seed, WITH_GRAVITY)
    crit = criteria(sim, gravity=True)
    assert crit.gravity is not None
    np.testing.assert_allclose(crit.gravity.mass_kg, sim.mass_kg, rtol=1e-8)
    np.testing.assert_allclose(crit.gravity.com_body, sim.com_body, atol=1e-8)
    np.testing.assert_allclose(crit.gravity.theta,
                               np.concatenate([[sim.mass_kg], sim.mass_kg * sim.com_body]),
                               atol=1e-9)
    assert np.max(crit.f_error) < 1e-9 and np.max(crit.n_error) < 1e-10
    # With the weight removed the reaction is the carried wrench.
    np.testing.assert_allclose(crit.f_react, sim.carried_force, atol=1e-9)
    np.testing.assert_allclose(crit.n_react, sim.carried_moment, atol=1e-9)


@pytest.mark.parametrize("seed", GENERIC_PLANE_SEEDS)
def test_gravity_estimate_with_default_noise_and_friction(seed: int) -> None:
    sim = simulate("point_on_plane", seed, SimulationOptions())
    crit = criteria(sim, noisy=True, gravity=True)
    assert crit.gravity is not None
    assert abs(crit.gravity.mass_kg - sim.mass_kg) < 0.03 * sim.mass_kg
    assert np.linalg.norm(crit.gravity.com_body - sim.com_body) < 3e-3


@pytest.mark.parametrize("seed", GENERIC_PLANE_SEEDS)
def test_without_gravity_estimation_the_weight_is_error(seed: int) -> None:
    """The departure matters: the same data with gravity=False fail the paper's force
    threshold on most samples, with it they pass."""
    sim = simulate("point_on_plane", seed, SimulationOptions())
    threshold = PAPER_THRESHOLDS["point_on_plane"].force
    with_g = criteria(sim, noisy=True, gravity=True)
    without = criteria(sim, noisy=True, gravity=False)
    assert without.gravity is None
    weight = sim.mass_kg * 9.81
    assert np.median(without.f_error) > 0.1 * weight
    assert np.mean(without.f_error > threshold) > 0.5
    assert np.median(with_g.f_error) < 0.2 * np.median(without.f_error)


def test_planar_gravity_mass_and_observable_com() -> None:
    """Planar: the body turns about the normal only, so the COM component along the body
    normal is unobservable (its weight moment lies in the plane, which the constraint
    carries); the minimum-norm estimate leaves it at 0 and gets the rest."""
    sim = simulate("planar", 0, WITH_GRAVITY)  # |n_z| = 0.35: generic plane
    crit = criteria(sim, gravity=True)
    assert crit.gravity is not None
    np.testing.assert_allclose(crit.gravity.mass_kg, sim.mass_kg, rtol=1e-8)
    t_bar = np.asarray(sim.params["normal_body"])
    err = crit.gravity.com_body - sim.com_body
    assert np.linalg.norm(err - (err @ t_bar) * t_bar) < 1e-8
    assert abs(crit.gravity.com_body @ t_bar) < 1e-8
    assert np.max(crit.f_error) < 1e-9 and np.max(crit.n_error) < 1e-10


def test_gravity_prior_is_used_as_given() -> None:
    sim = simulate("point_on_plane", 0, WITH_GRAVITY)
    prior = GravityEstimate(mass_kg=sim.mass_kg, com_body=sim.com_body)
    crit = criteria(sim, gravity=True, gravity_prior=prior)
    assert crit.gravity is prior
    assert np.max(crit.f_error) < 1e-9
    wrong = GravityEstimate(mass_kg=2.0 * sim.mass_kg, com_body=sim.com_body)
    assert np.median(criteria(sim, gravity=True, gravity_prior=wrong).f_error) > 1e-2


def test_gravity_vector_is_respected() -> None:
    """Simulated and assumed gravity along another axis: still exact."""
    g = (0.0, 9.81 * np.sin(0.3), -9.81 * np.cos(0.3))
    opts = SimulationOptions(noise=NoiseModel.none(), friction_force_n=0.0,
                             friction_moment_nm=0.0, duration_s=4.0, gravity_vector=g)
    sim = simulate("point_on_plane", 3, opts)
    crit = criteria(sim, gravity=True, gravity_vector=g)
    assert crit.gravity is not None
    np.testing.assert_allclose(crit.gravity.mass_kg, sim.mass_kg, rtol=1e-8)
    wrong_g = criteria(sim, gravity=True)  # default (0, 0, -9.81)
    assert np.max(wrong_g.f_error) > 1e-3


# -- moment weighting (departure b) --------------------------------------------------


@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
def test_moment_length_changes_nothing_for_a_representable_wrench(constraint: str) -> None:
    sim = simulate(constraint, 1, CARRIED_ONLY)
    results = [criteria(sim, gravity=False, moment_length=length)
               for length in (None, 0.1, 0.01, 1.0)]
    for other in results[1:]:
        np.testing.assert_allclose(other.f_react, results[0].f_react, atol=1e-10)
        np.testing.assert_allclose(other.n_react, results[0].n_react, atol=1e-10)
        np.testing.assert_allclose(other.multipliers, results[0].multipliers, atol=1e-8)
        assert np.max(other.f_error) < 1e-10 and np.max(other.n_error) < 1e-10


def test_moment_length_changes_nothing_with_exact_gravity() -> None:
    sim = simulate("point_on_plane", 5, WITH_GRAVITY)
    masses = []
    for length in (None, 0.1, 0.02):
        crit = criteria(sim, gravity=True, moment_length=length)
        assert crit.gravity is not None
        masses.append(crit.gravity.mass_kg)
    np.testing.assert_allclose(masses, sim.mass_kg, rtol=1e-8)


def test_moment_length_matters_for_an_unrepresentable_wrench() -> None:
    """The check above can fail: add a wrench outside the reaction space and the
    weighting moves the multipliers (the weighted least-squares solution depends on L)."""
    sim = simulate("fixed_point", 1, CARRIED_ONLY)
    assert sim.truth.force is not None and sim.truth.moment is not None
    n = len(sim.truth)
    extra = np.random.default_rng(3).normal(scale=0.2, size=(n, 3))
    batch = batch_from_samples(sim.truth)
    alpha = true_alpha(sim)
    a = wrench_criteria(MODELS["fixed_point"], batch, alpha, sim.truth.force,
                        sim.truth.moment + extra, gravity=False, moment_length=None)
    b = wrench_criteria(MODELS["fixed_point"], batch, alpha, sim.truth.force,
                        sim.truth.moment + extra, gravity=False, moment_length=0.01)
    assert np.max(np.abs(a.multipliers - b.multipliers)) > 1e-2
    # A short length trusts moments: the reaction reproduces the applied moment better.
    assert np.median(b.n_error) < np.median(a.n_error)


# -- observability of the weight (issue 10) ----------------------------------------------


@pytest.mark.parametrize("constraint", ["axial_rotation", "fixed_point"])
def test_a_joint_that_carries_all_force_does_not_report_a_mass(constraint: str) -> None:
    """A hinge or a ball joint carries every force: the weight's force is the reaction
    whatever the mass, so the mass is null with the reason, never a number."""
    sim = simulate(constraint, 1, WITH_GRAVITY)
    crit = criteria(sim, gravity=True)
    assert crit.gravity is not None
    assert crit.gravity.mass_unobservable is not None
    report = crit.gravity.to_report()
    assert report["mass_kg"] is None and report["com_body"] is None
    assert "carries the weight" in report["not_observable"]["mass_kg"]


@pytest.mark.parametrize("seed", GENERIC_PLANE_SEEDS)
def test_an_observable_mass_comes_with_its_standard_error(seed: int) -> None:
    """Pen on a tilted plane with noise: mass and centre of mass reported, each within
    four standard errors of the truth, and the errors are small but not zero."""
    sim = simulate("point_on_plane", seed, replace(WITH_GRAVITY, noise=NoiseModel()))
    crit = criteria(sim, noisy=True, gravity=True)
    g = crit.gravity
    assert g is not None and g.mass_unobservable is None and g.com_unobservable is None
    assert g.mass_se_kg is not None and g.com_se_m is not None
    assert 0.0 < g.mass_se_kg < 0.05 * sim.mass_kg
    assert abs(g.mass_kg - sim.mass_kg) < 4.0 * g.mass_se_kg + 1e-6
    assert np.all(np.abs(g.com_body - sim.com_body) < 4.0 * g.com_se_m + 1e-5)
    report = g.to_report()
    assert report["mass_kg"] == g.mass_kg and report["not_observable"] == {}


def test_a_negative_mass_is_bounded_at_zero() -> None:
    """No constraint (identity error maps) and a wrench that a weight of -0.2 kg would
    explain: the estimate is bounded at m = 0 (no weight modelled) and says why."""
    sim = simulate("planar", 2, WITH_GRAVITY)
    batch = batch_from_samples(sim.truth)
    g = np.array([0.0, 0.0, -9.81])
    gmat = gravity_wrench_matrix(batch, g)
    theta = np.array([-0.2, -0.2 * 0.01, 0.0, 0.0])
    wrench = gmat @ theta
    maps = np.broadcast_to(np.eye(6), (len(batch), 6, 6)).copy()
    est = estimate_gravity(maps, wrench, gmat)
    assert est.mass_kg == 0.0 and np.all(est.com_body == 0.0)
    assert est.mass_unobservable is not None and "negative" in est.mass_unobservable
    positive = estimate_gravity(maps, -wrench, gmat)  # the same wrench, +0.2 kg
    assert positive.mass_kg == pytest.approx(0.2) and positive.mass_unobservable is None


def test_a_centre_of_mass_of_no_mass_is_not_reported() -> None:
    sim = simulate("planar", 2, WITH_GRAVITY)
    batch = batch_from_samples(sim.truth)
    gmat = gravity_wrench_matrix(batch, np.array([0.0, 0.0, -9.81]))
    rng = np.random.default_rng(0)
    wrench = rng.normal(scale=0.05, size=(len(batch), 6))  # noise, no weight
    maps = np.broadcast_to(np.eye(6), (len(batch), 6, 6)).copy()
    est = estimate_gravity(maps, wrench, gmat)
    report = est.to_report()  # the mass is ~0 +- se: negative (bounded) or insignificant
    assert report["com_body"] is None and report["not_observable"], report
