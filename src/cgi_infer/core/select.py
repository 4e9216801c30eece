"""Selecting the constraint model by voting (paper "Selecting the constraint model").

Each model has boolean lists L_p, L_f, L_n of the samples within its position, force
and moment thresholds; the eligible samples are their intersection; the model with
the most eligible samples wins, ties going to the model with fewer degrees of freedom.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from cgi_infer.core.errors import InvalidOptionError

#: Degrees of freedom of the null model (``free``: no pose equations).
NULL_DOF = 6


@dataclass(frozen=True)
class Votes:
    """Sample counts of one model within its position, force, moment thresholds and all three."""

    constraint: str
    dof: int
    position_ok: int
    force_ok: int | None
    moment_ok: int | None
    eligible: int
    fit_error_mean: float
    converged: bool = True


def select_by_votes(votes: Sequence[Votes], n_samples: int, min_fraction: float) -> str:
    """The model with most eligible samples (ties: fewer DOF, then lower fit error),
    or "unknown" when it has none or fewer than ``min_fraction`` of the samples. A
    model whose fit did not converge cannot win."""
    votes = [v for v in votes if v.converged]
    if not votes:
        return "unknown"
    best = max(votes, key=lambda v: (v.eligible, -v.dof, -v.fit_error_mean))
    if best.eligible == 0 or best.eligible < min_fraction * n_samples:
        return "unknown"
    return best.constraint


def select_kinematic(votes: Sequence[Votes], n_samples: int, fraction: float) -> str:
    """Kinematics only: the least-DOF model whose position criterion passes at least
    ``fraction`` of the samples (ties: more such samples), else "unknown"."""
    explaining = [v for v in votes if v.converged and v.position_ok >= fraction * n_samples
                  and v.position_ok > 0]
    if not explaining:
        return "unknown"
    return min(explaining, key=lambda v: (v.dof, -v.position_ok, v.fit_error_mean)).constraint


def vote_counts(votes: Sequence[Votes], mode: str) -> Mapping[str, int]:
    """The report's ``votes``: eligible counts, or position counts without wrenches."""
    if mode in ("kinematics", "kinematics_threshold", "position_votes"):
        return {v.constraint: v.position_ok for v in votes}
    return {v.constraint: v.eligible for v in votes}


def all_tied(votes: Sequence[Votes], mode: str) -> bool:
    """True when two or more models all got the same votes: the segment's data does not
    tell them apart (e.g. an object that does not move satisfies every constraint). The
    null model (6 DOF: it constrains nothing) is left out: its votes say whether a
    reaction acts, not which constraint holds."""
    votes = [v for v in votes if v.dof < NULL_DOF]
    counts = set(vote_counts(votes, mode).values())
    return len(votes) > 1 and len(counts) == 1


def select(
    votes: Sequence[Votes],
    n_samples: int,
    mode: str,
    *,
    min_fraction: float,
    kinematic_fraction: float,
    undecided_ties: bool = False,
) -> str:
    """Dispatch on the selection ``mode`` ("force", "kinematics" or "position_votes").

    ``undecided_ties``: "unknown" when every model has the same votes (:func:`all_tied`)
    instead of the fewest-DOF tie-break.
    """
    if undecided_ties and all_tied(votes, mode):
        return "unknown"
    if mode == "force":
        return select_by_votes(votes, n_samples, min_fraction)
    if mode in ("kinematics", "kinematics_threshold"):
        return select_kinematic(votes, n_samples, kinematic_fraction)
    if mode == "position_votes":
        as_eligible = [
            Votes(v.constraint, v.dof, v.position_ok, None, None, v.position_ok,
                  v.fit_error_mean, v.converged)
            for v in votes
        ]
        return select_by_votes(as_eligible, n_samples, min_fraction)
    raise InvalidOptionError(f"unknown selection mode {mode!r}")
