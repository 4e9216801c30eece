"""``cgi annotate`` end to end: a simulated recording, its ``cgi infer`` report, the real
console entry point (exit codes, one-line errors, no partial output)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("foxglove_schemas_protobuf")
pytest.importorskip("mcap_protobuf")

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from cgi_infer.cli.main import main
from tests.cli.conftest import digest

SAMPLE_DATA = Path(__file__).resolve().parents[2] / "sample_data"
SRC = Path(__file__).resolve().parents[2] / "src"


def error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("cgi: error: ")
    return lines[0]


def test_annotate_writes_the_scene(demo: tuple[Path, Path], tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    import json

    recording, report = demo
    before = digest(recording), digest(report)
    out = tmp_path / "take_annotated.mcap"
    assert main(["annotate", str(recording), "--report", str(report), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"cgi: wrote {out}" in err and "/cgi/scene" in err
    assert (digest(recording), digest(report)) == before
    segments = json.loads(report.read_text())["segments"]
    assert [s["constraint"] for s in segments] == ["axial_rotation", "planar"]
    with out.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        updates = [(m, d) for _s, _c, m, d in reader.iter_decoded_messages(topics=["/cgi/scene"])]
    assert len(updates) == len(segments)
    for seg, (message, update) in zip(segments, updates, strict=True):
        assert round(seg["start"] * 1e9) - 1000 <= message.log_time <= round(seg["end"] * 1e9)
        assert seg["constraint"] in update.entities[0].texts[0].text
    assert main(["annotate", str(recording), "-r", str(report), "-o", str(out), "-q"]) == 0
    assert capsys.readouterr().err == ""  # an existing output is replaced; -q says nothing


def test_usage_errors(demo: tuple[Path, Path], tmp_path: Path) -> None:
    recording, report = demo
    assert main(["annotate", str(recording), "-r", str(report), "-o",
                 str(tmp_path / "x.json")]) == 2
    assert main(["annotate", str(recording), "-o", str(tmp_path / "x.mcap")]) == 2
    assert list(tmp_path.iterdir()) == []


def test_error_paths(demo: tuple[Path, Path], tmp_path: Path,
                     capsys: pytest.CaptureFixture[str]) -> None:
    recording, report = demo
    before = digest(recording)
    out = tmp_path / "out.mcap"
    cases = [
        ([str(recording), "-r", str(report), "-o", str(recording)], "refusing to overwrite"),
        ([str(recording), "-r", str(SAMPLE_DATA / "expected" / "planar.json"), "-o", str(out)],
         "does not belong to recording"),
        ([str(SAMPLE_DATA / "hinge_ros1.bag"), "-r",
          str(SAMPLE_DATA / "expected" / "hinge_ros1.json"), "-o", str(out)],
         "hinge_ros1.bag: annotate needs an MCAP recording"),
        ([str(tmp_path / "missing.mcap"), "-r", str(report), "-o", str(out)],
         "missing.mcap: no such file"),
        ([str(recording), "-r", str(tmp_path / "none.json"), "-o", str(out)],
         "none.json: cannot read report"),
        ([str(recording), "-r", str(report), "-o", str(tmp_path / "no" / "out.mcap")],
         "does not exist"),
    ]
    for args, expected in cases:
        assert main(["annotate", *args]) == 1, args
        assert expected in error_line(capsys)
    assert list(tmp_path.iterdir()) == []
    assert digest(recording) == before


def test_missing_extra_says_how_to_install(demo: tuple[Path, Path], tmp_path: Path) -> None:
    """In an interpreter where the Foxglove schemas cannot be imported."""
    recording, report = demo
    out = tmp_path / "out.mcap"
    code = ("import sys; sys.modules['foxglove_schemas_protobuf'] = None; "
            "from cgi_infer.cli.main import main; sys.exit(main(sys.argv[1:]))")
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    done = subprocess.run([sys.executable, "-c", code, "annotate", str(recording), "-r",
                           str(report), "-o", str(out)], env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cgi: error: ")
    assert "pip install 'cgi-infer[foxglove]'" in lines[0]
    assert not out.exists()


def test_golden_sample(tmp_path: Path) -> None:
    """A bundled sample and its golden report, through the console script's module."""
    for suffix in (".mcap", ".yaml"):
        shutil.copy(SAMPLE_DATA / f"tongs_demo{suffix}", tmp_path / f"tongs_demo{suffix}")
    out = tmp_path / "annotated.mcap"
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    done = subprocess.run([sys.executable, "-m", "cgi_infer", "annotate",
                           str(tmp_path / "tongs_demo.mcap"), "--report",
                           str(SAMPLE_DATA / "expected" / "tongs_demo.json"), "--out", str(out)],
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "3 segment(s)" in done.stderr
    assert out.stat().st_size > (tmp_path / "tongs_demo.mcap").stat().st_size
