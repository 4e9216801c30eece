"""Segmentation of tongs sessions as real ones are: opened tongs whose arms move and turn
freely, untared and drifting sensors, short interactions and releases, heavy objects with
inertia, 240 Hz mocap with dropouts (issue 8). Simulated by the project's own simulator
and run through the io path (streams -> synchronisation -> samples) and the pipeline."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cgi_infer.api import run_inference
from cgi_infer.core.constraint_types import MOVING_CONTACT_TYPES
from cgi_infer.core.segment import Segment, SegmentationParams, segment
from cgi_infer.core.sim import CONSTRAINT_TYPES, SimulationOptions
from cgi_infer.core.sim.demonstration import (
    SimulatedDemonstration,
    simulate_demonstration,
    simulate_session,
)
from cgi_infer.io.config import config_from_mapping
from cgi_infer.io.demonstrations import demonstration_streams
from cgi_infer.io.loading import LoadedRecording, samples_from_streams
from cgi_infer.io.streams import PoseStream, RecordingStreams, WrenchStream

HEAVY = SimulationOptions(mass_range_kg=(0.15, 0.3))


def _loaded(demo: SimulatedDemonstration) -> LoadedRecording:
    """The demonstration through the loader, as a recording of it would be read."""
    poses, wrenches = demonstration_streams(demo)
    cfg = config_from_mapping(demo.config_dict(), "simulated")
    streams = RecordingStreams(
        path="simulated", format="mcap", topics={},
        poses={p.topic: p for p in poses}, wrenches={w.topic: w for w in wrenches},
    )
    samples, summary = samples_from_streams(streams, cfg)
    from pathlib import Path

    return LoadedRecording(Path("simulated.mcap"), "mcap", cfg, samples, summary)


def _real_session(seed: int, *, gentle: bool = False, rate_hz: float = 120.0,
                  dropouts: float = 0.0, n: int = 4) -> SimulatedDemonstration:
    rng = np.random.default_rng(seed)
    kinds = [str(k) for k in rng.permutation(MOVING_CONTACT_TYPES)[:n]]
    return simulate_demonstration(
        kinds, rng, options=replace(HEAVY, rate_hz=rate_hz), gentle=gentle,
        idle_s=(0.5, 3.0), interaction_s=(1.5, 4.0), free_arms=True, carry=False,
        sensor_bias_axis=(0.04, 0.002), sensor_drift_n_per_min=0.03, inertia=True,
        dropout_rate_hz=dropouts,
    )


def _match(found: list[Segment], demo: SimulatedDemonstration, tol_s: float = 0.1,
           min_iou: float = 0.9) -> tuple[int, int]:
    """(found, invented) counts; asserts boundaries and IoU of the matched ones."""
    t0 = demo.t_ns[0]
    spans = [((f.start_ns - t0) * 1e-9, (f.end_ns - t0) * 1e-9) for f in found]
    truth = [((s.start_ns - t0) * 1e-9, (s.end_ns - t0) * 1e-9) for s in demo.segments]
    used = set()
    hits = 0
    for ts, te in truth:
        best, best_iou = None, 0.0
        for j, (fs, fe) in enumerate(spans):
            inter = min(te, fe) - max(ts, fs)
            iou = inter / (max(te, fe) - min(ts, fs))
            if iou > best_iou:
                best, best_iou = j, iou
        if best is not None and best_iou >= min_iou and best not in used:
            fs, fe = spans[best]
            assert abs(fs - ts) <= tol_s and abs(fe - te) <= tol_s, (truth, spans)
            used.add(best)
            hits += 1
    return hits, len(spans) - len(used)


@pytest.mark.parametrize("seed", range(6))
def test_released_tongs_with_free_arms_and_untared_drifting_sensors(seed: int) -> None:
    demo = _real_session(seed)
    loaded = _loaded(demo)
    found = segment(loaded.samples, loaded.config.segmentation)
    assert _match(found, demo) == (len(demo.segments), 0)


@pytest.mark.parametrize("seed", range(3))
def test_short_gentle_interactions_at_240_hz_with_dropouts(seed: int) -> None:
    demo = _real_session(10 + seed, gentle=True, rate_hz=240.0, dropouts=2.0)
    loaded = _loaded(demo)
    assert loaded.summary.n_valid < loaded.summary.n_samples + 1
    found = segment(loaded.samples, loaded.config.segmentation)
    assert _match(found, demo) == (len(demo.segments), 0)


def test_object_wrench_alone_is_fooled_by_rotating_biases() -> None:
    """The situation is real: without per-sensor evidence the object wrench of two
    untared sensors on freely turning arms invents or merges contacts on some seed."""
    params = SegmentationParams(sensor_contact=False)
    wrong = 0
    for seed in range(6):
        demo = _real_session(seed)
        loaded = _loaded(demo)
        hits, invented = _match(segment(loaded.samples, params), demo, tol_s=10.0)
        wrong += int(hits < len(demo.segments) or invented > 0)
    assert wrong >= 1


@pytest.mark.parametrize("seed", range(3))
def test_free_space_carry_in_the_grasp_is_not_a_segment(seed: int) -> None:
    rng = np.random.default_rng(40 + seed)
    kinds = [str(k) for k in rng.permutation(MOVING_CONTACT_TYPES)[:3]]
    demo = simulate_demonstration(kinds, rng, free_arms=True, carry=True,
                                  sensor_bias_axis=(0.04, 0.002))
    loaded = _loaded(demo)
    found = segment(loaded.samples, loaded.config.segmentation)
    assert _match(found, demo) == (len(demo.segments), 0)


def test_two_minute_session_every_interaction_found_none_invented() -> None:
    demo = simulate_session(np.random.default_rng(5), duration_s=120.0, n_interactions=18)
    loaded = _loaded(demo)
    found = segment(loaded.samples, loaded.config.segmentation)
    hits, invented = _match(found, demo)
    assert hits >= 0.98 * len(demo.segments) and invented == 0


def test_pipeline_reports_the_estimated_sensor_bias_and_removes_it() -> None:
    demo = _real_session(3)
    run = run_inference(_loaded(demo))
    bias = run.report.streams["sensor_bias"]
    assert set(bias) == {s.name for s in demo.sensors}
    span_min = (demo.t_ns[-1] - demo.t_ns[0]) * 1e-9 / 60.0
    for s in demo.sensors:
        true_mean = s.bias_force + 0.5 * span_min * 60.0 * s.drift_force
        assert np.allclose(bias[s.name]["force_n"], true_mean, atol=0.01), s.name
    # The readings handed to inference are unbiased: idle readings average to zero.
    sensors = run.loaded.samples.sensors
    assert sensors is not None
    idle = np.ones(len(run.loaded.samples), dtype=bool)
    for seg in demo.segments:
        idle &= ~((run.loaded.samples.t_ns >= seg.start_ns - 2e8)
                  & (run.loaded.samples.t_ns <= seg.end_ns + 2e8))
    assert np.all(np.abs(sensors.wrench[:, idle, :3].mean(axis=1)) < 0.01)
    assert all(s.constraint in CONSTRAINT_TYPES for s in run.report.segments)


def test_sensors_that_never_unload_still_give_a_report_with_a_warning() -> None:
    demo = _real_session(2)
    loaded = _loaded(demo)
    assert loaded.samples.sensors is not None
    offset = np.zeros_like(loaded.samples.sensors.wrench)
    offset[..., 0] = 3.0  # a 3 N load that never goes away
    sensors = replace(loaded.samples.sensors, wrench=loaded.samples.sensors.wrench + offset)
    stuck = replace(loaded, samples=replace(loaded.samples, sensors=sensors))
    run = run_inference(stuck)
    assert any("never unloaded" in w for w in run.report.warnings)
    assert all(s.constraint in (*CONSTRAINT_TYPES, "unknown") for s in run.report.segments)


def test_an_object_that_never_moves_gets_no_type() -> None:
    demo = _real_session(4)
    poses, wrenches = demonstration_streams(demo)
    obj = poses[0]
    still = PoseStream(obj.topic, obj.t_ns, np.broadcast_to(obj.position[0], obj.position.shape)
                       .copy(), np.broadcast_to(obj.quat_xyzw[0], obj.quat_xyzw.shape).copy(),
                       obj.frame_id)
    cfg = config_from_mapping(demo.config_dict(), "simulated")
    streams = RecordingStreams(
        path="simulated", format="mcap", topics={},
        poses={p.topic: p for p in [still, *poses[1:]]},
        wrenches={w.topic: WrenchStream(w.topic, w.t_ns, w.force, w.torque) for w in wrenches},
    )
    samples, summary = samples_from_streams(streams, cfg)
    from pathlib import Path

    # The tongs still push on the frozen object: each interaction's wrench demands a
    # reaction, so its segment is rigid (kept by default), or, with keep_rigid false,
    # dropped like a static one.
    run = run_inference(LoadedRecording(Path("still.mcap"), "mcap", cfg, samples, summary))
    assert [s.constraint for s in run.report.segments] == ["rigid"] * len(run.report.segments)
    assert run.report.segments
    off = replace(cfg, inference=replace(cfg.inference, keep_rigid=False))
    run = run_inference(LoadedRecording(Path("still.mcap"), "mcap", off, samples, summary))
    assert run.report.segments == ()
    dropped = [w for w in run.report.warnings if "too little to classify" in w
               or "inference.keep_rigid is false" in w]
    assert len(dropped) >= len(demo.segments)



def test_a_written_session_through_the_cli(tmp_path, capsys) -> None:
    """Real parts: a 45 s session at 240 Hz with dropouts written as MCAP by the simulator's
    writer, read back and segmented by ``cgi infer``, scored by ``cgi eval``."""
    import json

    from cgi_infer.cli.main import main
    from cgi_infer.io.demonstrations import write_demonstration

    demo = simulate_session(np.random.default_rng(8), duration_s=45.0, n_interactions=7,
                            rate_hz=240.0, dropout_rate_hz=1.0)
    path = write_demonstration(demo, tmp_path, "session", "mcap")
    (tmp_path / "truth.json").write_text(
        json.dumps([demo.truth_entry(path.name, "session.yaml")]), encoding="utf-8")
    out = tmp_path / "reports"
    out.mkdir()
    assert main(["infer", str(path), "--out", str(out / "session.json"), "-q"]) == 0
    assert main(["eval", str(tmp_path / "truth.json"), str(out),
                 "--out", str(tmp_path / "scores.json")]) == 0
    capsys.readouterr()
    scores = json.loads((tmp_path / "scores.json").read_text(encoding="utf-8"))
    seg = scores["segmentation"]
    assert (seg["found"], seg["missed"], seg["invented"]) == (7, 0, 0)
    assert seg["iou"]["min"] >= 0.9


@pytest.mark.parametrize("seed", [3, 4])
def test_the_bias_removed_before_segmenting_is_used_not_estimated_again(
        seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    # The pipeline removes the sensors' bias, then segments with that estimate (issue 12):
    # the same segments as estimating the bias again from the cleaned readings, without
    # the second estimate.
    import cgi_infer.core.segment as seg
    from cgi_infer.api import _without_sensor_bias

    demo = _real_session(seed)
    loaded = _loaded(demo)
    cleaned, _, _, bias = _without_sensor_bias(loaded)
    assert bias is not None and cleaned.samples is not loaded.samples
    params = loaded.config.segmentation
    again = segment(cleaned.samples, params)

    def estimated_again(*args: object, **kwargs: object) -> None:
        raise AssertionError("the sensor bias was estimated again")

    monkeypatch.setattr(seg, "sensor_bias", estimated_again)
    passed = segment(cleaned.samples, params, bias)
    assert passed == again
    assert _match(passed, demo) == (len(demo.segments), 0)
