"""``cgi batch --scheduler``: the same reports through a real Dask cluster on loopback."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from cgi_infer.batch import run_dask, run_local

distributed = pytest.importorskip("distributed")

SAMPLES = Path(__file__).resolve().parents[1] / "sample_data"


def test_dask_batch_matches_local(tmp_path: Path) -> None:
    inputs = []
    for stem in ("prismatic", "planar"):
        shutil.copy(SAMPLES / f"{stem}.mcap", tmp_path / f"{stem}.mcap")
        shutil.copy(SAMPLES / f"{stem}.yaml", tmp_path / f"{stem}.yaml")
        inputs.append(tmp_path / f"{stem}.mcap")
    (tmp_path / "bad.mcap").write_text("not a recording")
    inputs.append(tmp_path / "bad.mcap")
    local_dir, dask_dir = tmp_path / "local", tmp_path / "dask"
    local_dir.mkdir()
    dask_dir.mkdir()
    local = run_local(inputs, local_dir, config=None, tool=None, skip_existing=False, jobs=1,
                      on_result=lambda r: None)
    # A real scheduler and worker in this process (Dask's in-process transport).
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        seen = []
        remote = run_dask(inputs, dask_dir, scheduler=cluster.scheduler_address, config=None,
                          tool=None, skip_existing=False, on_result=seen.append)
    assert len(seen) == len(remote) == 3
    assert {r.status for r in remote} == {"ok", "failed"}
    by_name = {Path(r.recording).name: r for r in remote}
    bad = by_name["bad.mcap"]
    assert bad.status == "failed" and "bad.mcap" in (bad.error or "")
    for r in local:
        if r.status == "ok":
            name = Path(r.report).name
            a = json.loads((local_dir / name).read_text())
            b = json.loads((dask_dir / name).read_text())
            assert a["segments"] == b["segments"]
