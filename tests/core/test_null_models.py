"""The null model ``free`` and the ``rigid`` model in the selection (core/infer.py).

Seeded free and rigid segments are covered by the classification matrix
(``tests/core/test_classification.py``, 20 trials each); here: the rules that make them
reachable and harmless. A still object in the air is static (not rigid), a pressed one
rigid; a constrained segment whose reaction is significant is never free; a gentle
swing is never rigid; kinematics only, a free carry is free and the true model keeps
its segments; the paper preset has neither.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cgi_infer.core.constraint_types import PAPER_CONSTRAINT_TYPES
from cgi_infer.core.fit import batch_from_samples, fit_model
from cgi_infer.core.infer import (
    NULL_TEST_MARGIN_NATS,
    RIGID_REACTION_SHARE,
    STATIC,
    infer_segment,
    motion_extent,
)
from cgi_infer.core.models import MODELS
from cgi_infer.core.options import PAPER_OPTIONS, InferenceOptions
from cgi_infer.core.rotations import matrices_from_rotvecs, rotvecs_from_matrices
from cgi_infer.core.sim import SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import DEFAULT_THRESHOLDS, PAPER_THRESHOLDS, Thresholds

SIM = SimulationOptions(duration_s=3.0)


def simulate(kind: str, seed: int, options: SimulationOptions = SIM):  # type: ignore[no-untyped-def]
    return simulate_segment(kind, np.random.default_rng(seed), options)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_still_object_in_the_air_is_static_a_pressed_one_rigid(seed: int) -> None:
    # The same still pose; only the wrench differs: its weight alone, or pushes too.
    held = simulate("rigid", seed, dataclasses.replace(SIM, reaction_force_n=0.0,
                                                       reaction_moment_nm=0.0))
    pressed = simulate("rigid", seed)
    still = infer_segment(held.samples)
    assert still.constraint == STATIC and still.candidates == ()
    assert still.extra["free_eligible_share"] >= RIGID_REACTION_SHARE
    assert still.extra["free_eligible_share"] > 0.95  # the weight explains every sample
    got = infer_segment(pressed.samples)
    assert got.constraint == "rigid"
    assert got.extra["free_eligible_share"] < 0.05
    assert {c.constraint for c in got.candidates} == {"free", "rigid"}
    assert got.extra["confidence"]["probability"] > 0.9
    report = got.to_report()
    assert report["dof"] == 0 and set(report["parameters"]) == {"position_world",
                                                                "rotation_vector_world"}
    # the held pose within the noise (0.1 mm, 0.5 mrad per axis over 360 samples)
    p = report["parameters"]
    assert np.linalg.norm(np.subtract(p["position_world"],
                                      pressed.params["position_world"])) < 5e-5
    rel = (matrices_from_rotvecs(np.asarray(p["rotation_vector_world"]))
           @ matrices_from_rotvecs(np.asarray(pressed.params["rotation_vector_world"])).T)
    assert np.linalg.norm(rotvecs_from_matrices(rel)) < 2e-4
    assert set(got.extra["parameters_se"]) == {"position_world_m", "rotation_vector_world_deg"}


def test_without_wrenches_a_still_object_is_static_whatever_pushes_it() -> None:
    """The poses cannot tell a pressed object from one held still: static."""
    pressed = simulate("rigid", 0)
    poses = dataclasses.replace(pressed.samples, force=None, moment=None)
    assert infer_segment(poses).constraint == STATIC


def test_the_rigid_rule_needs_both_models() -> None:
    pressed = simulate("rigid", 0)
    for models in (("rigid",), ("free",), PAPER_CONSTRAINT_TYPES):
        got = infer_segment(pressed.samples, options=InferenceOptions(models=models))
        assert got.constraint == STATIC


@pytest.mark.parametrize("kind", (*PAPER_CONSTRAINT_TYPES, "point_on_line", "screw"))
def test_a_constrained_segment_with_its_reaction_is_never_free(kind: str) -> None:
    for seed in range(3):
        sim = simulate(kind, 500 + seed)
        got = infer_segment(sim.samples, PAPER_THRESHOLDS)
        free = next(c for c in got.candidates if c.constraint == "free")
        # the free model fails where the reaction acts: nearly every sample
        assert free.eligible.mean() < 0.05, (kind, seed, free.eligible.mean())
        assert got.constraint != "free"


def test_the_free_model_passes_a_carry_and_fails_where_a_contact_pushes() -> None:
    """Its criterion can fail: the same carry with a 0.2 N push on half of it."""
    sim = simulate("free", 3)
    got = infer_segment(sim.samples)
    assert got.constraint == "free"
    free = next(c for c in got.candidates if c.constraint == "free")
    assert free.eligible.all()
    assert got.to_report()["parameters"] == {} and got.to_report()["dof"] == 6
    assert got.extra["parameters_se"] == {}
    assert sim.samples.force is not None
    pushed = sim.samples.force.copy()
    half = len(pushed) // 2
    pushed[half:] += np.array([0.2, 0.0, 0.0])
    other = infer_segment(dataclasses.replace(sim.samples, force=pushed))
    free = next(c for c in other.candidates if c.constraint == "free")
    assert free.eligible[half + 10:].mean() < 0.05


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_gentle_swing_is_never_rigid(seed: int) -> None:
    """The first half second of a hinge swing moves a few mm (below min_motion_m): not
    rigid although the hinge's pushes fail the free model, because its residuals are not
    noise; with the hinge's Table 3-sized 10 mm as rigid's position threshold neither."""
    sim = simulate("axial_rotation", 40 + seed, SimulationOptions(duration_s=6.0))
    n = next(k for k in range(30, len(sim.samples))
             if motion_extent(sim.samples.select(np.arange(k))) > 0.003)
    part = sim.samples.select(np.arange(n))
    assert 0.002 < motion_extent(part) < 0.005
    loose = {**DEFAULT_THRESHOLDS, "rigid": Thresholds(position=0.01, force=0.05, moment=0.01)}
    for thresholds in (DEFAULT_THRESHOLDS, loose):
        got = infer_segment(part, thresholds)
        assert got.constraint == STATIC, got.constraint
    # and the reason is the support rule: rigid's offsets are a smooth misfit
    fit = fit_model(MODELS["rigid"], batch_from_samples(part))
    assert MODELS["rigid"].kinematic_support(batch_from_samples(part), fit.alpha) is not None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kinematics_only_a_free_carry_is_free_and_a_hinge_a_hinge(seed: int) -> None:
    for kind in ("free", "axial_rotation", "point_on_plane"):
        sim = simulate(kind, 900 + seed)
        poses = dataclasses.replace(sim.samples, force=None, moment=None)
        got = infer_segment(poses)
        assert got.constraint == kind
        sel = got.extra["kinematic_selection"]
        lengths = sel["description_length"]
        lead = {k: (lengths["free"] - v) / len(poses) for k, v in lengths.items()
                if v is not None and k != "free"}
        if kind == "free":  # the lengths alone chose a misfit, by a small lead: the null
            # test corrects it
            assert 0.0 < max(lead.values()) < NULL_TEST_MARGIN_NATS
            assert sel["null_model_test"]["winner"] == "free"
        else:  # a model at the noise leads by more: no test
            assert lead[kind] > NULL_TEST_MARGIN_NATS
            assert "null_model_test" not in sel


def test_the_paper_preset_keeps_the_six() -> None:
    assert PAPER_OPTIONS.models == PAPER_CONSTRAINT_TYPES
    sim = simulate("free", 0)
    got = infer_segment(sim.samples, PAPER_THRESHOLDS, PAPER_OPTIONS)
    assert {c.constraint for c in got.candidates} == set(PAPER_CONSTRAINT_TYPES)


def test_free_and_rigid_fits_are_closed_forms() -> None:
    sim = simulate("rigid", 7)
    batch = batch_from_samples(sim.samples)
    for name in ("free", "rigid"):
        fit = fit_model(MODELS[name], batch)
        assert fit.success and fit.nfev == 0
    # the robust closed form ignores gross outliers: 5 % of the poses 5 cm off
    noisy = sim.samples.position.copy()
    noisy[::20] += 0.05
    bad = batch_from_samples(dataclasses.replace(sim.samples, position=noisy))
    robust = fit_model(MODELS["rigid"], bad).alpha
    plain = fit_model(MODELS["rigid"], bad, loss="linear").alpha
    truth = np.asarray(sim.params["position_world"])
    assert np.linalg.norm(robust[:3] - truth) < 5e-5 < np.linalg.norm(plain[:3] - truth)
