"""One simulated recording written as MCAP and as the wide CSV gives the same answer and
the same geometry (issue 10: a pen's plane normal within 0.1 degrees). The two differ by
a sample or two at the ends (the CSV holds the synchronised samples), which once moved the
random fit samples and a weakly determined normal by up to 0.75 degrees; the chosen
model's geometry now comes from every sample."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cgi_infer.api import infer
from cgi_infer.core.sim import NoiseModel, SimulationOptions
from cgi_infer.core.sim.demonstration import simulate_demonstration
from cgi_infer.io.demonstrations import write_demonstration


def _noisy(scale: float) -> SimulationOptions:
    base = NoiseModel()
    noise = NoiseModel(*(scale * getattr(base, f) for f in base.__dataclass_fields__))
    return dataclasses.replace(SimulationOptions(), noise=noise)


@pytest.mark.parametrize("seed", [0, 2])
def test_mcap_and_csv_give_the_same_pen_plane(tmp_path: Path, seed: int) -> None:
    """Ten times the default noise (1 mm, 5 mrad), as `cgi simulate --noise-scale 10`:
    measured 0.005-0.019 degrees apart on four seeds (before: 0.08-0.75)."""
    demo = simulate_demonstration(["point_on_plane"], np.random.default_rng(seed),
                                  options=_noisy(10.0))
    normals = []
    for fmt in ("mcap", "csv"):
        folder = tmp_path / fmt
        folder.mkdir()
        path = write_demonstration(demo, folder, "pen", fmt)
        report = infer(path, path.with_suffix(".yaml"))
        (seg,) = [s for s in report.segments if s.constraint == "point_on_plane"]
        normals.append(np.asarray(seg.to_dict()["parameters"]["plane_normal_world"]))
    cos = abs(float(normals[0] @ normals[1]))
    assert np.degrees(np.arccos(min(1.0, cos))) < 0.1
