"""``cgi inspect``: counts, rates, gaps, missing config topics, errors (through ``main``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cgi_infer.cli.main import main
from cgi_infer.io import writers
from cgi_infer.io.streams import PoseStream
from tests.io.conftest import T0_NS, make_wrench


def _pose_with_gaps() -> PoseStream:
    # 100 Hz with two gaps of 50 ms and one of 200 ms (no jitter: exact figures)
    dt = np.full(199, 10_000_000, dtype=np.int64)
    dt[[50, 120]] = 50_000_000
    dt[150] = 200_000_000
    t = T0_NS + np.concatenate([[0], np.cumsum(dt)])
    q = np.tile([0.0, 0.0, 0.0, 1.0], (200, 1))
    return PoseStream("/mocap/object/pose", t, np.zeros((200, 3)), q, frame_id="world")


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(["inspect", *args])
    out, err = capsys.readouterr()
    return code, out, err


def test_inspect_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p, w = _pose_with_gaps(), make_wrench(40)
    path = tmp_path / "r.mcap"
    writers.write_mcap_ros2(path, [p], [w])
    code, out, _ = _run(capsys, str(path), "--json")
    assert code == 0
    desc = json.loads(out)
    assert desc["format"] == "mcap"
    rows = {r["topic"]: r for r in desc["topics"]}
    rp = rows[p.topic]
    assert rp["type"] == "geometry_msgs/msg/PoseStamped" and rp["count"] == 200
    span = (int(p.t_ns[-1]) - int(p.t_ns[0])) * 1e-9
    assert rp["duration"] == pytest.approx(span, abs=1e-9)
    assert rp["rate_hz"] == pytest.approx(199 / span)
    assert rp["max_gap"] == pytest.approx(0.2, abs=1e-9)
    assert rp["gaps_over_3x_median"] == 3
    assert rows[w.topic]["count"] == 40 and rows[w.topic]["gaps_over_3x_median"] == 0
    assert rows[w.topic]["rate_hz"] == pytest.approx(1e9 / 7_000_000)
    lo = min(int(p.t_ns[0]), int(w.t_ns[0]))
    hi = max(int(p.t_ns[-1]), int(w.t_ns[-1]))
    assert desc["duration"] == pytest.approx((hi - lo) * 1e-9, abs=1e-9)


def test_inspect_table_and_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p, w = _pose_with_gaps(), make_wrench(40)
    path = tmp_path / "r.bag"
    writers.write_ros1_bag(path, [p], [w])
    cfg = tmp_path / "tool.yaml"
    cfg.write_text(
        "tool: tongs\nobject_pose_topic: /mocap/object/pose\nsensors:\n"
        "  - name: left\n    wrench_topic: /ft/wrench\n"
        "    body_pose_topic: /mocap/tongs/pose\n"
        "    mount: {translation: [0, 0, 0], rotation: [0, 0, 0, 1]}\n    wrench_sign: 1\n"
        "  - name: right\n    wrench_topic: /ft/right\n    body_pose_topic: object\n"
        "    mount: {translation: [0, 0, 0], rotation: [0, 0, 0, 1]}\n    wrench_sign: 1\n")
    # Topics missing: the table is printed, then one error line naming them, exit 1.
    code, out, err = _run(capsys, str(path), "--config", str(cfg))
    assert code == 1
    assert "/mocap/object/pose" in out and "ros1bag" in out
    line = next(x for x in out.splitlines() if x.startswith("/mocap/object/pose"))
    assert line.split()[2] == "200"  # topic, type, count
    assert "missing topic(s): /mocap/tongs/pose, /ft/right" in out
    (err_line,) = err.splitlines()
    assert err_line.startswith("cgi: error: ") and str(path) in err_line
    assert "/mocap/tongs/pose, /ft/right" in err_line
    code, out, err = _run(capsys, str(path), "--config", str(cfg), "--json")
    assert code == 1 and len(err.splitlines()) == 1
    assert json.loads(out)["missing_topics"] == ["/mocap/tongs/pose", "/ft/right"]
    # All present: exit 0.
    cfg.write_text(cfg.read_text().replace("/mocap/tongs/pose", "/mocap/object/pose")
                   .replace("/ft/right", "/ft/wrench"))
    code, out, err = _run(capsys, str(path), "--config", str(cfg))
    assert code == 0 and err == ""
    assert "all topics present" in out


def test_inspect_wide_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = _pose_with_gaps()
    path = tmp_path / "w.csv"
    writers.write_wide_csv(path, p.t_ns, p.position, p.quat_xyzw)
    code, out, _ = _run(capsys, str(path), "--json")
    assert code == 0
    (row,) = json.loads(out)["topics"]
    assert row["count"] == 200 and row["gaps_over_3x_median"] == 3


def test_inspect_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(capsys, str(tmp_path / "nope.mcap"))
    assert code == 1 and out == ""
    assert err.startswith("cgi: error: ") and "nope.mcap" in err and err.count("\n") == 1
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x01" * 5)
    code, out, err = _run(capsys, str(bad))
    assert code == 1 and "bad.mcap" in err and "no complete record" in err


def test_inspect_shows_truncation_warning(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "r.mcap"
    writers.write_mcap_ros2(path, [_pose_with_gaps()], [], chunk_size=2048)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    code, out, _ = _run(capsys, str(cut), "--json")
    assert code == 0
    desc = json.loads(out)
    assert 0 < desc["topics"][0]["count"] < 200
    assert len(desc["warnings"]) == 1 and "truncated" in desc["warnings"][0]
