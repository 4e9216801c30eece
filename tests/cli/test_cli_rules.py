"""Rules of the command line (docs/format.md, "Command line" and "Exit codes"): ``--out``
suffixes are usage errors, ``--out`` into a missing folder fails before any work, a
window outside the recording names its span, relative windows keep their ``+``, eval
without any report and inspect with missing topics exit 1, and a wide CSV without a
config gets the built-in ``wide_csv`` config."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from cgi_infer.cli.main import main
from cgi_infer.io.config import resolve_config

SAMPLE_DATA = Path(__file__).resolve().parents[2] / "sample_data"
SMALL = SAMPLE_DATA / "fixed_point.mcap"  # 1700000000.0 .. 1700000005.51 s
TONGS = SAMPLE_DATA / "tongs_demo.mcap"
WIDE = SAMPLE_DATA / "eraser_wide.csv"


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def error_line(err: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("cgi: error: ") and "Traceback" not in err
    return lines[0]


# ------------------------------------------------------------------ --out suffixes


@pytest.mark.parametrize("argv", [
    ["infer", str(SMALL), "--out", "{tmp}/r.txt"],
    ["infer", str(SMALL), "--out", "{tmp}/r.json", "--format", "yaml"],
    ["infer", str(SMALL), "--out", "{tmp}/r.yml", "--format", "json"],
    ["eval", str(SAMPLE_DATA / "truth.json"), str(SAMPLE_DATA / "expected"),
     "--out", "{tmp}/s.txt"],
])
def test_bad_out_suffix_is_a_usage_error(argv: list[str], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    code, out, err = run(argv, capsys)
    assert code == 2, err
    assert "--out" in err and out == ""
    assert list(tmp_path.iterdir()) == []


def test_format_names_an_out_without_report_suffix(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "report.out"
    code, _, err = run(["infer", str(SMALL), "-q", "--jobs", "1", "--out", str(out),
                        "--format", "yaml"], capsys)
    assert code == 0, err
    assert out.read_text("utf-8").startswith("schema_version: 1")
    code, _, err = run(["infer", str(SMALL), "-q", "--jobs", "1", "--out",
                        str(tmp_path / "r.yml"), "--format", "yaml"], capsys)
    assert code == 0, err


# ------------------------------------------------------------- --out checked early


@pytest.mark.parametrize("where", ["missing", "file"])
def test_out_folder_is_checked_before_the_inference(
    where: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if where == "file":
        (tmp_path / "f").write_text("x\n")
        out = tmp_path / "f" / "r.json"
    else:
        out = tmp_path / "no" / "such" / "r.json"
    # Not quiet, verbose: had the recording been read, stderr would name its config
    # and the segments' progress.
    code, stdout, err = run(["infer", str(TONGS), "-v", "--out", str(out)], capsys)
    assert code == 1
    line = error_line(err)
    assert str(out) in line and str(out.parent) in line
    assert "segment" not in err and "config" not in err
    assert stdout == ""
    assert not (tmp_path / "no").exists()


def test_eval_out_folder_is_checked_before_reading(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "none" / "s.json"
    code, stdout, err = run(["eval", str(tmp_path / "no_truth.json"), str(tmp_path),
                             "--out", str(out)], capsys)
    assert code == 1 and stdout == ""
    assert str(out) in error_line(err)  # the output, not the missing truth file


# ------------------------------------------------------------------------ windows


def test_absolute_window_outside_the_recording_names_its_span(
    capsys: pytest.CaptureFixture[str]
) -> None:
    code, stdout, err = run(["infer", str(SMALL), "--window", "3.5:9", "--jobs", "1"],
                            capsys)
    assert code == 1 and stdout == ""
    line = err.splitlines()[-1]
    assert line.startswith("cgi: error: ") and "window 3.5:9" in line
    assert "1700000000.000 to 1700000005.510 s" in line
    assert "(5.510 s)" in line
    assert "--window +3.5:+9" in line


def test_relative_window_outside_the_recording_keeps_its_plus(
    capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run(["infer", str(SMALL), "-q", "--window", "+100:+200"], capsys)
    assert code == 1
    line = error_line(err)
    assert "window +100:+200 " in line and "100.0:200.0" not in line
    assert "lasts 5.510 s" in line


def test_report_records_the_windows_as_given(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(["infer", str(SMALL), "-q", "--jobs", "1", "--window", "+0.5:+2",
                          "--window", "+2.5:+4.25"], capsys)
    assert code == 0, err
    seg = json.loads(out)["segmentation"]
    assert seg["windows"] == [[0.5, 2.0], [2.5, 4.25]]  # numbers unchanged
    assert seg["relative"] is True
    assert seg["windows_text"] == ["+0.5:+2", "+2.5:+4.25"]
    code, out, err = run(["infer", str(SMALL), "-q", "--jobs", "1", "--window",
                          "1700000000.5:1700000002"], capsys)
    assert code == 0, err
    seg = json.loads(out)["segmentation"]
    assert seg["windows_text"] == ["1700000000.5:1700000002"]
    assert seg["relative"] is False


# ---------------------------------------------------------------- eval, inspect


def test_eval_without_any_report_is_an_error(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    truth = SAMPLE_DATA / "truth.json"
    n = len(json.loads(truth.read_text("utf-8")))
    code, stdout, err = run(["eval", str(truth), str(tmp_path)], capsys)
    assert code == 1 and stdout == ""
    assert error_line(err) == (f"cgi: error: {tmp_path}: no report for any of the {n} "
                               f"recordings of {truth}")


def test_inspect_exits_1_when_config_topics_are_missing(
    capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run(["inspect", str(SMALL), "--config",
                          str(SAMPLE_DATA / "sabre_demo.yaml")], capsys)
    assert code == 1
    assert "missing topic(s): /mocap/sabre/pose, /ft/sabre/wrench" in out  # table printed
    line = error_line(err)
    assert "/mocap/sabre/pose" in line and "/ft/sabre/wrench" in line
    code, _, err = run(["inspect", str(SMALL), "--config",
                        str(SAMPLE_DATA / "fixed_point.yaml")], capsys)
    assert code == 0 and err == ""


# ----------------------------------------------------------- wide CSV without config


def _wide_copy(tmp_path: Path, wrench: bool) -> Path:
    path = tmp_path / ("with_wrench.csv" if wrench else "kinematics.csv")
    if wrench:
        shutil.copyfile(WIDE, path)
    else:
        lines = WIDE.read_text("utf-8").splitlines()
        path.write_text("\n".join(",".join(x.split(",")[:8]) for x in lines) + "\n", "utf-8")
    return path


@pytest.mark.parametrize("wrench", [True, False])
def test_wide_csv_without_config_gets_the_wide_csv_config(
    wrench: bool, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _wide_copy(tmp_path, wrench)
    code, out, err = run(["infer", str(path), "--jobs", "1"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["tool"] == "wide_csv" and report["config"] == "default:wide_csv"
    assert report["selection"] == ("force" if wrench else "kinematics")
    note = next(x for x in err.splitlines() if "config" in x)
    assert "default:wide_csv" in note and "instrumented_tongs" not in err
    assert ("object wrench" if wrench else "kinematics only") in note
    assert resolve_config(path).source == "default:wide_csv"


def test_other_recordings_still_default_to_the_tongs(tmp_path: Path) -> None:
    rec = tmp_path / "take.mcap"
    shutil.copyfile(SMALL, rec)
    assert resolve_config(rec).source == "default:instrumented_tongs"
    topics = tmp_path / "topics"
    topics.mkdir()
    (topics / "mocap-object-pose.csv").write_text("time,x\n")
    assert resolve_config(topics).source == "default:instrumented_tongs"
    wide = _wide_copy(tmp_path, True)
    shutil.copyfile(SAMPLE_DATA / "eraser_wide.yaml", tmp_path / "with_wrench.yaml")
    assert resolve_config(wide).source == str(tmp_path / "with_wrench.yaml")  # its own
    assert resolve_config(wide, tool="tongs").source == "default:instrumented_tongs"
