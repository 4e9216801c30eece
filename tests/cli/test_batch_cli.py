"""``cgi batch`` end to end on copies of the bundled sample recordings: inputs (folder,
glob, file), one report per recording, summary.json, failures, --skip-existing, --jobs,
duplicate stems, temporary files, --scheduler without Dask."""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

import pytest

from cgi_infer.api import infer
from cgi_infer.cli.main import main

SAMPLE_DATA = Path(__file__).resolve().parents[2] / "sample_data"
TRUTH = {e["file"]: e for e in json.loads((SAMPLE_DATA / "truth.json").read_text("utf-8"))}


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``cgi ARGV`` in this process: (exit code, stdout, stderr)."""
    capsys.readouterr()
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def copy_sample(name: str, dest: Path, new_stem: str | None = None) -> Path:
    """Copy ``sample_data/name`` and its sibling config into ``dest`` (created)."""
    dest.mkdir(parents=True, exist_ok=True)
    src = SAMPLE_DATA / name
    stem = new_stem or src.stem
    rec = dest / f"{stem}{src.suffix}"
    shutil.copyfile(src, rec)
    shutil.copyfile(SAMPLE_DATA / f"{src.stem}.yaml", dest / f"{stem}.yaml")
    return rec


def truth_types(name: str) -> list[str]:
    return [s["type"] for s in TRUTH[name]["segments"]]


def summary(out: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads((out / "summary.json").read_text("utf-8"))
    return doc


def rows(doc: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Summary rows by recording file name."""
    return {Path(r["recording"]).name: r for r in doc["recordings"]}


def assert_only(out: Path, stems: set[str]) -> None:
    """``out`` holds exactly ``<stem>.json`` per stem plus summary.json (no temp files)."""
    assert {p.name for p in out.iterdir()} == {f"{s}.json" for s in stems} | {"summary.json"}


def test_folder_glob_and_file_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "recs"
    copy_sample("fixed_point.mcap", folder)
    copy_sample("prismatic.mcap", folder / "nested")  # folders are searched recursively
    copy_sample("planar.mcap", tmp_path / "more")
    single = copy_sample("point_on_plane.mcap", tmp_path / "single")
    out = tmp_path / "reports"  # created by the batch
    code, stdout, err = run(
        ["batch", str(folder), str(tmp_path / "more" / "*.mcap"), str(single),
         "--out", str(out), "--jobs", "1"],
        capsys,
    )
    assert code == 0, err
    assert stdout == ""
    stems = {"fixed_point", "prismatic", "planar", "point_on_plane"}
    assert_only(out, stems)

    doc = summary(out)
    assert (doc["n_recordings"], doc["n_ok"], doc["n_failed"], doc["n_skipped"]) == (4, 4, 0, 0)
    assert doc["schema_version"] == 1
    assert doc["interrupted"] is False
    assert doc["config"] is None
    by_name = rows(doc)
    assert set(by_name) == {f"{s}.mcap" for s in stems}
    for name, row in by_name.items():
        stem = Path(name).stem
        assert row["status"] == "ok"
        assert row["error"] is None
        assert Path(row["report"]) == out / f"{stem}.json"
        assert row["constraints"] == truth_types(name)
        assert row["n_segments"] == len(truth_types(name))
        report = json.loads((out / f"{stem}.json").read_text("utf-8"))
        assert report["recording"] == row["recording"]
        assert report["config"] == str(Path(row["recording"]).with_suffix(".yaml"))
        assert [s["constraint"] for s in report["segments"]] == row["constraints"]
    # a batch report is the report `cgi infer` / the API gives for that recording
    assert json.loads((out / "point_on_plane.json").read_text("utf-8")) == infer(
        single
    ).to_dict()
    assert f"cgi: wrote {out / 'summary.json'}" in err
    assert "4 ok, 0 failed, 0 skipped" in err


def test_bad_recording_is_recorded_and_the_batch_goes_on(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "recs"
    copy_sample("fixed_point.mcap", folder)
    (folder / "broken.mcap").write_text("not an mcap file\n", "utf-8")
    (folder / "z_empty.bag").write_bytes(b"")
    out = tmp_path / "out"
    code, _, err = run(["batch", str(folder), "--out", str(out), "--jobs", "1"], capsys)
    assert code == 1
    assert "Traceback" not in err
    assert_only(out, {"fixed_point"})
    doc = summary(out)
    assert (doc["n_recordings"], doc["n_ok"], doc["n_failed"]) == (3, 1, 2)
    by_name = rows(doc)
    assert by_name["fixed_point.mcap"]["status"] == "ok"
    for name in ("broken.mcap", "z_empty.bag"):
        row = by_name[name]
        assert row["status"] == "failed"
        assert name in row["error"]
        assert "internal error" not in row["error"]
        assert row["n_segments"] is None
        assert row["constraints"] == []
        assert name in err  # the progress lines name the failures
    assert "1 ok, 2 failed, 0 skipped" in err


def test_skip_existing_keeps_existing_reports_untouched(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "recs"
    copy_sample("fixed_point.mcap", folder)
    copy_sample("prismatic.mcap", folder)
    out = tmp_path / "out"
    out.mkdir()
    existing = out / "fixed_point.json"
    existing.write_text('{"kept": true}\n', "utf-8")
    os.utime(existing, ns=(1_600_000_000_000_000_000, 1_600_000_000_000_000_000))
    before = existing.stat().st_mtime_ns

    code, _, err = run(
        ["batch", str(folder), "--out", str(out), "--skip-existing", "--jobs", "1"], capsys
    )
    assert code == 0, err
    assert existing.read_text("utf-8") == '{"kept": true}\n'
    assert existing.stat().st_mtime_ns == before
    doc = summary(out)
    by_name = rows(doc)
    assert by_name["fixed_point.mcap"]["status"] == "skipped"
    assert by_name["prismatic.mcap"]["status"] == "ok"
    assert (doc["n_ok"], doc["n_failed"], doc["n_skipped"]) == (1, 0, 1)
    assert_only(out, {"fixed_point", "prismatic"})

    # without the flag the report is redone
    code, _, err = run(["batch", str(folder / "fixed_point.mcap"), "--out", str(out), "-q",
                        "--jobs", "1"], capsys)
    assert (code, err) == (0, "")
    assert json.loads(existing.read_text("utf-8"))["segments"][0]["constraint"] == "fixed_point"


def test_jobs_2_gives_the_same_reports_as_jobs_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "recs"
    copy_sample("fixed_point.mcap", folder)
    copy_sample("axial_rotation.mcap", folder)
    (folder / "broken.mcap").write_bytes(b"\x89MCAP0\r\n")  # magic and nothing else
    docs = {}
    for jobs in (1, 2):
        out = tmp_path / f"out{jobs}"
        code, _, err = run(["batch", str(folder), "--out", str(out), "--jobs", str(jobs)],
                           capsys)
        assert code == 1, err
        assert_only(out, {"fixed_point", "axial_rotation"})
        docs[jobs] = summary(out)
    for stem in ("fixed_point", "axial_rotation"):
        assert (tmp_path / "out1" / f"{stem}.json").read_bytes() == (
            tmp_path / "out2" / f"{stem}.json"
        ).read_bytes()

    def strip(doc: dict[str, Any], out: Path) -> list[dict[str, Any]]:
        return [{k: v for k, v in r.items() if k not in ("seconds", "report")}
                | {"report": Path(r["report"]).relative_to(out).as_posix()}
                for r in doc["recordings"]]

    assert strip(docs[1], tmp_path / "out1") == strip(docs[2], tmp_path / "out2")
    assert rows(docs[2])["broken.mcap"]["status"] == "failed"


@pytest.mark.parametrize("layout", ["two_folders", "two_formats"])
def test_duplicate_stems_are_a_clear_error(
    layout: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if layout == "two_folders":
        a = copy_sample("fixed_point.mcap", tmp_path / "a", "take")
        b = copy_sample("prismatic.mcap", tmp_path / "b", "take")
        inputs = [str(tmp_path / "a"), str(tmp_path / "b")]
    else:
        a = copy_sample("fixed_point.mcap", tmp_path / "a", "take")
        b = copy_sample("eraser_wide.csv", tmp_path / "a", "take")
        inputs = [str(tmp_path / "a")]
    out = tmp_path / "out"
    code, _, err = run(["batch", *inputs, "--out", str(out), "--jobs", "1"], capsys)
    assert code == 1
    (line,) = err.splitlines()
    assert line.startswith("cgi: error: ")
    assert "take.json" in line and str(a) in line and str(b) in line
    assert not out.exists() or list(out.iterdir()) == []


def test_a_recording_named_summary_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = copy_sample("fixed_point.mcap", tmp_path / "recs", "summary")
    out = tmp_path / "out"
    code, _, err = run(["batch", str(rec), "--out", str(out)], capsys)
    assert code == 2
    assert "summary" in err
    assert not (out / "summary.json").exists()


@pytest.mark.parametrize("pattern", ["nothing_here/*.mcap", "missing.mcap"])
def test_inputs_that_match_nothing(
    pattern: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    item = str(tmp_path / pattern)
    code, _, err = run(["batch", item, "--out", str(tmp_path / "out")], capsys)
    assert code == 1
    (line,) = err.splitlines()
    assert line.startswith("cgi: error: ") and item in line


def test_empty_folder_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("nothing\n", "utf-8")
    code, _, err = run(["batch", str(tmp_path / "empty"), "--out", str(tmp_path / "out")],
                       capsys)
    assert code == 1
    (line,) = err.splitlines()
    assert "no recordings found" in line


def test_quiet_batch_is_silent_and_leaves_no_temp_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = copy_sample("fixed_point.mcap", tmp_path / "recs")
    out = tmp_path / "out"
    code, stdout, err = run(["batch", str(rec), "--out", str(out), "-q", "--jobs", "1"],
                            capsys)
    assert (code, stdout, err) == (0, "", "")
    assert_only(out, {"fixed_point"})
    assert sorted(p.name for p in rec.parent.iterdir()) == ["fixed_point.mcap",
                                                            "fixed_point.yaml"]


def test_scheduler_without_dask_says_how_to_install_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # Dask absent: a None entry in sys.modules makes `import dask.distributed` raise
    # ImportError exactly as when it is not installed (works whether or not it is).
    for name in ("dask", "dask.distributed", "distributed"):
        monkeypatch.setitem(sys.modules, name, None)
    rec = copy_sample("fixed_point.mcap", tmp_path / "recs")
    out = tmp_path / "out"
    code, _, err = run(
        ["batch", str(rec), "--out", str(out), "--scheduler", "tcp://127.0.0.1:8786", "-q"],
        capsys,
    )
    assert code == 1
    (line,) = err.splitlines()
    assert line.startswith("cgi: error: ")
    assert "pip install 'cgi-infer[dask]'" in line
    assert not (out / "fixed_point.json").exists()


def test_progress_states_a_rate_and_an_eta() -> None:
    """Each progress line (plain, not a terminal) ends with elapsed time, rate and ETA."""
    import re
    import time

    from cgi_infer.batch import TaskResult
    from cgi_infer.cli.batch import Progress

    progress = Progress(4, quiet=False)
    progress.start = time.perf_counter() - 2.0  # two recordings in 2 s: 1 rec/s, 2 s left
    progress.done = 2
    text = progress.rate_and_eta()
    assert re.fullmatch(r"2\.\d s, 1\.00 rec/s, ETA 2\.0 s", text), text
    fresh = Progress(3, quiet=False)
    assert fresh.rate_and_eta().endswith("ETA -")
    assert TaskResult is not None
