"""Taring sensors that were not zeroed before recording (``sync.tare_s``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cgi_infer.core.sim.demonstration import simulate_demonstration
from cgi_infer.io.config import config_from_mapping
from cgi_infer.io.demonstrations import write_demonstration
from cgi_infer.io.loading import load_recording
from cgi_infer.io.sync import SyncOptions


@pytest.fixture(scope="module")
def biased(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    folder = tmp_path_factory.mktemp("tare")
    demo = simulate_demonstration(["planar"], np.random.default_rng(4), sensor_bias_n=0.5,
                                  idle_s=(1.0, 1.2))
    return write_demonstration(demo, folder, "biased", "mcap"), demo


def _force_error(path: Path, demo: object, tare_s: float) -> float:
    cfg = config_from_mapping({**demo.config_dict(), "sync": {"tare_s": tare_s}}, str(path))
    loaded = load_recording(path, cfg)
    truth = demo.truth
    idx = np.searchsorted(truth.t_ns, loaded.samples.t_ns)
    interior = slice(20, -20)
    err = loaded.samples.force[interior] - truth.force[idx][interior]
    return float(np.median(np.linalg.norm(err, axis=1)))


def test_tare_removes_a_constant_sensor_bias(biased: tuple[Path, object]) -> None:
    path, demo = biased
    untared = _force_error(path, demo, 0.0)
    tared = _force_error(path, demo, 0.5)
    assert untared > 0.2  # the 0.5 N biases show, rotating with the arms
    assert tared < 0.05 < untared


def test_tare_option_is_validated() -> None:
    with pytest.raises(ValueError, match="tare_s"):
        SyncOptions(tare_s=-1.0)
    assert dataclasses.replace(SyncOptions(), tare_s=0.5).tare_s == 0.5
