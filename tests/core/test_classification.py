"""Classification of simulated segments by ``infer_segment`` (default options, the
simulator's default noise), at the paper's Table 3 thresholds and at
``NOISE_JUSTIFIED_THRESHOLDS`` (Table 3 with the two fixed-point thresholds re-derived
for 0.1 mm mocap; see core/thresholds.py).

At the justified thresholds every one of the six types must win every seeded trial; at
Table 3 the known misses are listed (strict xfail). The paper's ambiguous pairs get
dedicated cases that also check the ambiguity is real (the looser model explains the
positions too, so only the force/moment criteria or the DOF tie-break decide).
Segments are 5 s at 120 Hz (600 samples) to keep the file near a minute on 2 cores.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cgi_infer.core.infer import NESTED_VOTE_SHARE, SegmentResult, infer_segment
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.sim import CONSTRAINT_TYPES, SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import NOISE_JUSTIFIED_THRESHOLDS, PAPER_THRESHOLDS, Thresholds

TRIALS = 20
SIM = SimulationOptions(duration_s=5.0)


def trial_seed(constraint: str, trial: int) -> int:
    """Seeds fixed in advance: 1000 per type, one per trial."""
    return 1000 * CONSTRAINT_TYPES.index(constraint) + trial


def run(constraint: str, seed: int, sim_options: SimulationOptions = SIM,
        options: InferenceOptions | None = None,
        thresholds: dict[str, Thresholds] = PAPER_THRESHOLDS) -> SegmentResult:
    sim = simulate_segment(constraint, np.random.default_rng(seed), sim_options)
    return infer_segment(sim.samples, thresholds, options or InferenceOptions())


def position_votes(result: SegmentResult) -> dict[str, int]:
    return {c.constraint: int(c.position_ok.sum()) for c in result.candidates}


# (constraint, trial) pairs where the true type lost on the first run of this matrix, kept
# strict so a fix shows up. Ball joint with a short pivot lever (|s_bar| = 24 mm): the
# fixed point's own 0.1 mm position threshold is at the mocap noise (median kinematic
# error 0.155 mm), so only ~120 of 600 samples pass it; the hinge model carries every
# pivot force too, and its 10 mm criterion (plus the orientation term) passes 429, of
# which 397 are eligible (first run, before the velocity weight: 286 / 280). Without the
# orientation term the hinge passes all 600.
BALL_JOINT_AS_HINGE = ("fixed_point lost to axial_rotation: fixed point's 0.1 mm position "
                       "threshold at the noise level (votes fixed_point 121, axial 397)")
KNOWN_MISSES: dict[tuple[str, int], str] = {("fixed_point", 0): BALL_JOINT_AS_HINGE}


def _cases() -> list[object]:
    out: list[object] = []
    for c in CONSTRAINT_TYPES:
        for t in range(TRIALS):
            if (c, t) in KNOWN_MISSES:
                out.append(pytest.param(c, t, marks=pytest.mark.xfail(
                    strict=True, reason=KNOWN_MISSES[(c, t)])))
            else:
                out.append((c, t))
    return out


@pytest.mark.parametrize(
    ("constraint", "trial"), [(c, t) for c in CONSTRAINT_TYPES for t in range(TRIALS)]
)
def test_true_type_wins_at_noise_justified_thresholds(constraint: str, trial: int) -> None:
    result = run(constraint, trial_seed(constraint, trial),
                 thresholds=NOISE_JUSTIFIED_THRESHOLDS)
    assert result.constraint == constraint, f"votes {result.votes}"


@pytest.mark.parametrize("seed", [7201, 7202, 7203])
def test_ball_joint_at_noise_justified_thresholds(seed: int) -> None:
    result = run("fixed_point", seed, thresholds=NOISE_JUSTIFIED_THRESHOLDS)
    assert result.constraint == "fixed_point", f"votes {result.votes}"


@pytest.mark.parametrize(("constraint", "trial"), _cases())
def test_true_type_wins(constraint: str, trial: int) -> None:
    result = run(constraint, trial_seed(constraint, trial))
    assert result.mode == "force"
    assert result.constraint == constraint, f"votes {result.votes}"
    assert result.winner is not None and result.winner.constraint == constraint
    report = result.to_report()
    assert report["constraint"] == constraint
    # the most votes among the models that can win; a model that nests the vote winner
    # (the screw, the hinge) wins with nearly as many (core.infer.NESTED_VOTE_SHARE)
    votes = report["votes"]
    best = max(votes[c.constraint] for c in result.candidates if c.votes().converged)
    if result.winner.model.nests is None:
        assert votes[constraint] == best
    else:
        assert votes[constraint] >= NESTED_VOTE_SHARE * best


# -- the paper's ambiguous pairs --------------------------------------------------------


@pytest.mark.parametrize("seed", [7001, 7002, 7003])
def test_hinge_versus_planar(seed: int) -> None:
    """A hinge motion is also a planar motion (the body turns about the axis, its origin
    moves in the plane normal to it): both explain the positions; the hinge carries the
    in-plane forces the planar contact cannot, and wins."""
    result = run("axial_rotation", seed)
    pos = position_votes(result)
    n = result.n_samples
    assert pos["planar"] > 0.9 * n  # genuinely ambiguous kinematically
    assert result.constraint == "axial_rotation", f"votes {result.votes}"
    assert result.votes["axial_rotation"] > result.votes["planar"]


@pytest.mark.parametrize("seed", [7101, 7102, 7103])
def test_planar_is_not_mistaken_for_a_hinge(seed: int) -> None:
    result = run("planar", seed)
    assert result.constraint == "planar", f"votes {result.votes}"
    assert position_votes(result)["axial_rotation"] < 0.5 * result.n_samples


@pytest.mark.parametrize("seed", [
    7201,
    pytest.param(7202, marks=pytest.mark.xfail(
        strict=True, reason="fixed_point lost to axial_rotation (votes 120 vs 187), "
        "see KNOWN_MISSES")),
    7203,
])
def test_fixed_point_versus_point_on_plane(seed: int) -> None:
    """A ball-joint motion keeps the pivot on every plane through it: the point-on-plane
    model explains the positions (here far better than the fixed point's own 0.1 mm
    threshold allows), but it cannot carry the tangential pivot forces."""
    result = run("fixed_point", seed)
    pos = position_votes(result)
    assert pos["point_on_plane"] > 0.9 * result.n_samples
    assert pos["point_on_plane"] > pos["fixed_point"]
    assert result.constraint == "fixed_point", f"votes {result.votes}"


@pytest.mark.parametrize("seed", [7301, 7302, 7303])
def test_point_on_plane_is_not_mistaken_for_a_fixed_point(seed: int) -> None:
    result = run("point_on_plane", seed)
    assert result.constraint == "point_on_plane", f"votes {result.votes}"


# In the simulator the prismatic carried force is reaction_force_n times bounded signals
# along two directions perpendicular to the axis, and the carried moment
# reaction_moment_nm times bounded signals about all three axes. With both small, the
# sideways force and the moment are within planar's thresholds (1 N, 0.02 N m), so the
# planar model also passes nearly every sample: the DOF tie-break decides.
LOW_SIDEWAYS = SimulationOptions(duration_s=5.0, reaction_force_n=0.05, reaction_moment_nm=0.01)


@pytest.mark.parametrize("seed", [7401, 7402, 7403])
def test_prismatic_versus_planar_with_low_sideways_force(seed: int) -> None:
    result = run("prismatic", seed, LOW_SIDEWAYS)
    n = result.n_samples
    assert result.votes["planar"] > 0.9 * n  # ambiguous with forces too
    assert result.constraint == "prismatic", f"votes {result.votes}"


@pytest.mark.parametrize("seed", [7501, 7502])
def test_prismatic_versus_planar_with_default_sideways_force(seed: int) -> None:
    """The check above can fail: with the default 3 N sideways force the planar model
    loses its force/moment votes."""
    result = run("prismatic", seed)
    assert result.constraint == "prismatic"
    assert result.votes["planar"] < 0.9 * result.n_samples


# -- kinematics only --------------------------------------------------------------------


@pytest.mark.parametrize("constraint", ["axial_rotation", "prismatic", "planar",
                                        "concentric_cylinder"])
def test_kinematics_only_recording(constraint: str) -> None:
    """Samples without wrenches: mode "kinematics", the least-DOF model that explains."""
    sim = simulate_segment(constraint, np.random.default_rng(7600), SIM)
    samples = dataclasses.replace(sim.samples, force=None, moment=None)
    result = infer_segment(samples)
    assert result.mode == "kinematics"
    assert all(c.criteria is None and c.force_ok is None for c in result.candidates)
    assert result.constraint == constraint, f"position votes {result.votes}"
    assert result.to_report()["selection"] == "kinematics"


# -- the force/moment criteria beat the paper's position-only voting ----------------------


def test_full_criteria_beat_position_votes_on_ambiguous_cases() -> None:
    """Ball joints look like pens on paper to the kinematic criterion alone (the fixed
    point's 0.1 mm threshold is at the mocap noise, the plane's is 0.5 mm): the paper's
    position-only voting picks point_on_plane, the force criteria the ball joint."""
    seeds = [7701, 7702, 7703, 7704]
    full = votes_only = 0
    # The paper's least-squares fits (with cgi's robust fits the position votes already
    # find the ball joint in three of these four).
    plain = InferenceOptions(loss="linear")
    for seed in seeds:
        sim = simulate_segment("fixed_point", np.random.default_rng(seed), SIM)
        full += infer_segment(sim.samples, options=plain).constraint == "fixed_point"
        votes_only += infer_segment(
            sim.samples, options=InferenceOptions(selection="position_votes", loss="linear")
        ).constraint == "fixed_point"
    assert full >= len(seeds) - 1
    assert full > votes_only


# -- the screw and the hinge it nests -----------------------------------------------------


def test_the_nested_screw_rule_decides_screw_against_hinge(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Screw trial 6: the hinge passes the screw's few-mm advance at Table 3's 10 mm and
    carries its wrenches, so the votes differ by noise (499 to 498 when found); the
    supported screw wins because it nests the hinge. Without the rule the hinge wins."""
    import cgi_infer.core.infer as infer_module

    seed = trial_seed("screw", 6)
    result = run("screw", seed)
    votes = result.votes
    assert result.constraint == "screw"
    assert abs(votes["screw"] - votes["axial_rotation"]) <= 0.05 * result.n_samples
    assert result.to_report()["confidence"]["runner_up"] == "axial_rotation"
    monkeypatch.setattr(infer_module, "NESTED_VOTE_SHARE", 2.0)  # never
    assert run("screw", seed).constraint == "axial_rotation"


@pytest.mark.parametrize("trial", range(5))
def test_a_hinge_is_never_a_screw(trial: int) -> None:
    """On a hinge the screw's pitch advances it by noise: not supported, excluded."""
    result = run("axial_rotation", trial_seed("axial_rotation", trial))
    assert result.constraint == "axial_rotation"
    screw = next(c for c in result.candidates if c.constraint == "screw")
    assert screw.unsupported is not None and "a hinge" in screw.unsupported
    assert "not supported by the motion" in screw.to_report()["excluded"]
