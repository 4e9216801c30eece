"""Segmentation on data this project did not make (issue 8), skipped when absent:
an independent simulator's recordings (``shared/field_cases``: every truth interaction
found with IoU >= 0.9, none invented, no static period typed) and real camera-tracked
kitchen tracks (``shared/real_data/articulation_kitchen``: one segment each, or pieces of
one type covering >= 90 % of the motion, never a piece of another type; the right type).

Found at ``../shared`` beside the repository, or where ``CGI_SHARED`` says.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from cgi_infer.api import load, run_inference
from cgi_infer.core.sim import CONSTRAINT_TYPES

SHARED = Path(os.environ.get("CGI_SHARED", Path(__file__).resolve().parents[2] / "shared"))
FIELD = SHARED / "field_cases"
KITCHEN = SHARED / "real_data" / "articulation_kitchen"
SUITES = ("single", "sequence", "hard")


def _cases(suite: str) -> list[str]:
    folder = FIELD / suite
    return sorted(p.name for p in folder.glob("*.mcap")) if folder.is_dir() else []


def _truth(folder: Path, name: str) -> list[dict]:
    entries = json.loads((folder / "truth.json").read_text(encoding="utf-8"))
    return next(e["segments"] for e in entries if e["file"] == name)


def _iou(a: tuple[float, float], b: tuple[float, float]) -> float:
    inter = min(a[1], b[1]) - max(a[0], b[0])
    return max(inter, 0.0) / (max(a[1], b[1]) - min(a[0], b[0]))


@pytest.mark.skipif(not FIELD.is_dir(), reason=f"no field cases at {FIELD}")
@pytest.mark.parametrize(("suite", "name"), [(s, n) for s in SUITES for n in _cases(s)])
def test_field_case_interactions_found_none_invented(suite: str, name: str) -> None:
    loaded = load(FIELD / suite / name)
    run = run_inference(loaded)
    found = [(s.start, s.end) for s in run.report.segments]
    truth = [(t["start"], t["end"]) for t in _truth(FIELD / suite, name)]
    msg = f"truth {truth} found {found}"
    assert len(found) == len(truth), msg
    for f, t in zip(found, truth, strict=True):
        assert _iou(f, t) >= 0.9, msg
    assert all(s.constraint in (*CONSTRAINT_TYPES, "unknown") for s in run.report.segments)
    tongs = any(sensor.body_pose is not None for sensor in loaded.config.sensors)
    assert ("sensor_bias" in run.report.streams) == tongs


def _path_length(samples, mask: np.ndarray) -> float:
    """Length (m) of the body-origin path over the samples in ``mask``: positions averaged
    over 0.5 s and taken every 0.5 s, so the 1-2 mm tracking noise adds little."""
    k = max(1, round(0.5 / (float(np.median(np.diff(samples.t_ns))) * 1e-9)))
    kernel = np.ones(k) / k
    r = np.column_stack([np.convolve(c, kernel, mode="valid") for c in samples.position.T])
    m = mask[k // 2: k // 2 + r.shape[0]]
    r, m = r[::k], m[::k]
    step = np.linalg.norm(np.diff(r, axis=0), axis=1)
    return float(np.sum(step[m[1:] & m[:-1]]))


@pytest.mark.skipif(not KITCHEN.is_dir(), reason=f"no kitchen tracks at {KITCHEN}")
@pytest.mark.parametrize("name", sorted(p.name for p in KITCHEN.glob("*.csv"))
                         if KITCHEN.is_dir() else [])
def test_kitchen_track_is_one_constraint_of_the_right_type(name: str) -> None:
    """Real camera tracks (1-2 mm, orientation drifts of degrees, outlier frames): the
    doors are hinges and the drawers prismatic (the description-length selection)."""
    run = run_inference(load(KITCHEN / name))
    types = {s.constraint for s in run.report.segments}
    (truth,) = {t["type"] for t in _truth(KITCHEN, name)}
    assert types == {truth}, [(s.start, s.end, s.constraint) for s in run.report.segments]
    samples = run.loaded.samples
    t_s = samples.t_ns * 1e-9
    inside = np.zeros(len(samples), dtype=bool)
    for s in run.report.segments:
        inside |= (t_s >= s.start - 1e-6) & (t_s <= s.end + 1e-6)
    everything = np.ones(len(samples), dtype=bool)
    assert _path_length(samples, inside) >= 0.9 * _path_length(samples, everything)
