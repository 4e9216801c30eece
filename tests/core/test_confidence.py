"""Confidence of an answer (issue 10): margins, the calibrated probability, ``ambiguous``,
the calibration table and ``cgi eval``'s use of it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cgi_infer.core.confidence import (
    AMBIGUOUS_BELOW,
    PLATT,
    calibration_table,
    length_margin,
    probability_from_margin,
    segment_confidence,
    vote_margin,
)
from cgi_infer.core.infer import infer_segment
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.sim import NoiseModel, SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import PAPER_THRESHOLDS
from tests.core.test_evaluate import rep_seg, run, truth_seg


def test_vote_margin_by_hand() -> None:
    votes = {"prismatic": 300, "planar": 120, "axial_rotation": 10}
    runner, margin, share = vote_margin(votes, "prismatic", 400)
    assert runner == "planar"
    assert margin == pytest.approx(180 / 400)
    assert share == pytest.approx(300 / 400)
    assert vote_margin({"prismatic": 5}, "prismatic", 10) == (None, float("inf"), 0.5)
    # A runner-up with more votes than the winner (the fewest-DOF rule picked it): no lead.
    assert vote_margin({"planar": 10, "prismatic": 30}, "planar", 40)[1] == 0.0


def test_length_margin_by_hand() -> None:
    lengths = {"a": 100.0, "b": 160.0, "c": float("inf")}
    assert length_margin(lengths, "a", 30) == ("b", pytest.approx(2.0))
    assert length_margin({"a": 1.0, "c": float("inf")}, "a", 30) == (None, float("inf"))


def test_probability_grows_with_margin_and_share() -> None:
    margins = np.linspace(0.0, 1.0, 11)
    p = [probability_from_margin("votes", m, 0.5) for m in margins]
    assert np.all(np.diff(p) > 0)
    q = [probability_from_margin("votes", 0.2, s) for s in margins]
    assert np.all(np.diff(q) > 0)
    a, b, c = PLATT["votes"]
    assert probability_from_margin("votes", 0.3, 0.6) == pytest.approx(
        1.0 / (1.0 + np.exp(-(a + 0.3 * b + 0.6 * c))))
    assert probability_from_margin("description_length", 0.0) == pytest.approx(0.5)
    assert probability_from_margin("description_length", 1.0) == pytest.approx(0.99)


def test_ambiguous_below_the_bound_and_names_the_runner_up() -> None:
    weak = segment_confidence("votes", "planar", 0.01, 0.1)
    strong = segment_confidence("votes", "planar", 0.8, 0.9)
    assert weak.probability < AMBIGUOUS_BELOW <= strong.probability
    assert weak.ambiguous and not strong.ambiguous
    report = weak.to_report()
    assert report["runner_up"] == "planar" and report["ambiguous"] is True
    assert report["margin_unit"] == "fraction of the segment's samples"
    alone = segment_confidence("description_length", None, float("inf"))
    assert alone.probability == 1.0 and alone.margin is None


def test_a_tie_broken_by_the_dof_rule_alone_is_ambiguous() -> None:
    """Votes equal (margin 0) and every sample passes both: the curve still states a
    high probability (the share is 1), but the answer rests on the tie-break alone."""
    tie = segment_confidence("votes", "fixed_point", 0.0, 1.0)
    assert tie.probability >= AMBIGUOUS_BELOW and tie.ambiguous
    lead = segment_confidence("votes", "fixed_point", 0.05, 1.0)
    assert lead.probability > tie.probability and not lead.ambiguous


def test_calibration_table_by_hand() -> None:
    p = np.array([0.3, 0.6, 0.92, 0.93, 0.97, 0.995])
    ok = np.array([False, True, True, False, True, True])
    rows = {r["bin"]: r for r in calibration_table(p, ok)}
    assert rows["0-0.5"]["count"] == 1 and rows["0-0.5"]["accuracy"] == 0.0
    assert rows["0.9-0.95"]["count"] == 2 and rows["0.9-0.95"]["accuracy"] == 0.5
    assert rows["0.99-1"]["count"] == 1
    assert rows[">=0.9"]["count"] == 4 and rows[">=0.9"]["accuracy"] == 0.75
    assert rows[">=0.9"]["stated"] == pytest.approx(np.mean([0.92, 0.93, 0.97, 0.995]))
    assert rows["0.7-0.8"]["count"] == 0 and rows["0.7-0.8"]["accuracy"] is None


@pytest.mark.parametrize("constraint", ["prismatic", "point_on_plane"])
def test_inference_states_its_confidence(constraint: str) -> None:
    """A clean segment with forces: a confident answer whose runner-up can win (its fit
    converged); the same segment at 30 times the noise with Table 3's thresholds (every
    model fails most samples) is stated less sure."""
    sim = simulate_segment(constraint, np.random.default_rng(3), SimulationOptions())
    result = infer_segment(sim.samples, PAPER_THRESHOLDS, InferenceOptions())
    conf = result.extra["confidence"]
    assert result.constraint == constraint and conf["probability"] >= 0.9
    assert not conf["ambiguous"]
    runner = next(c for c in result.candidates if c.constraint == conf["runner_up"])
    assert runner.fit.success
    counts = result.votes
    n = result.n_samples
    assert conf["margin"] == pytest.approx((counts[constraint] - counts[runner.constraint]) / n)
    noisy = SimulationOptions(noise=NoiseModel(position_m=3e-3, orientation_rad=1e-2,
                                               force_n=0.5, moment_nm=0.03))
    bad = simulate_segment(constraint, np.random.default_rng(3), noisy)
    worse = infer_segment(bad.samples, PAPER_THRESHOLDS, InferenceOptions())
    assert worse.extra["confidence"]["probability"] < AMBIGUOUS_BELOW
    assert worse.extra["confidence"]["ambiguous"]


def test_kinematics_only_confidence_is_from_description_lengths() -> None:
    sim = simulate_segment("planar", np.random.default_rng(1), SimulationOptions())
    bare = replace(sim.samples, force=None, moment=None)
    result = infer_segment(bare, PAPER_THRESHOLDS, InferenceOptions())
    conf = result.extra["confidence"]
    lengths = result.extra["kinematic_selection"]["description_length"]
    runner = conf["runner_up"]
    assert conf["margin_unit"] == "nats per sample"
    assert conf["margin"] == pytest.approx((lengths[runner] - lengths["planar"]) / len(bare))
    assert all(v is None or v >= lengths["planar"] for v in lengths.values())


def test_eval_reports_calibration() -> None:
    truth = [truth_seg(0, 4, "planar"), truth_seg(5, 9, "prismatic"), truth_seg(10, 14,
                                                                             "planar")]
    reported = [rep_seg(0, 4, "planar"), rep_seg(5, 9, "planar"), rep_seg(10, 14, "planar")]
    reported[0]["confidence"] = {"probability": 0.97}
    reported[1]["confidence"] = {"probability": 0.95}
    result = run(truth, reported)  # the third states none: not counted
    rows = {r["bin"]: r for r in result.calibration}
    assert rows["0.95-0.99"]["count"] == 2 and rows["0.95-0.99"]["accuracy"] == 0.5
    assert sum(r["count"] for r in result.calibration if r["bin"] != ">=0.9") == 2
    assert run(truth, [rep_seg(0, 4, "planar")]).calibration == ()
