"""The batch's worker processes: reused from one recording to the next, replaced when
killed, the largest recordings first, and started with the pipeline already imported."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from cgi_infer import batch
from cgi_infer.batch import run_local

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_data"
needs_fork = pytest.mark.skipif(sys.platform != "linux", reason="Linux process semantics")


def _logging_run_one(log: Path, kill: str | None = None, seconds: float = 0.0) -> object:
    """``batch.run_one`` that appends "pid name" to ``log``, takes at least ``seconds``
    (SIGKILLs its worker instead on the recording named ``kill``)."""
    real = batch.run_one

    def logged(recording: str, *args: object) -> batch.TaskResult:
        with log.open("a") as f:
            f.write(f"{os.getpid()} {Path(recording).name}\n")
        if Path(recording).name == kill:
            os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(seconds)
        return real(recording, *args)  # type: ignore[arg-type]

    return logged


def _log(log: Path) -> list[tuple[int, str]]:
    return [(int(p), n) for p, n in (line.split() for line in log.read_text().splitlines())]


@needs_fork
def test_workers_are_reused_across_recordings(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    log = tmp_path / "log"
    monkeypatch.setattr(batch, "run_one", _logging_run_one(log))  # forked workers inherit it
    recs = [tmp_path / f"missing{i}.mcap" for i in range(7)]
    results = run_local(recs, tmp_path, config=None, tool=None, skip_existing=False, jobs=2,
                        on_result=lambda r: None)
    assert sorted(Path(r.recording).name for r in results) == sorted(p.name for p in recs)
    assert all(r.status == "failed" and "no such file" in (r.error or "") for r in results)
    seen = _log(log)
    assert sorted(n for _, n in seen) == sorted(p.name for p in recs)  # each run once
    pids = {p for p, _ in seen}
    assert len(pids) == 2 and os.getpid() not in pids


@needs_fork
def test_a_killed_worker_is_replaced_and_only_its_recording_fails(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    log = tmp_path / "log"
    # Each recording takes 0.3 s: the surviving worker cannot drain the queue before the
    # replacement starts (a missing file otherwise fails in microseconds, and which worker
    # takes the rest would be a race).
    monkeypatch.setattr(batch, "run_one",
                        _logging_run_one(log, kill="missing2.mcap", seconds=0.3))
    recs = [tmp_path / f"missing{i}.mcap" for i in range(6)]
    results = run_local(recs, tmp_path, config=None, tool=None, skip_existing=False, jobs=2,
                        on_result=lambda r: None)
    by_name = {Path(r.recording).name: r for r in results}
    assert sorted(by_name) == sorted(p.name for p in recs)
    assert "killed by SIGKILL" in (by_name["missing2.mcap"].error or "")
    others = [r for n, r in by_name.items() if n != "missing2.mcap"]
    assert all("no such file" in (r.error or "") for r in others)
    assert len({p for p, _ in _log(log)}) == 3  # two workers and the replacement


def test_the_largest_recordings_go_first(tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    sizes = {"small.mcap": 10, "large.mcap": 3000, "medium.mcap": 500, "also_small.mcap": 10}
    for name, size in sizes.items():
        (tmp_path / name).write_bytes(b"x" * size)
    bag = tmp_path / "bag_dir"
    bag.mkdir()
    (bag / "data.db3").write_bytes(b"x" * 1000)
    (bag / "metadata.yaml").write_bytes(b"x" * 100)
    seen: list[str] = []

    def fake(args: list[tuple[str, ...]], jobs: int) -> list[batch.TaskResult]:
        seen.extend(Path(a[0]).name for a in args)
        return []

    monkeypatch.setattr(batch, "_run_processes", fake)
    recs = [tmp_path / n for n in ("small.mcap", "large.mcap", "bag_dir", "medium.mcap",
                                   "also_small.mcap", "missing.mcap")]
    run_local(recs, tmp_path, config=None, tool=None, skip_existing=False, jobs=2,
              on_result=lambda r: None)
    assert seen == ["large.mcap", "bag_dir", "medium.mcap", "small.mcap", "also_small.mcap",
                    "missing.mcap"]


PRELOADED = textwrap.dedent("""
    import json, sys
    import cgi_infer.batch as b
    from cgi_infer.parallel import preload_pipeline
    preload_pipeline()
    before = set(sys.modules)
    result = b.run_one(sys.argv[1], sys.argv[2])
    assert result.status == "ok", result
    print(json.dumps(sorted(set(sys.modules) - before)))
""")


def test_preload_covers_what_inferring_a_recording_imports(tmp_path: Path) -> None:
    """A worker forked after preload_pipeline imports none of the library, numpy or
    scipy again (each was about a second per worker process)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.run([sys.executable, "-c", PRELOADED, str(SAMPLES / "planar.mcap"),
                           str(tmp_path)], env=env, capture_output=True, text=True, check=False,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    late = [m for m in json.loads(proc.stdout)
            if m.split(".")[0] in ("cgi_infer", "scipy", "numpy", "zstandard", "yaml")]
    assert late == []
