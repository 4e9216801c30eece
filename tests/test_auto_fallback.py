"""``thresholds: auto`` through the CLI: the force and moment noise from the sensors'
quiet periods, and a recording whose sensors never rest falling back to the config's
force and moment thresholds with a warning (no traceback, exit 0)."""

from __future__ import annotations

import json
from dataclasses import replace
from importlib.resources import files
from pathlib import Path

import jsonschema
import numpy as np
import yaml

from cgi_infer.cli.main import main
from cgi_infer.core.sim import CONSTRAINT_TYPES, SimulationOptions
from cgi_infer.core.sim.demonstration import simulate_demonstration
from cgi_infer.io.demonstrations import demonstration_streams
from cgi_infer.io.writers import write_mcap_ros2


def _recording(tmp_path: Path, stuck_n: float) -> tuple[Path, Path]:
    rng = np.random.default_rng(2)
    kinds = [str(k) for k in rng.permutation(CONSTRAINT_TYPES)[:2]]
    demo = simulate_demonstration(kinds, rng, options=SimulationOptions(
        mass_range_kg=(0.15, 0.3)), idle_s=(1.0, 2.0), interaction_s=(2.0, 3.0),
        free_arms=True, carry=False)
    poses, wrenches = demonstration_streams(demo)
    if stuck_n:  # the first sensor carries a load that never goes away
        w = wrenches[0]
        wrenches[0] = replace(w, force=w.force + np.array([stuck_n, 0.0, 0.0]))
    path = tmp_path / "rec.mcap"
    write_mcap_ros2(path, poses, wrenches)
    cfg = demo.config_dict()
    cfg["thresholds"] = "auto"
    cfg_path = tmp_path / "rec.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    return path, cfg_path


def _infer(tmp_path: Path, path: Path, cfg: Path) -> dict:
    out = tmp_path / "report.json"
    assert main(["infer", str(path), "-c", str(cfg), "--out", str(out), "-q"]) == 0
    report = json.loads(out.read_text(encoding="utf-8"))
    schema = json.loads((files("cgi_infer") / "schemas" / "report.schema.json").read_text())
    jsonschema.Draft202012Validator(schema).validate(report)
    return report


def test_quiet_periods_give_the_wrench_noise(tmp_path: Path) -> None:
    report = _infer(tmp_path, *_recording(tmp_path, 0.0))
    assert report["segments"]
    assert not any("no quiet period" in w for w in report["warnings"])
    for seg in report["segments"]:
        info = seg["thresholds_auto"]
        assert info["noise"]["wrench_source"] == "quiet_periods"
        assert info["noise"]["force_n"] > 0 and info["noise"]["moment_nm"] > 0
        assert set(info["force"]) == set(info["moment"]) == set(info["position"])


def test_sensors_that_never_rest_fall_back_to_the_config_with_a_warning(
        tmp_path: Path) -> None:
    report = _infer(tmp_path, *_recording(tmp_path, 3.0))
    assert any("no quiet period" in w and "config's" in w for w in report["warnings"])
    assert report["segments"]
    for seg in report["segments"]:
        info = seg["thresholds_auto"]
        assert info["noise"]["wrench_source"] == "none"
        assert info["noise"]["force_n"] is None and "force" not in info
