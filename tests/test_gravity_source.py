"""``inference.gravity_source: free_space``: the weight fitted to free-space motion."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import cgi_infer
from cgi_infer.api import free_space_gravity, load
from cgi_infer.core.errors import InvalidOptionError
from cgi_infer.core.options import InferenceOptions

SAMPLES = Path(__file__).resolve().parents[1] / "sample_data"
# sample_data/generate.py, seed 22: the sabre demonstration's tool weighs 0.1226 kg.
SABRE_MASS_KG = 0.12258


def test_free_space_weight_is_the_tool_weight() -> None:
    prior = free_space_gravity(load(SAMPLES / "sabre_demo.mcap"))
    assert prior is not None
    assert prior.mass_kg == pytest.approx(SABRE_MASS_KG, rel=0.02)


def test_free_space_source_classifies_and_reports_that_weight() -> None:
    report = cgi_infer.infer(SAMPLES / "sabre_demo.mcap",
                             options=InferenceOptions(gravity_source="free_space"))
    truth = {e["file"]: e for e in json.loads((SAMPLES / "truth.json").read_text())}
    assert [s.constraint for s in report.segments] == [
        s["type"] for s in truth["sabre_demo.mcap"]["segments"]]
    for seg in report.segments:
        winner = seg.candidate(seg.constraint)
        assert winner is not None
        assert winner.details["gravity"]["mass_kg"] == pytest.approx(SABRE_MASS_KG, rel=0.02)


def test_unknown_gravity_source_is_a_clear_error() -> None:
    with pytest.raises(InvalidOptionError, match="gravity_source: 'moon' is not one of"):
        InferenceOptions(gravity_source="moon")
