"""``cgi eval`` end to end: truth and report files in tmp_path, the real typer app."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

import cgi_infer.cli.commands  # noqa: F401  (registers the commands)
from cgi_infer.cli.main import app, main
from cgi_infer.io.errors import IoError
from cgi_infer.io.evaluation import EvaluationInputError, load_reports, load_truth

T0 = 1_700_000_000.0

HINGE = {
    "axis_direction_world": [0.0, 0.0, 1.0],
    "axis_point_world": [0.3, 0.1, 0.0],
    "radius": 0.2,
}
PLANE = {"plane_normal_world": [0.0, 0.0, 1.0], "plane_offset": 0.5, "normal_body": [0.0, 1.0, 0.0]}


def seg(start: float, end: float, kind: str, params: dict[str, Any]) -> dict[str, Any]:
    return {"start": T0 + start, "end": T0 + end, "type": kind, "params": params}


def report(segments: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "schema_version": 1,
        "generated_by": "cgi 0.1.0",
        "recording": "whatever",
        "config": "default:instrumented_tongs",
        "tool": "instrumented_tongs",
        "segments": segments,
    }


def rep(
    start: float, end: float, kind: str, params: dict[str, Any], fit: float = 0.001
) -> dict[str, Any]:
    return {
        "start": T0 + start,
        "end": T0 + end,
        "n_samples": 100,
        "constraint": kind,
        "dof": 1,
        "parameters": params,
        "fit_error": {"mean": fit, "max": 2 * fit},
        "votes": {kind: 90},
        "candidates": [],
    }


def write_json(path: Path, data: object) -> Path:
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


@pytest.fixture
def dataset(tmp_path: Path) -> tuple[Path, Path]:
    """Three recordings: take_01 perfect, take_02 with flipped normal, a shifted hinge
    axis and one misclassification, take_03 without a report."""
    flipped = dict(PLANE, plane_normal_world=[0.0, 0.0, -1.0], plane_offset=-0.5)
    angle = math.radians(2.0)
    tilted = dict(HINGE, axis_direction_world=[math.sin(angle), 0.0, math.cos(angle)])
    truth = [
        {"file": "recs/take_01.mcap", "config": "take_01.yaml", "tool": "tongs",
         "segments": [seg(0, 10, "axial_rotation", HINGE), seg(20, 30, "planar", PLANE)]},
        {"file": "recs/take_02.mcap", "config": "take_02.yaml", "tool": "tongs", "seed": 7,
         "segments": [seg(0, 10, "planar", PLANE), seg(20, 30, "axial_rotation", HINGE),
                      seg(40, 50, "prismatic", {})]},
        {"file": "recs/take_03.bag", "config": "x", "tool": "tongs",
         "segments": [seg(0, 5, "planar", PLANE)]},
    ]  # fmt: skip
    truth_path = write_json(tmp_path / "truth.json", truth)
    reports = tmp_path / "reports"
    reports.mkdir()
    write_json(
        reports / "take_01.json",
        report([rep(0, 10, "axial_rotation", HINGE), rep(20, 30, "planar", PLANE, fit=0.003)]),
    )
    write_json(
        reports / "take_02.json",
        report(
            [
                rep(0, 10, "planar", flipped, fit=0.002),
                rep(20, 30, "axial_rotation", tilted),
                rep(40, 50, "planar", PLANE),
                rep(60, 70, "unknown", {}),
            ]
        ),
    )
    write_json(reports / "summary.json", {"not": "a report"})  # batch summary: ignored
    return truth_path, reports


def test_cli_table_on_stdout(dataset: tuple[Path, Path]) -> None:
    truth, reports = dataset
    result = CliRunner().invoke(app, ["eval", str(truth), str(reports)])
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert "overall accuracy 66.7%" in out  # 4 of 6 truth segments
    assert "Confusion matrix" in out
    assert "paper Table 1" in out
    assert "take_03.bag" in out  # listed as missing
    assert "no report for recs/take_03.bag" in result.stderr


def test_cli_json_and_markdown_outputs(dataset: tuple[Path, Path], tmp_path: Path) -> None:
    truth, reports = dataset
    out_json, out_md = tmp_path / "scores.json", tmp_path / "scores.md"
    result = CliRunner().invoke(
        app, ["eval", str(truth), str(reports), "--out", str(out_json), "--out", str(out_md)]
    )
    assert result.exit_code == 0, result.output

    doc = json.loads(out_json.read_text(encoding="utf-8"))
    assert doc["overall"]["n_truth"] == 6
    assert doc["overall"]["n_correct"] == 4
    assert doc["overall"]["accuracy"] == pytest.approx(4 / 6)
    assert doc["missing_reports"] == ["recs/take_03.bag"]
    assert doc["confusion"]["counts"]["prismatic"]["planar"] == 1
    assert doc["confusion"]["counts"]["planar"]["missed"] == 1
    assert doc["segmentation"]["invented"] == 1
    assert doc["segmentation"]["missed"] == 1
    planar = doc["per_type"]["planar"]
    assert planar["n_truth"] == 3
    assert planar["n_correct"] == 2
    assert planar["errors"]["plane_offset_mm"]["max"] == pytest.approx(0.0, abs=1e-9)
    assert planar["errors"]["plane_normal_world_deg"]["max"] == pytest.approx(0.0, abs=1e-9)
    assert planar["fit_error"]["mean"] == pytest.approx(0.0025)
    assert planar["fit_error"]["sd"] == pytest.approx(math.sqrt(2) * 0.0005)
    hinge = doc["per_type"]["axial_rotation"]["errors"]
    assert hinge["axis_direction_world_deg"]["max"] == pytest.approx(2.0)
    assert hinge["axis_direction_world_deg"]["min"] == pytest.approx(0.0, abs=1e-9)
    missed = [s for s in doc["segments"] if s["reported_type"] == "missed"]
    assert [s["file"] for s in missed] == ["recs/take_03.bag"]

    md = out_md.read_text(encoding="utf-8")
    assert md.startswith("# cgi eval")
    assert "## Confusion matrix" in md
    columns = doc["confusion"]["columns"]
    assert columns == ["planar", "prismatic", "axial_rotation", "unknown", "missed"]
    assert "| prismatic | 1 | 0 | 0 | 0 | 0 |" in md  # the drawer reported as planar
    assert "missing report: recs/take_03.bag" in md
    # atomic writes leave no temporary files behind
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["truth.json", "reports", "scores.json", "scores.md"]
    )


def test_main_exit_code_success_and_output(dataset: tuple[Path, Path], tmp_path: Path) -> None:
    truth, reports = dataset
    out = tmp_path / "s.json"
    assert main(["eval", str(truth), str(reports), "--out", str(out)]) == 0
    assert json.loads(out.read_text(encoding="utf-8"))["overall"]["n_correct"] == 4


def test_missing_truth_file_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.json"
    (tmp_path / "reports").mkdir()
    assert main(["eval", str(missing), str(tmp_path / "reports")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("cgi: error: ")
    assert str(missing) in err
    assert err.count("\n") == 1
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        ("[{\"file\": ", "invalid JSON at line 1"),
        ("{\"file\": \"a.mcap\", \"segments\": []}", "expected a list"),
        ("[{\"file\": \"a.mcap\", \"segments\": [{\"start\": 0, \"type\": \"planar\"}]}]",
         "[0].segments[0]: missing key 'end'"),
    ],
)  # fmt: skip
def test_bad_truth_exits_1_naming_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, fragment: str
) -> None:
    truth = tmp_path / "truth.json"
    truth.write_text(content, encoding="utf-8")
    (tmp_path / "reports").mkdir()
    out = tmp_path / "scores.json"
    assert main(["eval", str(truth), str(tmp_path / "reports"), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"cgi: error: {truth}: " in err
    assert fragment in err
    assert not out.exists()


def test_bad_report_exits_1_and_writes_nothing(
    dataset: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    truth, reports = dataset
    bad = reports / "take_02.json"
    bad.write_text("{not json", encoding="utf-8")
    before = bad.read_bytes()
    out = tmp_path / "scores.md"
    assert main(["eval", str(truth), str(reports), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert str(bad) in err
    assert not out.exists()
    assert bad.read_bytes() == before  # inputs are never modified


def test_report_with_wrong_top_level_type(dataset: tuple[Path, Path]) -> None:
    truth, reports = dataset
    write_json(reports / "take_01.json", [1, 2, 3])
    entries = load_truth(truth)
    with pytest.raises(EvaluationInputError, match=r"take_01\.json: top level: expected an object"):
        load_reports(reports, entries)


def test_reports_dir_missing_exits_1(
    dataset: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    truth, _ = dataset
    assert main(["eval", str(truth), str(tmp_path / "nowhere")]) == 1
    assert "nowhere: no such directory" in capsys.readouterr().err
    assert main(["eval", str(truth), str(truth)]) == 1
    assert "not a directory" in capsys.readouterr().err


def test_unsupported_out_suffix_is_a_usage_error(
    dataset: tuple[Path, Path], tmp_path: Path
) -> None:
    truth, reports = dataset
    out = tmp_path / "scores.txt"
    assert main(["eval", str(truth), str(reports), "--out", str(out)]) == 2
    assert not out.exists()
    assert main(["eval", str(truth), str(reports), "--min-iou", "0"]) == 2
    assert main(["eval", str(truth)]) == 2


def test_unwritable_output_exits_1(
    dataset: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    truth, reports = dataset
    out = tmp_path / "no_such_dir" / "scores.json"
    assert main(["eval", str(truth), str(reports), "--out", str(out)]) == 1
    assert str(out) in capsys.readouterr().err
    assert not out.parent.exists()


def test_min_iou_option_changes_matching(dataset: tuple[Path, Path], tmp_path: Path) -> None:
    truth_path, reports = dataset
    truth = [{"file": "take_01.mcap", "segments": [seg(0, 10, "axial_rotation", HINGE)]}]
    write_json(truth_path, truth)
    write_json(reports / "take_01.json", report([rep(6, 16, "axial_rotation", HINGE)]))
    out = tmp_path / "s.json"
    assert main(["eval", str(truth_path), str(reports), "--out", str(out)]) == 0
    assert json.loads(out.read_text(encoding="utf-8"))["overall"]["n_found"] == 0  # IoU 0.25
    assert main(["eval", str(truth_path), str(reports), "--out", str(out), "--min-iou", "0.2"]) == 0
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert doc["overall"]["n_correct"] == 1
    assert doc["segments"][0]["iou"] == pytest.approx(4 / 16)


def test_errors_are_io_errors() -> None:
    assert issubclass(EvaluationInputError, IoError)
