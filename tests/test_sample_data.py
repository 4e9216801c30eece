"""CI regression: every bundled sample recording through ``cgi infer`` (the real CLI)
against its golden report, and the goldens against the simulation truth.

Regenerate goldens after an intended change: ``python sample_data/generate.py --goldens``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

import cgi_infer.cli.commands  # noqa: F401  (registers the commands)
from cgi_infer.cli.main import app
from cgi_infer.core.evaluate import geometric_errors

SAMPLE_DATA = Path(__file__).resolve().parents[1] / "sample_data"
TRUTH = json.loads((SAMPLE_DATA / "truth.json").read_text(encoding="utf-8"))
ENTRIES = {entry["file"]: entry for entry in TRUTH}

# Tolerances between a fresh run and the golden report (same code, same data: they
# only absorb floating-point differences between machines and library versions).
TIME_TOL_S = 0.05
GOLDEN_TOL = {"deg": 0.05, "mm": 0.05}
# Tolerances against the simulation truth: looser than the core's recovery targets
# (tests/core) because the samples are short (about 4 s) and recorded at 100 Hz.
TRUTH_TOL = {"deg": 1.0, "mm": 2.0}


def _check_params(truth: dict[str, Any], got: dict[str, Any], tol: dict[str, float]) -> None:
    errors = geometric_errors(truth, got)
    assert errors, "no comparable parameters"
    for name, value in errors.items():
        limit = tol["deg"] if name.endswith("_deg") else tol["mm"]
        if name == "axis_point_world_mm":
            continue  # points along an axis are compared through the line distance
        assert value <= limit, f"{name} = {value:.4f} (limit {limit})"


def _iou(a: tuple[float, float], b: tuple[float, float]) -> float:
    inter = max(0.0, min(a[1], b[1]) - max(a[0], b[0]))
    return inter / (max(a[1], b[1]) - min(a[0], b[0]))


@pytest.fixture(scope="module")
def runner() -> CliRunner:
    return CliRunner()


@pytest.mark.parametrize("file", sorted(ENTRIES))
def test_sample_recording_matches_golden_and_truth(
    file: str, runner: CliRunner, tmp_path: Path
) -> None:
    recording = SAMPLE_DATA / file
    stem = recording.stem if recording.suffix else recording.name
    golden = json.loads((SAMPLE_DATA / "expected" / f"{stem}.json").read_text(encoding="utf-8"))
    out = tmp_path / f"{stem}.json"
    result = runner.invoke(app, ["infer", str(recording), "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text(encoding="utf-8"))

    assert report["schema_version"] == 1
    assert report["selection"] == golden["selection"]
    got, want = report["segments"], golden["segments"]
    assert [s["constraint"] for s in got] == [s["constraint"] for s in want]
    for g, w in zip(got, want, strict=True):
        assert abs(g["start"] - w["start"]) <= TIME_TOL_S
        assert abs(g["end"] - w["end"]) <= TIME_TOL_S
        assert g["votes"] == pytest.approx(w["votes"], abs=max(3, 0.01 * w["n_samples"]))
        _check_params(w["parameters"], g["parameters"], GOLDEN_TOL)

    truth_segments = ENTRIES[file]["segments"]
    assert [s["type"] for s in truth_segments] == [s["constraint"] for s in got]
    for t, g in zip(truth_segments, got, strict=True):
        # Segmentation targets (issue 4): boundaries within 0.1 s, IoU >= 0.9.
        assert abs(g["start"] - t["start"]) <= 0.1 and abs(g["end"] - t["end"]) <= 0.1
        assert _iou((t["start"], t["end"]), (g["start"], g["end"])) >= 0.9
        _check_params(t["params"], g["parameters"], TRUTH_TOL)


def test_every_sample_has_config_truth_and_golden() -> None:
    recordings = [p for p in SAMPLE_DATA.iterdir() if p.suffix in (".mcap", ".bag", ".csv")]
    assert {p.name for p in recordings} == set(ENTRIES)
    for p in recordings:
        assert (SAMPLE_DATA / f"{p.stem}.yaml").is_file()
        assert (SAMPLE_DATA / "expected" / f"{p.stem}.json").is_file()
    total = sum(f.stat().st_size for f in SAMPLE_DATA.rglob("*") if f.is_file())
    assert total < 5 * 2**20, f"sample_data is {total / 2**20:.1f} MiB (limit 5 MiB)"


def _can_win(candidate: dict[str, Any]) -> bool:
    return "excluded" not in candidate


@pytest.mark.parametrize("file", sorted(ENTRIES))
def test_golden_winners_and_runners_up_converged(file: str) -> None:
    """Issue 9: no fit stopped at its budget decides a golden. The winner and the
    runner-up (the best-voted other candidate that can win, when it has any votes)
    converged; every candidate that did not is marked ``excluded`` with the reason, and
    one whose geometry the motion does not determine says so."""
    stem = Path(file).stem if Path(file).suffix else file
    golden = json.loads((SAMPLE_DATA / "expected" / f"{stem}.json").read_text(encoding="utf-8"))
    for seg in golden["segments"]:
        cands = {c["constraint"]: c for c in seg["candidates"]}
        assert cands[seg["constraint"]]["fit"]["success"], seg["constraint"]
        for c in cands.values():
            assert c["fit"]["success"] or "did not converge" in c["excluded"]
        others = sorted((c for c in cands.values() if c["constraint"] != seg["constraint"]),
                        key=lambda c: -seg["votes"][c["constraint"]])
        contenders = [c for c in others if _can_win(c) or "not determined" not in
                      c.get("excluded", "")]
        if contenders and seg["votes"][contenders[0]["constraint"]] > 0:
            runner_up = contenders[0]
            assert runner_up["fit"]["success"], (seg["constraint"], runner_up["constraint"],
                                                 runner_up["fit"]["message"])
