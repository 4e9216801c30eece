"""How sure a segment's answer is: the winner's margin over the runner-up and a calibrated
probability (a departure: the paper reports the vote winner alone).

The margin is the evidence the selection itself weighed:

* with votes (``force``, ``position_votes``, ``kinematics_threshold``): the winner's lead
  over the best other model that can win, as a fraction of the segment's samples,
  ``(v1 - v2) / n``; the probability also uses the winner's share ``v1 / n`` (a winner
  that few samples pass is a weak answer whatever its lead: with thresholds below the
  recording's noise every model fails most samples);
* kinematics only (description lengths): the runner-up's excess description length per
  sample, ``(DL2 - DL1) / n`` (nats per sample, >= 0).

The probability is a logistic curve (Platt scaling) of those. For votes it is fitted to
seeded simulated segments of every type with forces, under three noise levels (the
default, 10 and 30 times the mocap noise with 0.2 and 0.5 N of force noise) and two
durations (2 and 6 s), with Table 3's thresholds; ``benchmarks/calibration.py`` refits
it on the even seeds and prints the calibration table of the odd ones (shipped: 60
held-out answers at >= 0.9, 96.7 % right). Kinematics only, the description length's
answers were right in 359 of 360 such segments, too few errors to fit a curve: a fixed
one (0 nats per sample: 0.5; 1 nat per sample: 0.99) stands in, conservative on that
suite. ``cgi eval`` prints the same table for any reports against their truth.
``ambiguous`` is true below :data:`AMBIGUOUS_BELOW`, and whenever the winner's votes only
equal the runner-up's (margin 0): the answer then rests on the paper's fewest-DOF
tie-break alone, which is no evidence. (A ball joint turned about one axis only is the
case in point: a hinge on that axis explains the same poses, and its reaction, which
includes the ball joint's, the same wrenches; the curve, fitted on simulated ball joints
that turn about every axis, would state 0.87.) The runner-up is named either way.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import numpy as np

#: Logistic constants per margin kind: ``p = 1 / (1 + exp(-(a + b m + c w)))`` with m the
#: margin and w the winner's vote share (votes only; 0 for description lengths), fitted by
#: ``benchmarks/calibration.py`` (votes) or fixed (description lengths, see above).
PLATT: dict[str, tuple[float, float, float]] = {
    "votes": (-0.333, 2.245, 2.216),
    "description_length": (0.0, float(np.log(99.0)), 0.0),
}
#: An answer whose probability is below this is reported ``ambiguous``.
AMBIGUOUS_BELOW = 0.8

MARGIN_UNITS = {"votes": "fraction of the segment's samples",
                "description_length": "nats per sample"}


@dataclass(frozen=True)
class Confidence:
    """The confidence of one segment's answer (see the module docstring)."""

    probability: float
    margin: float | None  # None: no other model could win
    kind: str
    runner_up: str | None
    ambiguous: bool

    def to_report(self) -> dict[str, Any]:
        return {
            "probability": self.probability,
            "margin": self.margin,
            "margin_unit": MARGIN_UNITS[self.kind],
            "runner_up": self.runner_up,
            "ambiguous": self.ambiguous,
        }


def probability_from_margin(kind: str, margin: float, share: float = 0.0) -> float:
    """The calibrated probability of a margin of ``kind`` and, for votes, the winner's
    vote ``share`` (see :data:`PLATT`)."""
    a, b, c = PLATT[kind]
    return float(1.0 / (1.0 + np.exp(-(a + b * margin + c * share))))


def vote_margin(votes: Mapping[str, int], winner: str, n: int
                ) -> tuple[str | None, float, float]:
    """The runner-up among ``votes`` (models that can win), the winner's lead over it and
    the winner's votes, both as fractions of the ``n`` samples."""
    others = {k: v for k, v in votes.items() if k != winner}
    lead = votes.get(winner, 0)
    share = lead / max(n, 1)
    if not others:
        return None, float("inf"), share
    runner = max(others, key=lambda k: others[k])
    return runner, max(lead - others[runner], 0) / max(n, 1), share


def length_margin(lengths: Mapping[str, float], winner: str, n: int
                  ) -> tuple[str | None, float]:
    """The runner-up among finite description ``lengths`` and its excess per sample."""
    others = {k: v for k, v in lengths.items() if k != winner and np.isfinite(v)}
    if not others:
        return None, float("inf")
    runner = min(others, key=lambda k: others[k])
    return runner, float(max(others[runner] - lengths[winner], 0.0) / max(n, 1))


def segment_confidence(kind: str, runner_up: str | None, margin: float,
                       share: float = 0.0) -> Confidence:
    """The :class:`Confidence` of a margin of ``kind`` (``votes``, with the winner's vote
    ``share``, or ``description_length``). A winner no other model could oppose has the
    probability of an infinite margin: 1 for description lengths; for votes, what its
    share alone supports (its runner-up is None)."""
    if runner_up is None:
        p = 1.0 if kind == "description_length" else \
            probability_from_margin(kind, share, share)
        return Confidence(probability=p, margin=None, kind=kind, runner_up=None,
                          ambiguous=p < AMBIGUOUS_BELOW)
    p = probability_from_margin(kind, margin, share)
    return Confidence(probability=p, margin=margin, kind=kind, runner_up=runner_up,
                      ambiguous=p < AMBIGUOUS_BELOW or margin <= 0.0)


#: Stated-probability bins of :func:`calibration_table` (lower edges; the last is 1.0).
CALIBRATION_BINS = (0.0, 0.5, 0.7, 0.8, 0.9, 0.95, 0.99)


def calibration_table(probability: np.ndarray, correct: np.ndarray) -> list[dict[str, Any]]:
    """Accuracy against stated confidence: for each bin of :data:`CALIBRATION_BINS`, the
    number of answers, their mean stated probability and the fraction right; and the
    answers at >= 0.9 together (calibrated: their accuracy is at least 0.9)."""
    p = np.asarray(probability, dtype=float)
    ok = np.asarray(correct, dtype=bool)
    edges = (*CALIBRATION_BINS, 1.0 + 1e-12)
    rows = []
    for lo, hi in pairwise(edges):
        sel = (p >= lo) & (p < hi)
        rows.append({"bin": f"{lo:g}-{min(hi, 1.0):g}", "count": int(sel.sum()),
                     "stated": float(p[sel].mean()) if sel.any() else None,
                     "accuracy": float(ok[sel].mean()) if sel.any() else None})
    high = p >= 0.9
    rows.append({"bin": ">=0.9", "count": int(high.sum()),
                 "stated": float(p[high].mean()) if high.any() else None,
                 "accuracy": float(ok[high].mean()) if high.any() else None})
    return rows
