"""The recording's own noise and the position thresholds derived from it (issue 10,
``thresholds: auto``), ``cgi calibrate`` and the config key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.stats import chi2

from cgi_infer.cli.main import main
from cgi_infer.core.fit import batch_from_samples
from cgi_infer.core.infer import infer_segment
from cgi_infer.core.models import MODELS
from cgi_infer.core.noise import (
    AUTO_FALSE_REJECTION,
    NoiseLevels,
    auto_position_threshold,
    estimate_noise,
)
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.sim import NoiseModel, SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import DEFAULT_THRESHOLDS, PAPER_THRESHOLDS
from cgi_infer.io.config import config_from_mapping
from tests.io.test_config import tongs

NOISY = NoiseModel(position_m=1e-3, orientation_rad=3e-3, force_n=0.05, moment_nm=0.004)
SAMPLE = Path(__file__).resolve().parents[2] / "sample_data" / "planar.mcap"


@pytest.mark.parametrize("constraint", ["planar", "axial_rotation", "fixed_point"])
def test_noise_estimate_recovers_the_simulated_noise(constraint: str) -> None:
    sim = simulate_segment(constraint, np.random.default_rng(4), SimulationOptions(noise=NOISY))
    noise = estimate_noise(sim.samples)
    assert noise is not None and noise.n_samples == len(sim.samples)
    assert noise.position_m == pytest.approx(NOISY.position_m, rel=0.15)
    assert noise.orientation_rad == pytest.approx(NOISY.orientation_rad, rel=0.15)
    assert noise.force_n == pytest.approx(NOISY.force_n, rel=0.15)
    assert noise.moment_nm == pytest.approx(NOISY.moment_nm, rel=0.15)


def test_threshold_formula_by_hand() -> None:
    noise = NoiseLevels(position_m=1e-3, orientation_rad=2e-3, force_n=None, moment_nm=None,
                        n_samples=100)
    fixed = MODELS["fixed_point"]  # 3 position dimensions at the body point
    alpha = np.zeros(fixed.n_params)
    alpha[fixed.body_point_slice] = [0.0, 0.3, 0.4]  # lever 0.5 m
    var = 1e-6 + (0.5 * 2e-3) ** 2
    assert auto_position_threshold(fixed, alpha, noise, 0.1, True) == pytest.approx(
        np.sqrt(var * chi2.ppf(1.0 - AUTO_FALSE_REJECTION, 3)))
    hinge = MODELS["axial_rotation"]  # 2 position and 2 angle dimensions, at the origin
    kp, ko = hinge.criterion_dimensions()
    w = np.array([1e-6] * kp + [(0.1 * 2e-3) ** 2] * ko)
    c, nu = np.sum(w**2) / np.sum(w), np.sum(w) ** 2 / np.sum(w**2)  # Satterthwaite
    alpha = np.zeros(hinge.n_params)
    assert auto_position_threshold(hinge, alpha, noise, 0.1, True) == pytest.approx(
        np.sqrt(c * chi2.ppf(1.0 - AUTO_FALSE_REJECTION, nu)))
    assert auto_position_threshold(hinge, alpha, noise, 0.1, False) == pytest.approx(
        np.sqrt(1e-6 * chi2.ppf(1.0 - AUTO_FALSE_REJECTION, kp)))


@pytest.mark.parametrize("constraint", ["planar", "prismatic", "point_on_plane"])
def test_true_model_rejects_about_the_stated_rate(constraint: str) -> None:
    """The true model at its true geometry under the noise: the derived threshold
    rejects at most a few samples in a thousand (stated 1e-4; Satterthwaite's
    chi-square is an approximation), while Table 3's rejects most."""
    sim = simulate_segment(constraint, np.random.default_rng(2), SimulationOptions(
        noise=NOISY, duration_s=20.0))
    model = MODELS[constraint]
    ref = (sim.truth.position[0], sim.truth.quat_xyzw[0])
    alpha = model.alpha_from_report(sim.params, reference_pose=ref)
    batch = batch_from_samples(sim.samples)
    kin = np.hypot(model.kinematic_error(batch, alpha),
                   model.orientation_error(batch, alpha, 0.1))
    noise = estimate_noise(sim.samples)
    assert noise is not None
    limit = auto_position_threshold(model, alpha, noise, 0.1, True)
    assert np.mean(kin > limit) < 3e-3
    assert np.mean(kin > PAPER_THRESHOLDS[constraint].position) > 0.3


def test_auto_thresholds_save_ball_joints_at_mocap_noise_of_a_millimetre() -> None:
    """At 1 mm mocap noise Table 3's 0.1 mm rejects every ball-joint sample and a hinge
    wins; derived from the noise, the ball joint wins, and the report says how."""
    sim = simulate_segment("fixed_point", np.random.default_rng(1),
                           SimulationOptions(noise=NoiseModel(position_m=1e-3,
                                                              orientation_rad=3e-3)))
    table = infer_segment(sim.samples, PAPER_THRESHOLDS, InferenceOptions())
    auto = infer_segment(sim.samples, PAPER_THRESHOLDS, InferenceOptions(auto_thresholds=True))
    assert table.constraint != "fixed_point"
    assert auto.constraint == "fixed_point"
    info = auto.extra["thresholds_auto"]
    assert info["false_rejection_rate"] == AUTO_FALSE_REJECTION
    assert set(info["position"]) == set(MODELS)
    assert info["noise"]["position_m"] == pytest.approx(1e-3, rel=0.2)
    assert "thresholds_auto" not in table.extra


def test_config_thresholds_auto() -> None:
    data = tongs()
    data["thresholds"] = "auto"
    cfg = config_from_mapping(data, "test")
    assert cfg.inference.auto_thresholds
    assert cfg.thresholds == DEFAULT_THRESHOLDS  # force and moment: Table 3 (and the defaults
    #                                            of the types Table 3 lacks)
    assert cfg.inference.friction == "joint"  # the derived wrench thresholds assume it
    data["inference"] = {"friction": "sequential"}
    assert config_from_mapping(data, "test").inference.friction == "sequential"  # chosen
    data.pop("thresholds")
    data["inference"] = {"auto_thresholds": True}
    assert config_from_mapping(data, "test").inference.friction == "joint"
    data.pop("inference")
    plain = config_from_mapping(data, "test").inference
    assert not plain.auto_thresholds and plain.friction == "sequential"


def test_calibrate_prints_a_pasteable_snippet(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["calibrate", str(SAMPLE)]) == 0
    out = capsys.readouterr().out
    snippet = yaml.safe_load(out)
    assert set(snippet["thresholds"]) == set(MODELS)
    for entry in snippet["thresholds"].values():
        assert set(entry) == {"position", "force", "moment"} and entry["position"] > 0
    assert "# white noise per axis" in out
    # force and moment derived on the recording where the residual has a dimension (a ball
    # joint's moment: three), the config's where the reaction takes them all (a hinge's)
    ball = snippet["thresholds"]["fixed_point"]
    assert 0 < ball["moment"] < 0.5 * DEFAULT_THRESHOLDS["fixed_point"].moment
    hinge_line = next(line for line in out.splitlines() if "axial_rotation:" in line)
    assert "moment: config (no residual dimension)" in hinge_line

