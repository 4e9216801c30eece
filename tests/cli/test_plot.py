"""``cgi plot`` end to end: a real MCAP and ``cgi infer`` report in tmp folders, the real
typer app through ``CliRunner`` and through ``main([...])`` (exit codes, stderr)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

import cgi_infer.cli.commands  # noqa: F401  (registers the commands)
from cgi_infer.cli.main import app, main
from cgi_infer.plot import ReportMismatchError
from tests.cli.conftest import digest
from tests.plot.test_figures import check_png, check_svg


def test_plot_with_report_writes_the_requested_figures(
    demo: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    recording, report = demo
    before = digest(recording), digest(report)
    out = tmp_path / "figs"
    code = main(["plot", str(recording), "--report", str(report), "--out", str(out),
                 "--figure", "errors", "--figure", "timeline", "--segment", "1", "--dpi", "40"])
    assert code == 0
    written = sorted(p.name for p in out.iterdir())
    assert written == ["take_errors_1.png", "take_timeline.png"]
    err = capsys.readouterr().err
    for name in written:
        assert str(out / name) in err
    check_png(out / "take_timeline.png", 400, 200)
    check_png(out / "take_errors_1.png", 400, 320)
    assert (digest(recording), digest(report)) == before  # inputs untouched


def test_plot_without_report_runs_the_inference(demo: tuple[Path, Path], tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    recording, _ = demo
    result = CliRunner().invoke(
        app, ["plot", str(recording), "--out", str(tmp_path), "--figure", "trajectory",
              "--format", "svg"]
    )
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["take_trajectory_0.svg", "take_trajectory_1.svg"]
    for name in names:
        check_svg(tmp_path / name)
        assert name in result.stderr


def test_plot_sampling_figure(demo: tuple[Path, Path], tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    recording, report = demo
    code = main(["plot", str(recording), "-r", str(report), "--out", str(tmp_path),
                 "--figure", "sampling", "--segment", "0", "--dpi", "30"])
    assert code == 0
    check_png(tmp_path / "take_sampling_0.png", 210, 135)


def _edited_report(report: Path, folder: Path, **changes: object) -> Path:
    data = json.loads(report.read_text(encoding="utf-8"))
    shift = changes.pop("shift_s", None)
    data.update(changes)
    if shift is not None:
        for seg in data["segments"]:
            seg["start"] += shift
            seg["end"] += shift
    path = folder / "edited.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("changes", "needle"),
    [({"recording": "/elsewhere/other_take.mcap"}, "'other_take'"),
     ({"shift_s": 100.0}, "outside the recording's span")],
    ids=["wrong-stem", "segment-outside-span"],
)
def test_report_of_another_recording_exits_1(
    demo: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
    changes: dict[str, object], needle: str,
) -> None:
    recording, report = demo
    edited = _edited_report(report, tmp_path, **changes)
    out = tmp_path / "figs"
    capsys.readouterr()
    code = main(["plot", str(recording), "--report", str(edited), "--out", str(out)])
    assert code == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith("cgi: error: ")
    assert str(edited) in lines[-1] and str(recording) in lines[-1] and needle in lines[-1]
    assert "Traceback" not in "\n".join(lines)
    assert not out.exists()  # no output at all

    result = CliRunner().invoke(
        app, ["plot", str(recording), "--report", str(edited), "--out", str(out)]
    )
    assert result.exit_code == 1
    assert isinstance(result.exception, ReportMismatchError)


def test_missing_matplotlib_prints_the_install_hint(
    demo: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    recording, report = demo
    for name in ("matplotlib", "matplotlib.figure"):
        monkeypatch.setitem(sys.modules, name, None)  # import raises ImportError
    out = tmp_path / "figs"
    capsys.readouterr()
    code = main(["plot", str(recording), "--report", str(report), "--out", str(out)])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "pip install 'cgi-infer[plot]'" in err[0]
    assert not out.exists()

    result = CliRunner().invoke(app, ["plot", str(recording), "--out", str(out)])
    assert result.exit_code == 1
    assert "pip install 'cgi-infer[plot]'" in result.stderr


@pytest.mark.parametrize(
    "args",
    [["--format", "jpg"], ["--figure", "histogram"], ["--segment", "-1"], ["--dpi", "0"]],
)
def test_usage_errors_exit_2(demo: tuple[Path, Path], tmp_path: Path, args: list[str]) -> None:
    recording, _ = demo
    assert main(["plot", str(recording), "--out", str(tmp_path), *args]) == 2
    assert list(tmp_path.iterdir()) == []


def test_missing_segment_exits_1(
    demo: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    recording, report = demo
    capsys.readouterr()
    code = main(["plot", str(recording), "-r", str(report), "--out", str(tmp_path),
                 "--figure", "errors", "--segment", "9"])
    assert code == 1
    assert "no segment 9" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_unreadable_report_exits_1(
    demo: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    recording, _ = demo
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2", encoding="utf-8")
    capsys.readouterr()
    assert main(["plot", str(recording), "-r", str(bad), "--out", str(tmp_path / "o")]) == 1
    assert str(bad) in capsys.readouterr().err
