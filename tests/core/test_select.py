"""Model selection by voting (core/select.py) on hand-made vote counts."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cgi_infer.core.choices import SELECTION_MODES
from cgi_infer.core.select import (
    Votes,
    select,
    select_by_votes,
    select_kinematic,
    vote_counts,
)
from cgi_infer.core.sim import DOF

N = 1000


def votes(name: str, eligible: int, position: int | None = None, fit_error: float = 1e-4,
          force: int | None = None, moment: int | None = None) -> Votes:
    """Votes of ``name`` with its real DOF; position/force/moment default to ``eligible``."""
    return Votes(
        constraint=name,
        dof=DOF[name],
        position_ok=eligible if position is None else position,
        force_ok=eligible if force is None else force,
        moment_ok=eligible if moment is None else moment,
        eligible=eligible,
        fit_error_mean=fit_error,
    )


# -- force/moment voting ----------------------------------------------------------------


def test_most_eligible_wins_in_any_order() -> None:
    table = [votes("fixed_point", 300), votes("point_on_plane", 720), votes("planar", 10),
             votes("prismatic", 0), votes("axial_rotation", 650),
             votes("concentric_cylinder", 719)]
    for perm in itertools.permutations(table):
        assert select_by_votes(list(perm), N, 0.0) == "point_on_plane"


def test_ties_go_to_fewer_dof() -> None:
    # planar (3 DOF) vs point_on_plane (5 DOF) vs concentric_cylinder (2 DOF)
    table = [votes("point_on_plane", 500), votes("planar", 500), votes("concentric_cylinder", 500),
             votes("fixed_point", 499)]
    for perm in itertools.permutations(table):
        assert select_by_votes(list(perm), N, 0.0) == "concentric_cylinder"
    # Paper's ambiguous pairs: hinge (1) beats planar (3); fixed point (3) beats point on
    # plane (5); prismatic (1) beats planar (3).
    assert select_by_votes([votes("planar", 80), votes("axial_rotation", 80)], N, 0.0) \
        == "axial_rotation"
    assert select_by_votes([votes("point_on_plane", 80), votes("fixed_point", 80)], N, 0.0) \
        == "fixed_point"
    assert select_by_votes([votes("planar", 80), votes("prismatic", 80)], N, 0.0) == "prismatic"


def test_equal_votes_and_dof_go_to_lower_fit_error() -> None:
    a = votes("prismatic", 400, fit_error=2e-4)
    b = votes("axial_rotation", 400, fit_error=1e-4)
    assert select_by_votes([a, b], N, 0.0) == "axial_rotation"
    assert select_by_votes([b, a], N, 0.0) == "axial_rotation"
    b_worse = votes("axial_rotation", 400, fit_error=3e-4)
    assert select_by_votes([a, b_worse], N, 0.0) == "prismatic"


def test_no_eligible_samples_is_unknown() -> None:
    table = [votes(name, 0, position=N) for name in DOF]
    assert select_by_votes(table, N, 0.0) == "unknown"
    assert select(table, N, "force", min_fraction=0.0, kinematic_fraction=0.9) == "unknown"


def test_min_fraction_makes_weak_winners_unknown() -> None:
    table = [votes("planar", 99), votes("fixed_point", 50)]
    assert select_by_votes(table, N, 0.0) == "planar"
    assert select_by_votes(table, N, 0.099) == "planar"
    assert select_by_votes(table, N, 0.1) == "unknown"


def test_force_mode_ignores_position_counts() -> None:
    """Eligibility, not the position criterion, decides with wrenches."""
    table = [votes("fixed_point", 100, position=N), votes("planar", 200, position=300)]
    assert select(table, N, "force", min_fraction=0.0, kinematic_fraction=0.9) == "planar"


# -- kinematics only ------------------------------------------------------------------


def test_kinematics_picks_the_least_dof_model_that_explains() -> None:
    # A hinge motion: the hinge, the cylinder, the ball joint, the point on plane all
    # explain the positions; the hinge has the fewest DOF and wins although it has fewer
    # position votes than the looser models.
    table = [votes("axial_rotation", 0, position=950),
             votes("concentric_cylinder", 0, position=990),
             votes("fixed_point", 0, position=1000), votes("point_on_plane", 0, position=1000),
             votes("prismatic", 0, position=100), votes("planar", 0, position=400)]
    for perm in itertools.permutations(table):
        assert select_kinematic(list(perm), N, 0.9) == "axial_rotation"
    # Raise the bar above the hinge's 95 %: the cylinder (2 DOF) is the least-DOF one left.
    assert select_kinematic(table, N, 0.96) == "concentric_cylinder"
    assert select_kinematic(table, N, 0.999) == "fixed_point"  # 3 DOF beats 5 DOF


def test_kinematics_ties_in_dof_go_to_more_position_votes() -> None:
    table = [votes("prismatic", 0, position=920), votes("axial_rotation", 0, position=990)]
    assert select_kinematic(table, N, 0.9) == "axial_rotation"
    assert select_kinematic(list(reversed(table)), N, 0.9) == "axial_rotation"


def test_kinematics_nothing_explains_is_unknown() -> None:
    table = [votes(name, 0, position=500) for name in DOF]
    assert select_kinematic(table, N, 0.9) == "unknown"
    assert select(table, N, "kinematics", min_fraction=0.0, kinematic_fraction=0.9) == "unknown"
    zero = [votes(name, 0, position=0) for name in DOF]
    assert select_kinematic(zero, N, 0.0) == "unknown"


# -- the paper's position-only voting ---------------------------------------------------


def test_position_votes_vote_on_the_kinematic_criterion_alone() -> None:
    table = [
        votes("axial_rotation", 0, position=700, force=0, moment=0),
        votes("planar", 900, position=720),
        votes("fixed_point", 10, position=650),
    ]
    assert select(table, N, "position_votes", min_fraction=0.0, kinematic_fraction=0.9) \
        == "planar"
    assert select(table, N, "force", min_fraction=0.0, kinematic_fraction=0.9) == "planar"
    table[0] = votes("axial_rotation", 0, position=720, force=0, moment=0)
    # Position tie: fewer DOF wins although the hinge has no eligible sample at all.
    assert select(table, N, "position_votes", min_fraction=0.0, kinematic_fraction=0.9) \
        == "axial_rotation"
    assert select(table, N, "force", min_fraction=0.0, kinematic_fraction=0.9) == "planar"
    # Unlike "kinematics", more position votes beat fewer DOF.
    table2 = [votes("prismatic", 0, position=950), votes("planar", 0, position=999)]
    assert select(table2, N, "position_votes", min_fraction=0.0, kinematic_fraction=0.9) \
        == "planar"
    assert select(table2, N, "kinematics", min_fraction=0.0, kinematic_fraction=0.9) \
        == "prismatic"


def test_vote_counts_follow_the_mode() -> None:
    table = [votes("planar", 10, position=30), votes("prismatic", 20, position=5)]
    assert vote_counts(table, "force") == {"planar": 10, "prismatic": 20}
    assert vote_counts(table, "kinematics") == {"planar": 30, "prismatic": 5}
    assert vote_counts(table, "position_votes") == {"planar": 30, "prismatic": 5}


def test_unknown_mode_is_rejected() -> None:
    assert set(SELECTION_MODES) == {"auto", "force", "kinematics", "kinematics_threshold",
                                    "position_votes"}
    with pytest.raises(ValueError, match="selection mode"):
        select([votes("planar", 1)], N, "majority", min_fraction=0.0, kinematic_fraction=0.9)


# -- properties ----------------------------------------------------------------------

NAMES = sorted(DOF)


@st.composite
def vote_tables(draw: st.DrawFn) -> list[Votes]:
    names = draw(st.lists(st.sampled_from(NAMES), min_size=1, max_size=6, unique=True))
    out = []
    for name in names:
        position = draw(st.integers(0, N))
        eligible = draw(st.integers(0, position))
        out.append(votes(name, eligible, position=position,
                         fit_error=draw(st.floats(1e-6, 1e-2))))
    return out


@settings(max_examples=200, deadline=None)
@given(vote_tables(), st.permutations(range(6)))
def test_voting_winner_properties(table: list[Votes], order: list[int]) -> None:
    winner = select_by_votes(table, N, 0.0)
    most = max(v.eligible for v in table)
    if most == 0:
        assert winner == "unknown"
        return
    best = [v for v in table if v.eligible == most]
    assert winner in {v.constraint for v in best}
    assert DOF[winner] == min(v.dof for v in best)
    keys = [(v.eligible, v.dof, v.fit_error_mean) for v in table]
    if len(set(keys)) == len(keys):  # no exact tie on every key: order must not matter
        shuffled = [table[i] for i in order if i < len(table)]
        assert select_by_votes(shuffled, N, 0.0) == winner


@settings(max_examples=200, deadline=None)
@given(vote_tables(), st.floats(0.0, 1.0))
def test_kinematic_winner_properties(table: list[Votes], fraction: float) -> None:
    winner = select_kinematic(table, N, fraction)
    explaining = [v for v in table if v.position_ok >= fraction * N and v.position_ok > 0]
    if not explaining:
        assert winner == "unknown"
        return
    assert winner in {v.constraint for v in explaining}
    assert DOF[winner] == min(v.dof for v in explaining)
