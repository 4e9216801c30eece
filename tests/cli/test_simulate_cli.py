"""``cgi simulate`` end to end: recordings in every format with sibling configs, the
truth file of docs/format.md, `cgi infer` finding the simulated constraints,
--count, merging of truth entries across runs, sessions with dropouts, usage errors."""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from cgi_infer.cli.main import main
from cgi_infer.core.constraint_types import PAPER_CONSTRAINT_TYPES
from tests.contract import CONTRACT_PARAMETERS, DIRECTION_PARAMETERS

# docs/format.md: parameter names by constraint type
PARAMS = CONTRACT_PARAMETERS
DIRECTIONS = DIRECTION_PARAMETERS
# format -> where `cgi simulate --name demo` puts it (a directory when the name has no dot)
# With several formats every recording gets its own stem (demo_<format>).
FORMATS = {
    "mcap": "demo_mcap.mcap",
    "mcap-ros1": "demo_mcap_ros1.mcap",
    "ros1bag": "demo_ros1bag.bag",
    "ros2bag": "demo_ros2bag",
    "csv": "demo_csv.csv",
    "csv-topics": "demo_csv_topics",
}
SMALL = ["--rate", "100", "--ft-rate", "200"]  # fewer samples, quicker runs


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``cgi ARGV`` in this process: (exit code, stdout, stderr)."""
    capsys.readouterr()
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def read_truth(path: Path) -> list[dict[str, Any]]:
    data = json.loads(path.read_text("utf-8"))
    assert isinstance(data, list)
    return data


def check_entry(entry: dict[str, Any], folder: Path, types: list[str], tool: str) -> None:
    """One truth entry against docs/format.md ("Truth file") and the files beside it."""
    assert {"file", "config", "tool", "segments"} <= set(entry)
    assert entry["tool"] == tool
    assert (folder / entry["file"]).exists()
    config = yaml.safe_load((folder / entry["config"]).read_text("utf-8"))
    assert config["tool"] == tool
    assert "object_pose_topic" in config
    segs = entry["segments"]
    assert [s["type"] for s in segs] == types
    ends = [t for s in segs for t in (s["start"], s["end"])]
    assert ends == sorted(ends) and len(set(ends)) == len(ends)  # in time order, disjoint
    assert ends[0] > 1e9  # epoch-clock stamps, float seconds
    for s in segs:
        assert set(s) >= {"start", "end", "type", "params"}
        assert set(s["params"]) == PARAMS[s["type"]]
        for key, value in s["params"].items():
            arr = np.asarray(value, dtype=float)
            assert np.all(np.isfinite(arr))
            if key in DIRECTIONS:
                assert np.linalg.norm(arr) == pytest.approx(1.0, abs=1e-9)
            elif key != "plane_offset" and key != "radius":
                assert arr.shape == (3,)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, str, str]:
    """One recording (drawer then eraser) written in every format."""
    out = tmp_path_factory.mktemp("sim")
    argv = ["simulate", "--out", str(out), "--type", "prismatic", "--type", "planar",
            "--seed", "3", *SMALL]
    for fmt in FORMATS:
        argv += ["--format", fmt]
    err = io.StringIO()
    stdout = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(stdout):
        code = main(argv)
    return out, code, stdout.getvalue(), err.getvalue()


def test_every_format_with_sibling_configs_and_truth(
    simulated: tuple[Path, int, str, str],
) -> None:
    out, code, stdout, err = simulated
    assert code == 0, err
    assert stdout == ""
    truth = read_truth(out / "truth.json")
    assert sorted(e["file"] for e in truth) == sorted(FORMATS.values())
    for fmt, name in FORMATS.items():
        path = out / name
        assert path.is_dir() == (fmt in ("ros2bag", "csv-topics"))
        assert f"cgi: wrote {path}" in err
        entry = next(e for e in truth if e["file"] == name)
        # the config cgi infer picks up: <stem>.yaml beside a file, <dir>.yaml beside a dir
        stem = path.stem if path.suffix else path.name
        assert entry["config"] == f"{stem}.yaml"
        check_entry(entry, out, ["prismatic", "planar"], "instrumented_tongs")
    # all formats hold the same demonstration
    first = truth[0]["segments"]
    assert all(e["segments"] == first for e in truth)
    assert f"cgi: wrote {out / 'truth.json'}" in err


@pytest.mark.parametrize("name", ["demo_mcap.mcap", "demo_csv.csv"])
def test_cgi_infer_finds_the_simulated_constraints(
    name: str, simulated: tuple[Path, int, str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    out, code, _, _ = simulated
    assert code == 0
    entry = next(e for e in read_truth(out / "truth.json") if e["file"] == name)
    code, stdout, err = run(["infer", str(out / name), "-q", "--jobs", "1"], capsys)
    assert code == 0, err
    report = json.loads(stdout)
    assert report["config"] == str(out / entry["config"])
    assert [s["constraint"] for s in report["segments"]] == [s["type"] for s in entry["segments"]]
    for got, want in zip(report["segments"], entry["segments"], strict=True):
        inter = min(got["end"], want["end"]) - max(got["start"], want["start"])
        union = max(got["end"], want["end"]) - min(got["start"], want["start"])
        assert inter / union > 0.8


def test_count_makes_one_recording_per_seed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run(["simulate", "--out", str(tmp_path), "--type", "fixed_point", "--gentle",
                        "--count", "2", "--seed", "5", "--name", "take", *SMALL], capsys)
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "take_5.mcap", "take_5.yaml", "take_6.mcap", "take_6.yaml", "truth.json"]
    truth = read_truth(tmp_path / "truth.json")
    assert [e["file"] for e in truth] == ["take_5.mcap", "take_6.mcap"]
    for e in truth:
        check_entry(e, tmp_path, ["fixed_point"], "instrumented_tongs")
    # different seeds, different demonstrations
    assert truth[0]["segments"] != truth[1]["segments"]
    assert (tmp_path / "take_5.mcap").read_bytes() != (tmp_path / "take_6.mcap").read_bytes()


def test_same_seed_same_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for sub in ("a", "b"):
        code, _, err = run(["simulate", "--out", str(tmp_path / sub), "--type", "planar",
                            "--gentle", "--seed", "9", "--tool", "sabre", *SMALL], capsys)
        assert code == 0, err
    a, b = (tmp_path / sub / "demo.mcap" for sub in ("a", "b"))
    assert a.read_bytes() == b.read_bytes()
    truth = read_truth(tmp_path / "a" / "truth.json")
    assert truth == read_truth(tmp_path / "b" / "truth.json")
    check_entry(truth[0], tmp_path / "a", ["planar"], "constraint_sabre")


def test_rerun_merges_truth_entries_by_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    def sim(name: str, kind: str, seed: int) -> None:
        code, _, err = run(["simulate", "--out", str(tmp_path), "--type", kind, "--gentle",
                            "--name", name, "--seed", str(seed), *SMALL], capsys)
        assert code == 0, err

    sim("a", "planar", 1)
    sim("b", "prismatic", 2)
    truth = read_truth(tmp_path / "truth.json")
    assert sorted(e["file"] for e in truth) == ["a.mcap", "b.mcap"]
    b_entry = next(e for e in truth if e["file"] == "b.mcap")
    sim("a", "axial_rotation", 3)  # same file again: its entry is replaced, b's kept
    truth = read_truth(tmp_path / "truth.json")
    assert sorted(e["file"] for e in truth) == ["a.mcap", "b.mcap"]
    a_entry = next(e for e in truth if e["file"] == "a.mcap")
    check_entry(a_entry, tmp_path, ["axial_rotation"], "instrumented_tongs")
    assert next(e for e in truth if e["file"] == "b.mcap") == b_entry


def test_truth_option_writes_elsewhere(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    truth_path = tmp_path / "labels" / "my_truth.json"
    truth_path.parent.mkdir()
    truth_path.write_text(json.dumps([{"file": "other.bag", "config": "other.yaml",
                                       "tool": "x", "segments": []}]), "utf-8")
    code, _, err = run(["simulate", "--out", str(tmp_path / "sim"), "--type", "planar",
                        "--gentle", "--truth", str(truth_path), *SMALL], capsys)
    assert code == 0, err
    assert not (tmp_path / "sim" / "truth.json").exists()
    assert [e["file"] for e in read_truth(truth_path)] == ["other.bag", "demo.mcap"]


def test_invalid_existing_truth_is_an_error_and_left_alone(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    truth_path = tmp_path / "truth.json"
    truth_path.write_text("{not json", "utf-8")
    code, _, err = run(["simulate", "--out", str(tmp_path), "--type", "planar", "--gentle",
                        *SMALL], capsys)
    assert code == 1
    error_lines = [x for x in err.splitlines() if x.startswith("cgi: error:")]
    assert len(error_lines) == 1 and str(truth_path) in error_lines[0]
    assert "Traceback" not in err
    assert truth_path.read_text("utf-8") == "{not json"


def test_failed_run_writes_no_recordings(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "truth.json").write_text("[1, 2", "utf-8")
    code, _, _ = run(["simulate", "--out", str(tmp_path), "--type", "planar", "--gentle",
                      *SMALL], capsys)
    assert code == 1
    assert [p.name for p in tmp_path.iterdir()] == ["truth.json"]


def test_recordings_get_the_usual_file_mode(
    simulated: tuple[Path, int, str, str],
) -> None:
    out = simulated[0]
    mask = os.umask(0)
    os.umask(mask)
    want = 0o666 & ~mask
    assert (out / "demo_mcap.yaml").stat().st_mode & 0o777 == want
    for name in ("demo_mcap.mcap", "demo_mcap_ros1.mcap", "demo_ros1bag.bag", "demo_csv.csv"):
        assert (out / name).stat().st_mode & 0o777 == want, name


@pytest.mark.parametrize(
    ("option", "value"),
    [("--type", "hinge"), ("--format", "hdf5"), ("--tool", "spoon")],
)
def test_bad_choices_are_usage_errors(
    option: str, value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sim"
    code, stdout, err = run(["simulate", "--out", str(out), option, value], capsys)
    assert code == 2
    assert value in err
    assert "Traceback" not in err
    assert stdout == ""
    assert not out.exists()


def test_session_with_dropouts(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(["simulate", "--out", str(tmp_path), "--session", "30", "--interactions",
                        "4", "--type", "planar", "--type", "prismatic", "--dropouts", "3",
                        "--format", "csv", "--seed", "4", *SMALL], capsys)
    assert code == 0, err
    (entry,) = read_truth(tmp_path / "truth.json")
    segs = entry["segments"]
    assert sorted(s["type"] for s in segs) == ["planar", "planar", "prismatic", "prismatic"]
    check_entry(entry, tmp_path, [s["type"] for s in segs], "instrumented_tongs")
    assert all(s["end"] - s["start"] >= 1.5 for s in segs)
    assert all(b["start"] - a["end"] >= 0.5 for a, b in itertools.pairwise(segs))
    rows = (tmp_path / "demo.csv").read_text("utf-8").splitlines()[1:]
    t = np.array([float(r.split(",", 1)[0]) for r in rows])
    duration = t[-1] - t[0]
    assert duration == pytest.approx(30.0, rel=0.1)
    # 100 Hz mocap with dropouts: fewer rows than frames, no gap longer than 30 ms + a period
    assert len(t) < round(duration * 100) + 1 - 10
    assert np.diff(t).max() <= 0.03 + 0.01 + 1e-6


def test_session_default_interactions_and_usage(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run(["simulate", "--out", str(tmp_path / "a"), "--session", "40", "--seed",
                        "1", "--tool", "sabre", *SMALL], capsys)
    assert code == 0, err
    (entry,) = read_truth(tmp_path / "a" / "truth.json")
    assert len(entry["segments"]) == 6  # 0.15 per second
    check_entry(entry, tmp_path / "a", [s["type"] for s in entry["segments"]], "constraint_sabre")
    # by default the paper's six types (the others only when named with --type)
    assert {s["type"] for s in entry["segments"]} == set(PAPER_CONSTRAINT_TYPES)
    # --interactions without --session is a usage error; nothing written
    code, stdout, err = run(["simulate", "--out", str(tmp_path / "b"), "--interactions", "3"],
                            capsys)
    assert code == 2 and "--session" in err and stdout == ""
    assert not (tmp_path / "b").exists()
