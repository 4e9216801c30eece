"""Kinematics-only inference on sparse pose streams (issue 9): a 2 Hz tracker (AR tags) and a
real ROS 1 bag at about 14 Hz with irregular steps (evo's test data, skipped when absent)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from cgi_infer.cli.main import main
from cgi_infer.core.constraint_types import PAPER_CONSTRAINT_TYPES
from cgi_infer.core.sim import NoiseModel, SimulationOptions, simulate_segment
from cgi_infer.io.writers import write_wide_csv

EVO = Path(os.environ.get("CGI_REAL_DATA", Path(__file__).resolve().parents[2] / "shared"
                          / "real_data")) / "evo"
KINEMATICS_ONLY = "tool: ar_tag\nobject_pose_topic: unused\nsensors: []\n"


def _infer(argv: list[str], capsys: pytest.CaptureFixture[str]) -> dict:
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 0, err
    report: dict = json.loads(out)
    return report


# The paper's six: a bead on a wire seen at 2 Hz comes out planar (seed 7), not yet
# handled (the types cgi adds are checked at 10-120 Hz, benchmarks/kinematics_matrix.py).
@pytest.mark.parametrize("constraint", PAPER_CONSTRAINT_TYPES)
def test_a_2_hz_track_is_classified(constraint: str, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    """40 s of motion seen by a 2 Hz tracker (80 poses, 1 mm / 3 mrad noise), written as a
    wide CSV and inferred whole: no sample is lost to the gap rule at 0.5 s steps (the
    outlier rule may take a few where 2 Hz does not resolve the motion) and the type is
    right."""
    seg = simulate_segment(constraint, np.random.default_rng(7), SimulationOptions(
        rate_hz=120.0, duration_s=40.0, noise=NoiseModel(position_m=1e-3, orientation_rad=3e-3)))
    s = seg.samples.select(slice(0, None, 60))
    path = tmp_path / "tag.csv"
    write_wide_csv(path, s.t_ns, s.position, s.quat_xyzw)
    (tmp_path / "tag.yaml").write_text(KINEMATICS_ONLY, encoding="utf-8")
    report = _infer(["infer", str(path), "--whole", "-q"], capsys)
    streams = report["streams"]
    assert streams["excluded_reasons"]["gap"] == 0
    assert streams["n_valid"] >= 0.9 * len(s)
    (segment,) = report["segments"]
    assert segment["constraint"] == constraint
    assert segment["kinematic_selection"]["winner"] == constraint


@pytest.mark.skipif(not (EVO / "ROS_example.bag").is_file(), reason=f"no evo data at {EVO}")
def test_a_real_14_hz_bag_keeps_its_samples(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """evo's ground truth of a ground robot (PoseStamped at about 14 Hz, irregular): only
    the samples next to its real holes (up to 2 s) are lost, not every sample as with an
    absolute 50 ms gap, and the robot's motion on the floor comes out planar."""
    config = tmp_path / "evo.yaml"
    config.write_text("tool: ground_robot\nobject_pose_topic: groundtruth\nsensors: []\n",
                      encoding="utf-8")
    report = _infer(["infer", str(EVO / "ROS_example.bag"), "--config", str(config), "-q"],
                    capsys)
    streams = report["streams"]
    assert streams["n_valid"] >= 0.99 * streams["n_samples"]
    assert streams["excluded_reasons"]["gap"] == streams["n_samples"] - streams["n_valid"]
    kinds = [s["constraint"] for s in report["segments"]]
    assert kinds and kinds.count("planar") > len(kinds) / 2, kinds
    assert set(kinds) <= {"planar", "prismatic", "unknown"}, kinds
