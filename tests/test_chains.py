"""Constraints chained without letting go (issue 13 part 1): the simulator's chains
(no release between the pieces, the pose continuous across the switch) and the field
chains (``shared/field_cases/chain``, skipped when absent) are split where the
constraint changes, each piece typed; change detection off leaves one segment.

The statistics over 20 seeds of two- and three-constraint chains take minutes: they are a
benchmark (``benchmarks/chains_matrix.py``), not a test."""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cgi_infer.api import load, run_inference
from cgi_infer.core.constraint_types import MOVING_CONTACT_TYPES
from cgi_infer.core.sim.demonstration import SimulatedDemonstration, simulate_demonstration
from cgi_infer.io.config import config_from_mapping
from cgi_infer.io.demonstrations import loaded_demonstration
from cgi_infer.io.loading import LoadedRecording

SHARED = Path(os.environ.get("CGI_SHARED", Path(__file__).resolve().parents[2] / "shared"))
CHAIN = SHARED / "field_cases" / "chain"
BOUNDARY_S = 0.2


def _loaded(demo: SimulatedDemonstration) -> LoadedRecording:
    return loaded_demonstration(demo)


def _chain(seed: int, k: int) -> SimulatedDemonstration:
    rng = np.random.default_rng(seed)
    kinds = [str(x) for x in rng.permutation(MOVING_CONTACT_TYPES)[:k]]
    return simulate_demonstration(kinds, rng, chain=True)


def _right(demo: SimulatedDemonstration, loaded: LoadedRecording | None = None) -> bool:
    """The chain is reported as its pieces: as many, each boundary within 0.2 s, each
    piece of its simulated type."""
    run = run_inference(_loaded(demo) if loaded is None else loaded)
    truth = demo.segments
    if len(run.segments) != len(truth):
        return False
    for _found, res, want in zip(run.segments, run.results, truth, strict=True):
        if res.constraint != want.constraint:
            return False
    return all(abs(f.start_ns - w.start_ns) * 1e-9 <= BOUNDARY_S
               for f, w in zip(run.segments[1:], truth[1:], strict=True))


def test_a_simulated_chain_is_split_and_each_piece_typed() -> None:
    demo = _chain(5, 2)
    loaded = _loaded(demo)
    run = run_inference(loaded)
    assert [r.constraint for r in run.results] == [s.constraint for s in demo.segments]
    assert abs(run.segments[1].start_ns - demo.segments[1].start_ns) * 1e-9 <= BOUNDARY_S
    # the report says where the pieces came from, and the warnings name the split
    entries = [s.to_dict() for s in run.report.segments]
    assert [e["split_from"]["piece"] for e in entries] == [0, 1]
    assert all(e["split_from"]["pieces"] == 2 for e in entries)
    assert any("split where the constraint changes" in w for w in run.report.warnings)
    # switched off, the chain stays one contact run
    off = replace(loaded, config=replace(loaded.config, segmentation=replace(
        loaded.config.segmentation, change_detection=False)))
    assert len(run_inference(off).segments) == 1


@pytest.mark.parametrize("seed", [0, 1])
def test_single_constraints_are_not_split(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    kinds = [str(x) for x in rng.permutation(MOVING_CONTACT_TYPES)[:3]]
    demo = simulate_demonstration(kinds, rng)  # released between the interactions
    run = run_inference(_loaded(demo))
    assert not any("split_from" in r.extra for r in run.results)
    assert [r.constraint for r in run.results] == kinds


def test_the_paper_preset_does_not_split() -> None:
    demo = _chain(5, 2)
    mapping = {**demo.config_dict(), "inference": "paper"}
    assert not config_from_mapping(mapping, "x").segmentation.change_detection
    on = {**mapping, "segmentation": {"change_detection": True}}
    assert config_from_mapping(on, "x").segmentation.change_detection


def _field() -> list[str]:
    return sorted(p.name for p in CHAIN.glob("*.mcap")) if CHAIN.is_dir() else []


@pytest.mark.skipif(not _field(), reason="shared/field_cases/chain not present")
def test_field_chains_are_split_into_their_pieces() -> None:
    truth = {e["file"]: e["segments"]
             for e in json.loads((CHAIN / "truth.json").read_text(encoding="utf-8"))}
    pieces = typed = boundaries = near = 0
    for name in _field():
        path = CHAIN / name
        run = run_inference(load(path, path.with_suffix(".yaml")))
        want = truth[name]
        found = [(s.start_ns * 1e-9, s.end_ns * 1e-9, r.constraint)
                 for s, r in zip(run.segments, run.results, strict=True)]
        assert len(found) == len(want), (name, found)
        for f, w in zip(found, want, strict=True):
            pieces += 1
            typed += f[2] == w["type"]
        for f, w in zip(found[1:], want[1:], strict=True):
            boundaries += 1
            near += abs(f[0] - w["start"]) <= BOUNDARY_S
    # measured: 7 of 7 pieces typed right, 4 of 4 boundaries within 0.2 s; one of
    # each may go (the margin of one recording)
    assert typed >= pieces - 1 and near >= boundaries - 1, (typed, pieces, near, boundaries)
