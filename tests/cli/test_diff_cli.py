"""``cgi diff``: regressions between two folders of reports, and the README's CI job."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cgi_infer.cli.main import main

REPO = Path(__file__).resolve().parents[2]
GOLDENS = REPO / "sample_data" / "expected"
STEMS = ("prismatic", "axial_rotation", "tongs_demo")


@pytest.fixture()
def folders(tmp_path: Path) -> tuple[Path, Path]:
    expected, actual = tmp_path / "expected", tmp_path / "actual"
    expected.mkdir()
    actual.mkdir()
    for stem in STEMS:
        shutil.copy(GOLDENS / f"{stem}.json", expected)
        shutil.copy(GOLDENS / f"{stem}.json", actual)
    return expected, actual


def edit(folder: Path, stem: str, change) -> None:  # type: ignore[no-untyped-def]
    path = folder / f"{stem}.json"
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(["diff", *args])
    return code, capsys.readouterr().out


def test_identical_folders_have_no_change(folders, capsys) -> None:  # type: ignore[no-untyped-def]
    code, out = run([str(folders[0]), str(folders[1])], capsys)
    assert code == 0
    assert "3 recording(s) compared, 0 change(s), 0 regression(s)" in out


def test_a_changed_type_is_a_regression(folders, capsys) -> None:  # type: ignore[no-untyped-def]
    edit(folders[1], "prismatic", lambda d: d["segments"][0].update(constraint="planar"))
    code, out = run([str(folders[0]), str(folders[1])], capsys)
    assert code == 1
    assert re.search(r"prismatic\s+0\s+type\s+REGRESSION prismatic -> planar", out), out


def rotate_axis(doc: dict, degrees: float) -> None:  # type: ignore[type-arg]
    import numpy as np

    params = doc["segments"][0]["parameters"]
    a = np.asarray(params["axis_direction_world"], float)
    perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    perp /= np.linalg.norm(perp)
    t = np.deg2rad(degrees)
    params["axis_direction_world"] = list(np.cos(t) * a + np.sin(t) * perp)


def test_a_parameter_beyond_tolerance_is_a_regression(folders, capsys) -> None:  # type: ignore[no-untyped-def]
    edit(folders[1], "axial_rotation", lambda d: rotate_axis(d, 1.0))
    code, out = run([str(folders[0]), str(folders[1])], capsys)
    assert code == 1 and "axis_direction_world_deg" in out
    code, out = run([str(folders[0]), str(folders[1]), "--deg", "2"], capsys)
    assert code == 0, out


def test_boundaries_lost_and_added_segments(folders, capsys) -> None:  # type: ignore[no-untyped-def]
    def shift(d: dict) -> None:  # type: ignore[type-arg]
        d["segments"][0]["end"] += 0.3

    edit(folders[1], "prismatic", shift)
    edit(folders[1], "tongs_demo", lambda d: d["segments"].pop(1))
    code, out = run([str(folders[0]), str(folders[1])], capsys)
    assert code == 1
    assert "end (s)" in out and "segment lost" in out
    code, out = run([str(folders[1]), str(folders[0]), "--seconds", "0.5"], capsys)
    assert code == 1 and "segment added" in out


def test_votes_and_confidence_shifts_are_listed_not_regressions(folders, capsys, tmp_path) -> None:  # type: ignore[no-untyped-def]
    def nudge(d: dict) -> None:  # type: ignore[type-arg]
        seg = d["segments"][0]
        seg["votes"][seg["constraint"]] -= 2
        seg["confidence"]["probability"] -= 0.01

    edit(folders[1], "prismatic", nudge)
    out_file = tmp_path / "changes.json"
    code, out = run([str(folders[0]), str(folders[1]), "--out", str(out_file)], capsys)
    assert code == 0 and "votes" in out and "confidence" in out
    doc = json.loads(out_file.read_text())
    assert doc["regressions"] == 0 and {c["what"] for c in doc["changes"]} == {"votes",
                                                                              "confidence"}


def test_a_missing_report_is_a_regression(folders, capsys) -> None:  # type: ignore[no-untyped-def]
    (folders[1] / "tongs_demo.json").unlink()
    code, out = run([str(folders[0]), str(folders[1])], capsys)
    assert code == 1 and "report missing" in out


def test_bad_out_suffix_and_empty_expected_folder(folders, capsys, tmp_path) -> None:  # type: ignore[no-untyped-def]
    assert main(["diff", str(folders[0]), str(folders[1]), "--out", str(tmp_path / "x.md")]) == 2
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["diff", str(empty), str(folders[1])]) == 1
    assert "no reports" in capsys.readouterr().err


def test_the_readme_ci_job_passes_on_the_sample_data(tmp_path: Path) -> None:
    """Exactly the lines of the README's CI job, run in a folder that holds the sample
    data: the project's own golden regression through the user's commands."""
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    block = re.search(r"<!-- ci-job -->\n```sh\n(.*?)```", readme, re.S)
    assert block is not None
    (tmp_path / "sample_data").symlink_to(REPO / "sample_data")
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    proc = subprocess.run(["bash", "-euo", "pipefail", "-c", block.group(1)], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 regression(s)" in proc.stdout


def test_eval_fail_under(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The goldens against the truth: every type right, so --fail-under 1 passes; a
    report whose prismatic became planar drops prismatic to 1/2 (tongs_demo holds the
    other drawer) and fails both the overall and the per-type bound."""
    truth = REPO / "sample_data" / "truth.json"
    reports = tmp_path / "reports"
    shutil.copytree(GOLDENS, reports)
    assert main(["eval", str(truth), str(reports), "--fail-under", "1",
                 "--fail-under-type", "prismatic=1"]) == 0
    edit(reports, "prismatic", lambda d: d["segments"][0].update(constraint="planar"))
    capsys.readouterr()
    assert main(["eval", str(truth), str(reports), "--fail-under", "1"]) == 1
    assert "below --fail-under: accuracy" in capsys.readouterr().err
    assert main(["eval", str(truth), str(reports), "--fail-under", "0.9"]) == 0
    assert main(["eval", str(truth), str(reports), "--fail-under-type", "prismatic=0.9"]) == 1
    assert "prismatic accuracy" in capsys.readouterr().err
    assert main(["eval", str(truth), str(reports), "--fail-under-type", "planar=1"]) == 0
    assert main(["eval", str(truth), str(reports), "--fail-under-type", "planar"]) == 2


def test_tables_show_seconds_from_the_recordings_start(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    """cgi eval's table and cgi infer's summary give times from the recording's start
    (the JSON keeps the absolute stamps and states the start)."""
    truth = REPO / "sample_data" / "truth.json"
    reports = tmp_path / "reports"
    shutil.copytree(GOLDENS, reports)
    edit(reports, "prismatic", lambda d: d["segments"][0].update(constraint="planar"))
    golden = json.loads((GOLDENS / "prismatic.json").read_text())
    start = golden["recording_start"]
    assert start > 1e9  # an epoch clock
    capsys.readouterr()
    main(["eval", str(truth), str(reports)])
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("prismatic.mcap"))
    shown = float(row.split()[2])  # the truth segment's start
    entry = next(e for e in json.loads(truth.read_text()) if e["file"] == "prismatic.mcap")
    assert shown == pytest.approx(entry["segments"][0]["start"] - start, abs=1e-3)
    assert "from each recording's start" in out
    assert main(["infer", str(REPO / "sample_data" / "prismatic.mcap")]) == 0
    err = capsys.readouterr().err
    assert f"times in s from its start, {start:.3f} s" in err
    line = next(x for x in err.splitlines() if x.strip().startswith("0 "))
    assert float(line.split()[1]) == pytest.approx(golden["segments"][0]["start"] - start,
                                                   abs=1e-3)
