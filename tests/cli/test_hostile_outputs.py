"""Output paths and batch processes under abuse: ``--out`` onto an input, a file or an
uncreatable folder; a worker killed; the batch killed; Ctrl-C; two batches at once."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from cgi_infer import batch
from cgi_infer.batch import batch_lock, run_local
from cgi_infer.cli.main import main

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_data"
needs_fork = pytest.mark.skipif(sys.platform != "linux", reason="Linux process semantics")


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(argv)
    _, err = capsys.readouterr()
    return code, err


def one_error(code: int, err: str, name: str) -> str:
    lines = err.splitlines()
    assert code == 1 and len(lines) == 1, err
    assert lines[0].startswith(f"cgi: error: {name}"), err
    return lines[0]


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def copy_sample(tmp_path: Path, stem: str = "planar") -> tuple[Path, Path]:
    rec, cfg = tmp_path / f"{stem}.mcap", tmp_path / f"{stem}.yaml"
    shutil.copy(SAMPLES / f"{stem}.mcap", rec)
    shutil.copy(SAMPLES / f"{stem}.yaml", cfg)
    return rec, cfg


@pytest.mark.parametrize("target", ["recording", "sidecar", "config", "dotted"])
def test_out_onto_an_input_is_refused(target: str, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    rec, cfg = copy_sample(tmp_path)
    other = tmp_path / "other.yaml"
    shutil.copy(cfg, other)
    out = {"recording": rec, "sidecar": cfg, "config": other,
           "dotted": tmp_path / "." / ".." / tmp_path.name / "planar.yaml"}[target]
    before = {p: digest(p) for p in (rec, cfg, other)}
    argv = ["infer", str(rec), "--out", str(out), "-q"]
    if out.suffix == ".mcap":  # no report suffix: --format names the format
        argv += ["--format", "json"]
    if target == "config":
        argv += ["--config", str(other)]
    code, err = run(argv, capsys)
    assert "refusing to overwrite an input" in one_error(code, err, str(out))
    assert {p: digest(p) for p in before} == before


@pytest.mark.parametrize("command", ["batch", "simulate"])
@pytest.mark.parametrize("where", ["file", "proc"])
def test_out_folder_that_cannot_be(command: str, where: str, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "f" if where == "file" else Path("/proc/cgi-test-x")
    if where == "file":
        out.write_text("x\n")
    argv = ([command, str(SAMPLES / "planar.mcap")] if command == "batch" else [command])
    code, err = run([*argv, "--out", str(out)], capsys)
    one_error(code, err, str(out))
    if where == "file":
        assert out.read_text() == "x\n"


def test_second_batch_into_a_busy_folder(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    out.mkdir()
    with batch_lock(out):
        code, err = run(["batch", str(SAMPLES / "planar.mcap"), "--out", str(out), "-q"],
                        capsys)
        assert "another cgi batch" in one_error(code, err, str(out))
    assert list(out.iterdir()) == []
    code, err = run(["batch", str(SAMPLES / "planar.mcap"), "--out", str(out), "-q"], capsys)
    assert code == 0, err


@needs_fork
def test_a_killed_worker_is_a_failed_recording(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """The worker of planar.mcap is SIGKILLed (as the out-of-memory killer does): that
    recording fails with the signal named, the others are inferred."""
    real = batch.run_one

    def oom(recording: str, *args: object) -> batch.TaskResult:
        if Path(recording).name == "planar.mcap":
            os.kill(os.getpid(), signal.SIGKILL)
        return real(recording, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(batch, "run_one", oom)  # forked workers inherit the patch
    recs = [SAMPLES / f"{s}.mcap" for s in ("planar", "prismatic", "fixed_point")]
    results = run_local(recs, tmp_path, config=None, tool=None, skip_existing=False, jobs=2,
                        on_result=lambda r: None)
    by_name = {Path(r.recording).name: r for r in results}
    assert by_name["planar.mcap"].status == "failed"
    assert "killed by SIGKILL" in (by_name["planar.mcap"].error or "")
    assert by_name["prismatic.mcap"].status == by_name["fixed_point.mcap"].status == "ok"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fixed_point.json", "prismatic.json"]


SLOW_BATCH = textwrap.dedent("""
    import os, sys, time
    import cgi_infer.batch as b
    real = b.run_one
    def slow(recording, out_dir, *args):
        result = real(recording, out_dir, *args)
        with open(os.environ["PIDS"], "a") as f:
            f.write(f"{os.getpid()}\\n")
        if "prismatic" in recording:
            time.sleep(120)
        return result
    b.run_one = slow
    from cgi_infer.cli.main import main
    sys.exit(main(sys.argv[1:]))
""")


def _start_slow_batch(tmp_path: Path) -> tuple[subprocess.Popen[str], Path, Path]:
    script = tmp_path / "slow_batch.py"
    script.write_text(SLOW_BATCH)
    out, pids = tmp_path / "out", tmp_path / "pids"
    recs = [str(SAMPLES / f"{s}.mcap") for s in ("prismatic", "planar", "fixed_point")]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "PIDS": str(pids)}
    proc = subprocess.Popen([sys.executable, str(script), "batch", *recs, "--out", str(out),
                             "-j", "2"], env=env, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # until prismatic's worker sleeps, others done
        if (out / "prismatic.json").exists() and (out / "fixed_point.json").exists():
            break
        time.sleep(0.1)
    time.sleep(0.3)
    return proc, out, pids


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "zombie" not in Path(
        f"/proc/{pid}/status").read_text().lower()


@needs_fork
def test_ctrl_c_writes_a_summary_of_every_report(tmp_path: Path) -> None:
    proc, out, _ = _start_slow_batch(tmp_path)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert err.splitlines()[-1].startswith("cgi: interrupted: "), err
    assert "Traceback" not in err
    doc = json.loads((out / "summary.json").read_text("utf-8"))
    on_disk = {p.stem for p in out.glob("*.json")} - {"summary"}
    listed = {Path(r["recording"]).stem for r in doc["recordings"] if r["status"] == "ok"}
    assert doc["interrupted"] is True
    assert on_disk == listed == {"prismatic", "planar", "fixed_point"}


@needs_fork
def test_workers_die_with_the_batch(tmp_path: Path) -> None:
    proc, _out, pids = _start_slow_batch(tmp_path)
    workers = [int(p) for p in pids.read_text().split()]
    assert workers
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers)
