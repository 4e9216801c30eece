"""Smoke run of experiments/reproduce_paper.py: every piece on the smallest inputs.

The script is not a package module; it is loaded from its path. Scores are checked
against counts made here from the trials' own truth and reports, not hard-coded.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from cgi_infer.core.thresholds import DEFAULT_THRESHOLDS
from tests.scripts import load_script


@pytest.fixture(scope="module")
def rp() -> ModuleType:
    return load_script("experiments/reproduce_paper.py", "reproduce_paper")


def _manual_accuracy(outcomes: list[Any], config: str) -> tuple[int, int]:
    """Correct / total by comparing each truth segment with the reported segment that
    overlaps it most (independent of the evaluation module's matching)."""
    correct = total = 0
    for o in outcomes:
        reported = o.reports[config]["segments"]
        for seg in o.truth["segments"]:
            total += 1
            overlaps = [
                (min(seg["end"], r["end"]) - max(seg["start"], r["start"]), r["constraint"])
                for r in reported
            ]
            if not overlaps:
                continue
            best = max(overlaps)
            if best[0] > 0.5 * (seg["end"] - seg["start"]) and best[1] == seg["type"]:
                correct += 1
    return correct, total


def test_configs_match_the_brief(rp: ModuleType) -> None:
    paper = rp.CONFIGS["paper"]
    assert (paper.gravity, paper.moment_length_m, paper.kinematic_orientation) == (
        False, None, False)
    assert paper.velocity_weight_s == 1.0  # the paper's unweighted velocity equations
    assert rp.CONFIGS["position_votes"].selection == "position_votes"
    assert rp.CONFIGS["kinematics"].selection == "kinematics"
    assert set(rp.CONFIG_NOTES) == set(rp.CONFIGS)
    override = rp.options_fields(rp.CONFIGS["paper"])
    assert override["gravity"] is False and override["selection"] == "auto"
    # cgi_justified: the cgi defaults with the noise-justified thresholds; every other
    # configuration keeps the paper's Table 3
    assert rp.CONFIGS["cgi_justified"] == rp.InferenceOptions()
    assert rp.thresholds_of("cgi_justified") == rp.NOISE_JUSTIFIED_THRESHOLDS
    for name in set(rp.CONFIGS) - {"cgi_justified"}:
        assert rp.thresholds_of(name) == rp.PAPER_THRESHOLDS, name
    assert set(rp.CONFIG_THRESHOLDS) == set(rp.CONFIGS)
    fp_table3 = rp.PAPER_THRESHOLDS["fixed_point"]
    fp_justified = rp.NOISE_JUSTIFIED_THRESHOLDS["fixed_point"]
    assert fp_justified.position > fp_table3.position and fp_justified.moment < fp_table3.moment
    # the free-space weight only in the sabre study (the tongs trials have no free space)
    assert rp.CONFIGS["cgi_free_space"] == rp.InferenceOptions(gravity_source="free_space")
    assert "cgi_free_space" not in rp.study_configs("tongs")
    assert "cgi_free_space" in rp.study_configs("sabre")
    assert rp.study_configs("tongs_weightless", ["cgi_free_space"]) == ()


def test_trial_seeds_are_independent_of_order(rp: ModuleType) -> None:
    a = rp.trial_rng(3, "tongs", 1, 2).normal(size=4)
    b = rp.trial_rng(3, "tongs", 1, 2).normal(size=4)
    c = rp.trial_rng(3, "tongs", 1, 3).normal(size=4)
    d = rp.trial_rng(3, "sabre", 1, 2).normal(size=4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c) and not np.allclose(a, d)


def test_tongs_trial_and_score(rp: ModuleType) -> None:
    tasks = [
        rp.TrialTask("tongs", 0, k, (c,), 5, ("cgi_default", "position_votes"))
        for k, c in enumerate(("prismatic", "planar"))
    ]
    outcomes = rp.run_tasks(tasks, jobs=1)
    for task, out in zip(tasks, outcomes, strict=True):
        assert out.truth["segments"][0]["type"] == task.types[0]
        assert set(out.reports) == {"cgi_default", "position_votes"}
        seg = out.reports["cgi_default"]["segments"][0]
        assert "candidates" not in seg
        assert seg["constraint"] in (*rp.TONGS_TYPES, "concentric_cylinder", "unknown")
        assert seg["n_samples"] > 100
    for cfg in ("cgi_default", "position_votes"):
        result = rp.score(outcomes, cfg)
        correct, total = _manual_accuracy(outcomes, cfg)
        assert (result.n_correct, result.n_truth) == (correct, total)
        fits = [o.reports[cfg]["segments"][0]["fit_error"]["mean"] for o in outcomes
                if o.reports[cfg]["segments"][0]["constraint"] == o.truth["segments"][0]["type"]]
        stats = [t.fit_error for t in result.per_type if t.fit_error is not None]
        assert sorted(s.mean for s in stats) == pytest.approx(sorted(fits))
    # same seed, same trial -> the same report; and a pool gives the same as in-process
    again = rp.run_tasks(tasks[:1], jobs=2)
    assert again[0].reports == outcomes[0].reports
    assert again[0].truth == outcomes[0].truth


def test_justified_thresholds_reach_the_tongs_inference(rp: ModuleType) -> None:
    """A ball-joint trial under Table 3 and the noise-justified thresholds: the same fits
    (same options and seed), so every model's votes agree except the fixed point's, whose
    count is recomputed here from the Table 3 run's per-sample errors."""
    cfgs = ("cgi_default", "cgi_justified")
    task = rp.TrialTask("tongs", 0, rp.TONGS_TYPES.index("fixed_point"), ("fixed_point",), 0,
                        cfgs)
    out = rp.run_tongs_trial(task)
    default, justified = (out.reports[c]["segments"][0]["votes"] for c in cfgs)
    assert {k: v for k, v in default.items() if k != "fixed_point"} == {
        k: v for k, v in justified.items() if k != "fixed_point"}
    # the same segment again (same generator) and the fixed point's per-sample errors
    rng = rp.trial_rng(0, "tongs", task.type_index, 0)
    seg = rp.simulate_segment("fixed_point", rng, rp.SimulationOptions(
        noise=rp.scaled_noise(1.0)))
    result = rp.infer_segment(seg.samples, rp.PAPER_THRESHOLDS, rp.CONFIGS["cgi_default"])
    (cand,) = [c for c in result.candidates if c.constraint == "fixed_point"]
    assert cand.criteria is not None
    th = rp.NOISE_JUSTIFIED_THRESHOLDS["fixed_point"]
    expected = int(np.sum((cand.kinematic_error <= th.position)
                          & (cand.criteria.f_error <= th.force)
                          & (cand.criteria.n_error <= th.moment)))
    assert justified["fixed_point"] == expected
    assert default["fixed_point"] == int(cand.eligible.sum())
    assert justified["fixed_point"] != default["fixed_point"]


def test_study_tasks(rp: ModuleType) -> None:
    for study in ("tongs", "tongs_weightless"):
        tasks = rp.study_tasks(study, 3, 7)
        assert len(tasks) == 3 * len(rp.TONGS_TYPES)
        assert {t.types for t in tasks} == {(c,) for c in rp.TONGS_TYPES}
        expected = tuple(c for c in rp.CONFIGS if c != "cgi_free_space")
        assert all(t.configs == expected for t in tasks)
    assert all(t.configs == tuple(rp.CONFIGS) for t in rp.study_tasks("sabre", 1, 7))
    sabre = rp.study_tasks("sabre", 2, 7, ["paper"])
    assert [t.trial for t in sabre] == [0, 1]
    assert all(t.types == rp.SABRE_TYPES and t.configs == ("paper",) for t in sabre)


def test_sabre_trial_runs_the_pipeline(rp: ModuleType) -> None:
    cfgs = ("cgi_default", "cgi_justified", "cgi_free_space")
    out = rp.run_sabre_trial(rp.TrialTask("sabre", 0, 0, rp.SABRE_TYPES, 2, cfgs))
    truth_types = [s["type"] for s in out.truth["segments"]]
    assert sorted(truth_types) == sorted(rp.SABRE_TYPES)  # all four, random order
    assert out.errors == {}
    reported = out.reports["cgi_default"]["segments"]
    assert len(reported) >= 1
    starts = [s["start"] for s in reported]
    assert starts == sorted(starts)
    for cfg in cfgs:
        result = rp.score([out], cfg)
        assert result.n_truth == 4
        correct, total = _manual_accuracy([out], cfg)
        assert (result.n_correct, result.n_truth) == (correct, total)
    # the thresholds went through the tool config: the same segments and fits, so only
    # the fixed point's votes (its thresholds differ) may change
    justified = out.reports["cgi_justified"]["segments"]
    assert [(s["start"], s["end"]) for s in justified] == [(s["start"], s["end"])
                                                          for s in reported]
    for a, b in zip(reported, justified, strict=True):
        assert {k: v for k, v in a["votes"].items() if k != "fixed_point"} == {
            k: v for k, v in b["votes"].items() if k != "fixed_point"}
    assert any(a["votes"]["fixed_point"] != b["votes"]["fixed_point"]
               for a, b in zip(reported, justified, strict=True))


def test_configured_replaces_options_and_thresholds(rp: ModuleType, tmp_path: Path) -> None:
    rng = rp.trial_rng(0, "sabre", 0, 0)
    demo = rp.simulate_demonstration(("planar",), rng, tool="constraint_sabre")
    path = rp.write_demonstration(demo, tmp_path, "one", "mcap")
    loaded = rp.api.load(path)
    # the demo's written config: Table 3, and cgi's defaults for the types it lacks
    assert loaded.config.thresholds == DEFAULT_THRESHOLDS
    for cfg in ("paper", "cgi_justified", "cgi_free_space"):
        new = rp.configured(loaded, cfg)
        assert new.config.inference == rp.CONFIGS[cfg]
        assert new.config.thresholds == rp.thresholds_of(cfg)
        assert new.config.segmentation == loaded.config.segmentation
        assert new.samples is loaded.samples
    assert loaded.config.thresholds == DEFAULT_THRESHOLDS  # the original is unchanged


def test_sampling_experiment(rp: ModuleType) -> None:
    points, info = rp.sampling_experiment(0, sizes=(6, 40, 10_000), repeats=2, duration_s=3.0)
    n = info["n_samples"]
    assert n == 360
    cont = {p.n_samples: p for p in points if p.selection == "contiguous"}
    rand = {p.n_samples: p for p in points if p.selection == "random"}
    assert sorted(cont) == sorted(rand) == [6, 40, n]
    # all samples: both selections fit the same batch -> the same fit
    assert cont[n].fit_error_m == pytest.approx(rand[n].fit_error_m)
    assert rand[n].repeats == 1 and rand[6].repeats == 2
    # with every sample the fit is within the paper's point-on-plane position threshold
    assert cont[n].fit_error_m < rp.PAPER_THRESHOLDS["point_on_plane"].position
    assert rand[6].fit_error_min_m <= rand[6].fit_error_m <= rand[6].fit_error_max_m
    # the paper's point: few contiguous samples from the (resting) start fit badly
    assert cont[6].fit_error_m > 10 * cont[n].fit_error_m
    text = rp.sampling_csv(points)
    lines = text.strip().splitlines()
    assert lines[0].split(",")[:2] == ["selection", "n_samples"]
    assert len(lines) == 1 + len(points)


def test_run_all_writes_markdown_and_json(rp: ModuleType, tmp_path: Path) -> None:
    out_dir = tmp_path / "out"
    doc = rp.run_all(out_dir, trials=1, seed=4, jobs=1, studies=["tongs"],
                     configs=["kinematics", "cgi_free_space"], sampling=True,
                     sampling_repeats=1, sampling_sizes=(8, 10_000), figures=False)
    names = sorted(p.name for p in out_dir.iterdir())
    assert names == ["outcomes.json", "results.json", "results.md", "sampling.csv"]
    data = json.loads((out_dir / "results.json").read_text())
    assert data["summary"]["trials"] == 1
    outcomes = json.loads((out_dir / "outcomes.json").read_text())
    assert outcomes["outcomes"] == data["outcomes"]
    answers = outcomes["outcomes"]["tongs"]["reported"]["kinematics"]
    assert sorted(answers) == sorted(f"tongs_{t}_000.segment#0" for t in rp.TONGS_TYPES)
    assert answers == {f"{tr['name']}.segment#0": tr["reports"]["kinematics"]["segments"][0]
                       ["constraint"] for tr in data["trials"]["tongs"]}
    trials = data["trials"]["tongs"]
    assert len(trials) == len(rp.TONGS_TYPES)
    assert set(data["studies"]["tongs"]) == {"kinematics"}  # cgi_free_space: sabre only
    assert data["configs"]["kinematics"]["thresholds"] == "paper_table3"
    assert data["configs"]["kinematics"]["studies"] == ["tongs"]
    assert data["configs"]["cgi_free_space"]["studies"] == []
    fp = data["thresholds"]["noise_justified"]["fixed_point"]
    assert fp["position"] == rp.NOISE_JUSTIFIED_THRESHOLDS["fixed_point"].position
    for cfg in ("kinematics",):
        per_type = data["studies"]["tongs"][cfg]["per_type"]
        assert set(per_type) == set(rp.TONGS_TYPES)
        for t, entry in per_type.items():
            hits = [tr for tr in trials if tr["truth"]["segments"][0]["type"] == t]
            ok = sum(tr["reports"][cfg]["segments"][0]["constraint"] == t for tr in hits)
            assert entry["n_correct"] == ok and entry["n_truth"] == len(hits)
    md = (out_dir / "results.md").read_text()
    assert "| Constraint | Accuracy | Fit error mean | S.D. | Min | Max |" in md
    assert "### `kinematics`" in md and "## Sampling" in md
    for t in rp.TONGS_TYPES:
        assert f"| {t} |" in md
    assert doc["summary"]["seed"] == 4


def test_bad_arguments_are_usage_errors(rp: ModuleType) -> None:
    with pytest.raises(SystemExit):
        rp.parse_args(["--trials", "0"])
    with pytest.raises(SystemExit):
        rp.parse_args(["--configs", "nonsense"])
    args = rp.parse_args(["--trials", "2", "--studies", "sabre"])
    assert args.trials == 2 and args.studies == ["sabre"] and args.out == Path("experiments/out")


def test_noise_scale(rp: ModuleType) -> None:
    base = rp.NoiseModel()
    doubled = rp.scaled_noise(2.0)
    assert doubled.position_m == pytest.approx(2 * base.position_m)
    assert doubled.force_n == pytest.approx(2 * base.force_n)
    assert rp.scaled_noise(0.0) == rp.NoiseModel.none()
    # noise-free data: the right model fits to numerical precision
    out = rp.run_tongs_trial(
        rp.TrialTask("tongs", 0, 0, ("prismatic",), 1, ("kinematics",), 0.0))
    seg = out.reports["kinematics"]["segments"][0]
    assert seg["constraint"] == "prismatic"
    assert seg["fit_error"]["mean"] < 1e-6


def test_gentle_trials(rp: ModuleType) -> None:
    tasks = rp.study_tasks("tongs", 1, 0, ["kinematics"], gentle=True)
    assert all(t.gentle for t in tasks)
    out = rp.run_tongs_trial(tasks[0])  # prismatic, small reaction forces
    seg = out.reports["kinematics"]["segments"][0]
    assert out.truth["segments"][0]["type"] == "prismatic"
    assert seg["n_samples"] == 720 and seg["fit_error"] is not None
