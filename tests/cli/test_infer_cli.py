"""``cgi infer`` end to end on the bundled sample recordings (copies in tmp_path where a
file is written or changed): stdout/stderr discipline, report formats, windows, configs,
bad inputs (one error line, exit 1, no partial or temporary output files)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from cgi_infer.api import infer, load
from cgi_infer.cli.main import main

SAMPLE_DATA = Path(__file__).resolve().parents[2] / "sample_data"
CONFIGS = Path(__file__).resolve().parents[2] / "src" / "cgi_infer" / "configs"
TRUTH = {e["file"]: e for e in json.loads((SAMPLE_DATA / "truth.json").read_text("utf-8"))}
TONGS = SAMPLE_DATA / "tongs_demo.mcap"
SMALL = SAMPLE_DATA / "fixed_point.mcap"  # one interaction, the quickest sample
PERIOD_S = 0.01  # the samples' mocap rate is 100 Hz (sample_data/generate.py)


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``cgi ARGV`` in this process: (exit code, stdout, stderr)."""
    capsys.readouterr()
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_error_line(err: str, *names: str) -> str:
    """Exactly one stderr line, ``cgi: error: ...``, naming every one of ``names``."""
    lines = err.splitlines()
    assert len(lines) == 1, f"expected one stderr line, got:\n{err}"
    line = lines[0]
    assert line.startswith("cgi: error: "), line
    assert "Traceback" not in err
    for name in names:
        assert name in line, f"{name!r} not in {line!r}"
    return line


def copy_sample(stem_file: str, dest: Path, new_stem: str | None = None,
                with_config: bool = True) -> Path:
    """Copy a sample recording (and its sibling config) into ``dest``."""
    src = SAMPLE_DATA / stem_file
    stem = new_stem or src.stem
    rec = dest / f"{stem}{src.suffix}"
    shutil.copyfile(src, rec)
    if with_config:
        shutil.copyfile(SAMPLE_DATA / f"{src.stem}.yaml", dest / f"{stem}.yaml")
    return rec


@pytest.fixture(scope="module")
def tongs_t_ns() -> np.ndarray:
    """The valid sample stamps of tongs_demo (ns), read through the library."""
    return load(TONGS).samples.t_ns.copy()


@pytest.fixture(scope="module")
def tongs_truth() -> list[dict[str, Any]]:
    segments: list[dict[str, Any]] = TRUTH["tongs_demo.mcap"]["segments"]
    return segments


# --------------------------------------------------------------------------- output


def test_stdout_is_only_the_json_report_and_summary_on_stderr(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code, out, err = run(["infer", str(TONGS), "--jobs", "1"], capsys)
    assert code == 0, err
    doc = json.loads(out)  # the whole of stdout is one JSON document
    assert doc == infer(TONGS).to_dict()
    assert doc["recording"] == str(TONGS)
    assert [s["constraint"] for s in doc["segments"]] == [
        s["type"] for s in TRUTH["tongs_demo.mcap"]["segments"]
    ]
    # the summary table and the config source are on stderr
    assert f"config {SAMPLE_DATA / 'tongs_demo.yaml'}" in err
    assert "3 segment(s)" in err
    for seg in doc["segments"]:
        assert seg["constraint"] in err


def test_out_json_and_yaml_files_hold_the_same_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    j, y, yml = tmp_path / "r.json", tmp_path / "r.yaml", tmp_path / "r.yml"
    for path in (j, y, yml):
        code, out, err = run(["infer", str(SMALL), "--out", str(path), "--jobs", "1"], capsys)
        assert code == 0, err
        assert out == ""
        assert f"cgi: wrote {path}" in err
    from_json = json.loads(j.read_text("utf-8"))
    with pytest.raises(json.JSONDecodeError):
        json.loads(y.read_text("utf-8"))  # really YAML, not JSON written under .yaml
    assert yaml.safe_load(y.read_text("utf-8")) == from_json
    assert yaml.safe_load(yml.read_text("utf-8")) == from_json
    assert from_json["segments"][0]["constraint"] == "fixed_point"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "r.yaml", "r.yml"]


def test_format_yaml_on_stdout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(["infer", str(SMALL), "--format", "yaml", "-q", "--jobs", "1"], capsys)
    assert code == 0, err
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)
    assert yaml.safe_load(out) == infer(SMALL).to_dict()


def test_quiet_leaves_stderr_empty(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(["infer", str(SMALL), "--quiet", "--jobs", "1"], capsys)
    assert code == 0
    assert err == ""
    json.loads(out)
    code, out, err = run(
        ["infer", str(SMALL), "-q", "--out", str(tmp_path / "r.json"), "--jobs", "1"], capsys
    )
    assert (code, out, err) == (0, "", "")
    assert (tmp_path / "r.json").is_file()


def test_verbose_lists_every_candidate(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(["infer", str(SMALL), "-v", "--jobs", "1"], capsys)
    assert code == 0
    doc = json.loads(out)
    line = next(x for x in err.splitlines() if "segment 0 votes" in x)
    for cand in doc["segments"][0]["candidates"]:
        assert f"{cand['constraint']} {cand['eligible']} " in line


def test_jobs_1_and_2_give_identical_reports(capsys: pytest.CaptureFixture[str]) -> None:
    code1, out1, _ = run(["infer", str(TONGS), "-q", "--jobs", "1"], capsys)
    code2, out2, _ = run(["infer", str(TONGS), "-q", "--jobs", "2"], capsys)
    assert code1 == code2 == 0
    assert len(json.loads(out1)["segments"]) == 3
    assert out1 == out2


# --------------------------------------------------------------------------- segments


def test_whole_gives_one_segment_spanning_the_recording(
    tongs_t_ns: np.ndarray, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run(["infer", str(TONGS), "--whole", "-q", "--jobs", "1"], capsys)
    assert code == 0, err
    doc = json.loads(out)
    assert len(doc["segments"]) == 1
    seg = doc["segments"][0]
    assert seg["start"] == pytest.approx(tongs_t_ns[0] * 1e-9, abs=1e-6)
    assert seg["end"] == pytest.approx(tongs_t_ns[-1] * 1e-9, abs=1e-6)
    assert seg["n_samples"] == len(tongs_t_ns)
    assert doc["segmentation"]["method"] == "whole"


def _ns(text: str, origin_ns: int = 0) -> int:
    """Seconds written in decimal -> integer ns, exactly."""
    return origin_ns + int(Decimal(text) * 10**9)


def _check_window(seg: dict[str, Any], start: str, end: str, t_ns: np.ndarray, kind: str,
                  origin_ns: int = 0) -> None:
    """``seg`` spans the samples with stamps in [start, end] (both ends included)."""
    inside = t_ns[(t_ns >= _ns(start, origin_ns)) & (t_ns <= _ns(end, origin_ns))]
    assert seg["n_samples"] == inside.size
    assert seg["start"] == pytest.approx(inside[0] * 1e-9, abs=1e-6)
    assert seg["end"] == pytest.approx(inside[-1] * 1e-9, abs=1e-6)
    # the first / last sample inside the window: within one sample period of its ends
    assert _ns(start, origin_ns) * 1e-9 - 1e-6 <= seg["start"]
    assert seg["start"] <= _ns(start, origin_ns) * 1e-9 + PERIOD_S + 1e-6
    assert _ns(end, origin_ns) * 1e-9 - PERIOD_S - 1e-6 <= seg["end"]
    assert seg["end"] <= _ns(end, origin_ns) * 1e-9 + 1e-6
    assert seg["constraint"] == kind


def test_absolute_windows_give_their_spans_and_constraints(
    tongs_t_ns: np.ndarray, tongs_truth: list[dict[str, Any]],
    capsys: pytest.CaptureFixture[str],
) -> None:
    # inside the hinge and the pen-on-paper interactions (0.3 s from the truth's ends),
    # given in reverse order: the report lists them in time order
    hinge, pen = tongs_truth[0], tongs_truth[2]
    wins = [(f"{t['start'] + 0.3:.2f}", f"{t['end'] - 0.3:.2f}") for t in (pen, hinge)]
    argv = ["infer", str(TONGS), "-q", "--jobs", "1"]
    for a, b in wins:
        argv += ["--window", f"{a}:{b}"]
    code, out, err = run(argv, capsys)
    assert code == 0, err
    segs = json.loads(out)["segments"]
    assert len(segs) == 2
    _check_window(segs[0], *wins[1], tongs_t_ns, hinge["type"])
    _check_window(segs[1], *wins[0], tongs_t_ns, pen["type"])


def test_relative_window_counts_from_the_first_sample(
    tongs_t_ns: np.ndarray, tongs_truth: list[dict[str, Any]],
    capsys: pytest.CaptureFixture[str],
) -> None:
    drawer = tongs_truth[1]
    t0 = tongs_t_ns[0] * 1e-9
    a, b = f"{drawer['start'] + 0.3 - t0:.2f}", f"{drawer['end'] - 0.3 - t0:.2f}"
    code, out, err = run(
        ["infer", str(TONGS), "-q", "--jobs", "1", "--window", f"+{a}:+{b}"], capsys
    )
    assert code == 0, err
    doc = json.loads(out)
    assert doc["segmentation"]["relative"] is True
    (seg,) = doc["segments"]
    _check_window(seg, a, b, tongs_t_ns, drawer["type"], origin_ns=int(tongs_t_ns[0]))


def test_window_ends_on_sample_stamps_are_included(
    tongs_t_ns: np.ndarray, capsys: pytest.CaptureFixture[str]
) -> None:
    # both ends fall exactly on sample stamps (100 Hz, epoch clock)
    start, end = "1700000019.95", "1700000020.95"
    assert _ns(start) in tongs_t_ns and _ns(end) in tongs_t_ns
    code, out, err = run(
        ["infer", str(TONGS), "-q", "--jobs", "1", "--window", f"{start}:{end}"], capsys
    )
    assert code == 0, err
    (seg,) = json.loads(out)["segments"]
    expected = tongs_t_ns[(tongs_t_ns >= _ns(start)) & (tongs_t_ns <= _ns(end))]
    assert seg["n_samples"] == expected.size == 101
    assert seg["start"] == pytest.approx(_ns(start) * 1e-9, abs=1e-6)


@pytest.mark.parametrize(
    ("windows", "said"),
    [
        (["+1:5"], "'+1:5'"),  # one end relative, the other not
        (["1:+5"], "'1:+5'"),
        (["+1:+5", "1700000001:1700000005"], "--window"),  # relative and absolute mixed
        (["3"], "'3'"),
        (["a:b"], "'a:b'"),
    ],
)
def test_malformed_windows_are_usage_errors(
    windows: list[str], said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.json"
    argv = ["infer", str(SMALL), "--out", str(out)]
    for w in windows:
        argv += ["--window", w]
    code, stdout, err = run(argv, capsys)
    assert code == 2
    assert said in err
    assert "Traceback" not in err
    assert stdout == ""
    assert not out.exists()


def test_whole_and_window_exclude_each_other(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(["infer", str(SMALL), "--whole", "--window", "+1:+2"], capsys)
    assert code == 2
    assert "--whole" in err


@pytest.mark.parametrize(
    ("window", "words"),
    [
        ("+3:+1", ["end must be after start"]),
        ("+2:+2", ["end must be after start"]),
        ("+1:+1.05", ["samples"]),  # five samples at 100 Hz
        ("+100:+200", ["0 valid samples"]),  # after the recording's end
    ],
)
def test_empty_or_reversed_windows_are_data_errors(
    window: str, words: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.json"
    code, stdout, err = run(["infer", str(SMALL), "--window", window, "--out", str(out)], capsys)
    assert code == 1
    line = assert_one_error_line(err.replace(_config_line(), ""), str(SMALL), *words)
    assert "window" in line
    assert stdout == ""
    assert list(tmp_path.iterdir()) == []


def _config_line() -> str:
    return f"cgi: {SMALL}: config {SAMPLE_DATA / 'fixed_point.yaml'}\n"


# --------------------------------------------------------------------------- configs


def test_tool_sabre_on_a_tongs_recording_names_the_missing_topic(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sabre = yaml.safe_load((CONFIGS / "constraint_sabre.yaml").read_text("utf-8"))
    out = tmp_path / "r.json"
    code, stdout, err = run(["infer", str(TONGS), "--tool", "sabre", "-q", "--out", str(out)],
                            capsys)
    assert code == 1
    line = assert_one_error_line(err, str(TONGS), sabre["object_pose_topic"])
    assert "not in the recording" in line
    assert stdout == ""
    assert not out.exists()


def test_config_source_default_sibling_and_explicit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = copy_sample("fixed_point.mcap", tmp_path, "take", with_config=False)
    # no sibling: the default tool config, said on stderr and in the report
    code, out, err = run(["infer", str(rec), "--jobs", "1"], capsys)
    assert code == 0, err
    assert f"cgi: {rec}: config default:instrumented_tongs" in err.splitlines()
    assert json.loads(out)["config"] == "default:instrumented_tongs"

    # a sibling take.yaml is used (its tool name shows it)
    cfg = yaml.safe_load((SAMPLE_DATA / "fixed_point.yaml").read_text("utf-8"))
    sibling = tmp_path / "take.yaml"
    sibling.write_text(yaml.safe_dump(dict(cfg, tool="sibling_tongs")), "utf-8")
    code, out, err = run(["infer", str(rec), "--jobs", "1"], capsys)
    assert code == 0, err
    assert f"cgi: {rec}: config {sibling}" in err.splitlines()
    doc = json.loads(out)
    assert (doc["config"], doc["tool"]) == (str(sibling), "sibling_tongs")

    # --config wins over the sibling
    explicit = tmp_path / "other.yaml"
    explicit.write_text(yaml.safe_dump(dict(cfg, tool="explicit_tongs")), "utf-8")
    code, out, err = run(["infer", str(rec), "--config", str(explicit), "--jobs", "1"], capsys)
    assert code == 0, err
    assert f"cgi: {rec}: config {explicit}" in err.splitlines()
    doc = json.loads(out)
    assert (doc["config"], doc["tool"]) == (str(explicit), "explicit_tongs")


def test_sibling_config_is_needed_for_a_sabre_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # without its sibling the sabre recording falls back to the tongs config and fails
    rec = copy_sample("sabre_demo.mcap", tmp_path, with_config=False)
    code, _, err = run(["infer", str(rec), "-q"], capsys)
    assert code == 1
    assert_one_error_line(err, str(rec), "/mocap/object/pose")
    shutil.copyfile(SAMPLE_DATA / "sabre_demo.yaml", tmp_path / "sabre_demo.yaml")
    code, out, err = run(["infer", str(rec), "-q", "--jobs", "1"], capsys)
    assert code == 0, err
    doc = json.loads(out)
    assert doc["tool"] == "constraint_sabre"
    assert [s["constraint"] for s in doc["segments"]] == [
        s["type"] for s in TRUTH["sabre_demo.mcap"]["segments"]
    ]


# --------------------------------------------------------------------------- bad input


def _missing(d: Path) -> Path:
    return d / "missing.mcap"


def _empty(d: Path) -> Path:
    p = d / "empty.mcap"
    p.write_bytes(b"")
    return p


def _text(d: Path) -> Path:
    p = d / "notes.mcap"
    p.write_text("these are my notes, not a recording\n", "utf-8")
    return p


def _truncated(d: Path) -> Path:
    p = d / "cut.mcap"
    data = SMALL.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    return p


def _unknown_key(d: Path) -> Path:
    rec = copy_sample("fixed_point.mcap", d, "typo")
    cfg = d / "typo.yaml"
    cfg.write_text(cfg.read_text("utf-8") + "treshold_scale: 2\n", "utf-8")
    return rec


def _nan_rows(d: Path, rows: slice) -> Path:
    rec = copy_sample("eraser_wide.csv", d, "nan_eraser")
    lines = rec.read_text("utf-8").splitlines(keepends=True)
    header = lines[0].strip().split(",")
    for i in range(len(lines))[rows]:
        fields = lines[i].split(",")
        fields[header.index("px")] = "nan"
        lines[i] = ",".join(fields)
    rec.write_text("".join(lines), "utf-8")
    return rec


def _nan_csv(d: Path) -> Path:
    """Every row's position is NaN: nothing valid is left."""
    return _nan_rows(d, slice(1, None))


def test_a_nan_row_is_dropped_with_a_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Real files carry the odd invalid message: it is dropped, counted and warned about."""
    rec = _nan_rows(tmp_path, slice(50, 51))
    out = tmp_path / "report.json"
    code, _stdout, err = run(["infer", str(rec), "-q", "--out", str(out)], capsys)
    assert code == 0, err
    report = json.loads(out.read_text("utf-8"))
    assert any("1" in w and "invalid" in w for w in report["warnings"]), report["warnings"]


BAD_INPUTS = {
    "missing": (_missing, "missing.mcap", []),
    "empty": (_empty, "empty.mcap", []),
    "text_named_mcap": (_text, "notes.mcap", []),
    "truncated_mcap": (_truncated, "cut.mcap", []),
    "unknown_config_key": (_unknown_key, "typo.yaml", ["treshold_scale"]),
    "nan_in_wide_csv": (_nan_csv, "nan_eraser.csv", []),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_one_error_line_and_no_output_file(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    make, name, words = BAD_INPUTS[case]
    data = tmp_path / "data"
    data.mkdir()
    recording = make(data)
    before = {p.name: p.read_bytes() for p in data.iterdir()}
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "report.json"
    code, stdout, err = run(["infer", str(recording), "-q", "--out", str(out)], capsys)
    assert code == 1
    assert_one_error_line(err, name, *words)
    assert stdout == ""
    assert list(out_dir.iterdir()) == []  # neither the report nor a temporary file
    assert {p.name: p.read_bytes() for p in data.iterdir()} == before  # inputs untouched

    # an existing report at --out survives a failed run
    out.write_text('{"old": "report"}\n', "utf-8")
    code, _, err = run(["infer", str(recording), "--out", str(out)], capsys)
    assert code == 1
    assert out.read_text("utf-8") == '{"old": "report"}\n'
    assert [p.name for p in out_dir.iterdir()] == ["report.json"]


def test_unwritable_out_folder_is_an_error_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "no" / "such" / "dir" / "r.json"
    code, stdout, err = run(["infer", str(SMALL), "-q", "--out", str(out), "--jobs", "1"],
                            capsys)
    assert code == 1
    assert_one_error_line(err, str(out))
    assert stdout == ""
    assert not (tmp_path / "no").exists()


def test_unknown_out_suffix_is_refused_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.txt"
    code, _, err = run(["infer", str(SMALL), "-q", "--out", str(out)], capsys)
    assert code in (1, 2)
    assert "r.txt" in err
    assert list(tmp_path.iterdir()) == []


def test_bad_format_option_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(["infer", str(SMALL), "--format", "xml"], capsys)
    assert code == 2
    assert "xml" in err
    assert out == ""


# --------------------------------------------------------------------------- subprocess


def test_end_to_end_subprocess_ok_and_failure(tmp_path: Path) -> None:
    ok = subprocess.run(
        [sys.executable, "-m", "cgi_infer", "infer", str(SMALL), "--jobs", "1"],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert ok.returncode == 0, ok.stderr
    doc = json.loads(ok.stdout)
    assert doc["schema_version"] == 1
    assert doc["segments"][0]["constraint"] == "fixed_point"
    assert "fixed_point" in ok.stderr

    bad = _text(tmp_path)
    out = tmp_path / "r.json"
    fail = subprocess.run(
        [sys.executable, "-m", "cgi_infer", "infer", str(bad), "--out", str(out)],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert fail.returncode == 1
    assert fail.stdout == ""
    assert_one_error_line(fail.stderr, str(bad))
    assert sorted(p.name for p in tmp_path.iterdir()) == [bad.name]
