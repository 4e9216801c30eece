#!/usr/bin/env python3
"""Reproduce the experiments of the CoRL 2018 paper on simulated demonstrations.

Three studies, each scored with the project's own evaluation code
(:mod:`cgi_infer.core.evaluate`):

* ``tongs`` -- the paper's instrumented-tongs study (its Table 1): five constraint types
  (prismatic, axial_rotation, fixed_point, point_on_plane, planar), ``--trials`` single
  segments each, simulated by :func:`cgi_infer.core.sim.simulate_segment` (gravity on, the
  default noise) and inferred by :func:`cgi_infer.core.infer.infer_segment`.
* ``tongs_weightless`` -- the same trials simulated without the object's weight (the
  setting in which the paper's equations, which do not model gravity, are exact).
* ``sabre`` -- the constraint-sabre study: ``--trials`` multi-interaction demonstrations,
  each holding the four types (prismatic = the paper's "linear", axial_rotation,
  concentric_cylinder, planar) in a random order with free-space motion between them,
  simulated by :func:`cgi_infer.core.sim.demonstration.simulate_demonstration`, written as
  an MCAP recording with its tool config and run through the whole pipeline
  (:func:`cgi_infer.api.load`: readers, synchronisation, once per demonstration; then per
  configuration :func:`cgi_infer.api.run_inference`: segmentation, inference).

Every trial is inferred under several configurations (:data:`CONFIGS`), WITH and WITHOUT
the force and moment criteria:

* ``cgi_default`` -- ``InferenceOptions()``: force/moment voting with cgi's departures
  (gravity estimation, moment length L = 0.1 m, orientation in the kinematic criterion);
* ``paper`` -- force/moment voting with all departures off (``gravity=False,
  moment_length_m=None, kinematic_orientation=False, velocity_weight_s=1.0``), the paper's
  method;
* ``position_votes`` -- without force and moment: voting on the kinematic criterion
  alone (cgi's orientation-aware criterion);
* ``paper_position_votes`` -- the paper's own ablation: position-only criterion, votes;
* ``kinematics`` -- without force and moment: the least-DOF model that explains the
  positions (cgi's kinematics-only selection);
* ``cgi_justified`` -- ``cgi_default`` with
  :data:`cgi_infer.core.thresholds.NOISE_JUSTIFIED_THRESHOLDS` (Table 3 with the fixed
  point's position threshold 0.5 mm and moment threshold 0.02 N m, justified for 0.1 mm
  mocap noise) instead of Table 3;
* ``cgi_free_space`` (sabre only) -- ``cgi_default`` with ``gravity_source="free_space"``:
  the object's weight fitted by the segmentation to the free-space motion.

Every other configuration uses the paper's thresholds (Table 3). The thresholds are part of
a configuration (:data:`CONFIG_THRESHOLDS`): the tongs trials pass them to
:func:`~cgi_infer.core.infer.infer_segment`, the sabre trials put them into the loaded
recording's tool config (:func:`configured`) before :func:`cgi_infer.api.run_inference`.

A fourth experiment reproduces the paper's sampling figure: the point-on-plane model fit
on ``k`` contiguous samples (from the segment's start) vs ``k`` random samples of one
segment, the fit error (position criterion, m) measured over the whole segment.

Outputs in ``--out`` (default ``experiments/out/``): ``results.md``, ``results.json``,
``outcomes.json`` (every trial's answer per configuration, from which the headline tables
are computed; ``docs/results_outcomes.json`` is the copy the results page's tables come
from), ``sampling.csv`` and, when matplotlib is installed, ``accuracy.png`` and ``sampling.png``.
Each file is written atomically. Run::

    python experiments/reproduce_paper.py --trials 10 --seed 0 --jobs 2

Trials are seeded from ``(seed, study, type, trial)``, so results do not depend on
``--jobs``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import platform
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

import cgi_infer
from cgi_infer import api
from cgi_infer.core.evaluate import (
    KNOWN_TYPES,
    EvaluationResult,
    evaluate,
    geometric_errors,
    parse_report,
    parse_truth,
)
from cgi_infer.core.fit import batch_from_samples, fit_model
from cgi_infer.core.infer import infer_segment
from cgi_infer.core.models import MODELS
from cgi_infer.core.options import PAPER_OPTIONS, InferenceOptions
from cgi_infer.core.sim import NoiseModel, SimulationOptions, simulate_segment
from cgi_infer.core.sim.demonstration import simulate_demonstration
from cgi_infer.core.thresholds import (
    NOISE_JUSTIFIED_THRESHOLDS,
    PAPER_THRESHOLDS,
    Thresholds,
)
from cgi_infer.errors import CgiError
from cgi_infer.io.atomic import write_text_atomic
from cgi_infer.io.demonstrations import write_demonstration
from cgi_infer.io.evaluation import result_to_dict
from cgi_infer.io.loading import LoadedRecording

# --------------------------------------------------------------------------- setup

TONGS_TYPES: tuple[str, ...] = (
    "prismatic",
    "axial_rotation",
    "fixed_point",
    "point_on_plane",
    "planar",
)
SABRE_TYPES: tuple[str, ...] = ("prismatic", "axial_rotation", "concentric_cylinder", "planar")

#: The inference configurations every trial is run under.
CONFIGS: dict[str, InferenceOptions] = {
    "cgi_default": InferenceOptions(),
    "paper": PAPER_OPTIONS,
    "position_votes": InferenceOptions(selection="position_votes"),
    "paper_position_votes": replace(PAPER_OPTIONS, selection="position_votes"),
    "kinematics": InferenceOptions(selection="kinematics"),
    "cgi_justified": InferenceOptions(),
    "cgi_free_space": InferenceOptions(gravity_source="free_space"),
}
#: The thresholds of each configuration, and their names for the tables.
THRESHOLD_SETS: dict[str, Mapping[str, Thresholds]] = {
    "paper_table3": PAPER_THRESHOLDS,
    "noise_justified": NOISE_JUSTIFIED_THRESHOLDS,
}
CONFIG_THRESHOLDS: dict[str, str] = {
    **dict.fromkeys(CONFIGS, "paper_table3"),
    "cgi_justified": "noise_justified",
}
#: Configurations that only make sense in some studies (default: every study).
#: ``cgi_free_space`` needs free-space motion around the segments, which the single-segment
#: tongs trials do not have (there it falls back to ``cgi_default``).
CONFIG_STUDIES: dict[str, tuple[str, ...]] = {"cgi_free_space": ("sabre",)}
#: One line per configuration for the tables.
CONFIG_NOTES: dict[str, str] = {
    "cgi_default": "force+moment voting; gravity estimated, L = 0.1 m, orientation in the "
    "kinematic criterion, velocity equations weighted 0.1 s in the fit (cgi defaults)",
    "paper": "force+moment voting, all departures off (core.options.PAPER_OPTIONS: "
    "gravity=False, moment_length_m=None, kinematic_orientation=False, velocity_weight_s=1.0, "
    "angle_weight_m=1.0, min_motion_m=0, undecided_ties=False, loss='linear', "
    "kinematic_criteria='paper')",
    "position_votes": "WITHOUT force/moment: votes on the kinematic criterion alone "
    "(orientation-aware)",
    "paper_position_votes": "WITHOUT force/moment: votes on the paper's position-only "
    "kinematic criterion",
    "kinematics": "WITHOUT force/moment: least-DOF model explaining >= 90 % of the positions",
    "cgi_justified": "cgi_default with the noise-justified thresholds (Table 3 but fixed "
    "point position 0.5 mm, moment 0.02 N m)",
    "cgi_free_space": "cgi_default with gravity_source=free_space: the weight fitted by the "
    "segmentation to the free-space motion (sabre only)",
}

STUDIES: tuple[str, ...] = ("tongs", "tongs_weightless", "sabre")
_STUDY_CODES = {"tongs": 1, "tongs_weightless": 2, "sabre": 3, "sampling": 4}

#: The paper's Table 1 (instrumented tongs): accuracy, fit error mean, s.d., min, max (m).
PAPER_TABLE1: dict[str, tuple[float, float, float, float, float]] = {
    "prismatic": (1.00, 0.000104, 1.99e-05, 6.58e-05, 0.00014),
    "axial_rotation": (1.00, 0.00106, 0.000247, 0.000449, 0.00148),
    "fixed_point": (0.75, 0.000771, 0.000177, 0.000573, 0.00135),
    "point_on_plane": (1.00, 0.000166, 4.26e-05, 0.000110, 0.000248),
    "planar": (1.00, 0.000894, 0.000445, 0.000440, 0.00249),
}
#: The paper's constraint-sabre accuracies (its text; "linear" = prismatic).
PAPER_SABRE_ACCURACY: dict[str, float] = {
    "prismatic": 0.87,
    "axial_rotation": 0.96,
    "concentric_cylinder": 0.91,
    "planar": 1.00,
}
#: Tongs overall accuracy the paper reports without force and moment thresholding.
PAPER_TONGS_WITHOUT_FM = 0.57

#: Sample counts of the sampling experiment (clipped to the segment length).
SAMPLING_SIZES: tuple[int, ...] = (4, 6, 10, 15, 25, 40, 60, 90, 120, 180, 240, 360, 480, 720,
                                   960)


def trial_rng(seed: int, study: str, type_index: int, trial: int) -> np.random.Generator:
    """The generator of one trial, independent of the order trials run in."""
    return np.random.default_rng(
        np.random.SeedSequence([seed, _STUDY_CODES[study], type_index, trial])
    )


def thresholds_of(config: str) -> dict[str, Thresholds]:
    """The per-type thresholds of configuration ``config``."""
    return dict(THRESHOLD_SETS[CONFIG_THRESHOLDS[config]])


def study_configs(study: str, configs: Sequence[str] = tuple(CONFIGS)) -> tuple[str, ...]:
    """The configurations of ``configs`` that apply to ``study`` (:data:`CONFIG_STUDIES`)."""
    return tuple(c for c in configs if study in CONFIG_STUDIES.get(c, STUDIES))


def configured(loaded: LoadedRecording, config: str) -> LoadedRecording:
    """``loaded`` with its tool config's inference options and thresholds replaced by those
    of configuration ``config`` (what :func:`cgi_infer.api.run_inference` uses)."""
    tool = replace(loaded.config, inference=CONFIGS[config], thresholds=thresholds_of(config))
    return replace(loaded, config=tool)


def options_fields(options: InferenceOptions) -> dict[str, object]:
    """Every field of ``options`` (the configuration as the results file records it)."""
    return {f.name: getattr(options, f.name) for f in fields(options)}


def _slim_segment(seg: Mapping[str, Any]) -> dict[str, Any]:
    """A report segment (``docs/format.md``) without its candidate list."""
    keys = ("start", "end", "n_samples", "constraint", "dof", "parameters", "fit_error",
            "votes")
    return {k: seg[k] for k in keys if k in seg}


# --------------------------------------------------------------------------- trials


@dataclass(frozen=True)
class TrialTask:
    """One trial to run: ``types`` in order (one for the tongs, four for the sabre)."""

    study: str
    trial: int
    type_index: int
    types: tuple[str, ...]
    seed: int
    configs: tuple[str, ...]
    noise_scale: float = 1.0
    gentle: bool = False


@dataclass
class TrialOutcome:
    """A trial's truth entry (``docs/format.md``) and one slim report per configuration."""

    study: str
    name: str
    truth: dict[str, Any]
    reports: dict[str, dict[str, Any]]
    seconds: float
    errors: dict[str, str] = field(default_factory=dict)


def scaled_noise(scale: float) -> NoiseModel:
    """The simulator's default :class:`NoiseModel` with every s.d. times ``scale``."""
    base = NoiseModel()
    return NoiseModel(**{f.name: scale * getattr(base, f.name) for f in fields(base)})


def run_tongs_trial(task: TrialTask) -> TrialOutcome:
    """Simulate one single-segment tongs trial and infer it under every configuration."""
    t0 = time.perf_counter()
    (constraint,) = task.types
    rng = trial_rng(task.seed, task.study, task.type_index, task.trial)
    sim_options = SimulationOptions(gravity=task.study != "tongs_weightless",
                                    noise=scaled_noise(task.noise_scale))
    if task.gentle:  # the demonstration simulator's "gentle" wrench scales
        sim_options = replace(sim_options, reaction_force_n=0.4, reaction_moment_nm=0.01,
                              friction_force_n=0.1, friction_moment_nm=0.003)
    seg = simulate_segment(constraint, rng, sim_options)
    name = f"{task.study}_{constraint}_{task.trial:03d}"
    t_ns = seg.samples.t_ns
    truth = {
        "file": f"{name}.segment",
        "config": "default:instrumented_tongs",
        "tool": "instrumented_tongs",
        "segments": [{"start": int(t_ns[0]) * 1e-9, "end": int(t_ns[-1]) * 1e-9,
                      "type": constraint, "params": seg.params}],
    }
    reports: dict[str, dict[str, Any]] = {}
    errors: dict[str, str] = {}
    for cfg in task.configs:
        try:
            result = infer_segment(seg.samples, thresholds_of(cfg), CONFIGS[cfg])
        except CgiError as err:
            errors[cfg] = str(err)
            reports[cfg] = {"segments": []}
            continue
        reports[cfg] = {"segments": [_slim_segment(result.to_report())]}
    return TrialOutcome(task.study, name, truth, reports, time.perf_counter() - t0, errors)


def run_sabre_trial(task: TrialTask) -> TrialOutcome:
    """Simulate one constraint-sabre demonstration, write it as MCAP with its tool config,
    load it (reader, synchronisation) once and run segmentation and inference on it under
    every configuration (its options and thresholds put into the tool config)."""
    t0 = time.perf_counter()
    rng = trial_rng(task.seed, task.study, task.type_index, task.trial)
    order = tuple(task.types[i] for i in rng.permutation(len(task.types)))
    demo = simulate_demonstration(order, rng, tool="constraint_sabre",
                                  options=SimulationOptions(noise=scaled_noise(task.noise_scale)),
                                  gentle=task.gentle)
    name = f"sabre_{task.trial:03d}"
    reports: dict[str, dict[str, Any]] = {}
    errors: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="cgi_reproduce_") as tmp:
        path = write_demonstration(demo, Path(tmp), name, "mcap")
        try:
            loaded: LoadedRecording | None = api.load(path)
        except CgiError as err:
            loaded = None
            errors = {cfg: str(err) for cfg in task.configs}
        for cfg in task.configs:
            if loaded is None:
                reports[cfg] = {"segments": []}
                continue
            try:
                run = api.run_inference(configured(loaded, cfg), recording_name=str(path))
            except CgiError as err:
                errors[cfg] = str(err)
                reports[cfg] = {"segments": []}
                continue
            segments = run.report.to_dict()["segments"]
            reports[cfg] = {"segments": [_slim_segment(s) for s in segments]}
    truth = demo.truth_entry(f"{name}.mcap", f"{name}.yaml")
    return TrialOutcome(task.study, name, truth, reports, time.perf_counter() - t0, errors)


def run_trial(task: TrialTask) -> TrialOutcome:
    """Dispatch on the study (the process pool's work function)."""
    return run_sabre_trial(task) if task.study == "sabre" else run_tongs_trial(task)


def study_tasks(study: str, trials: int, seed: int,
                configs: Sequence[str] = tuple(CONFIGS),
                noise_scale: float = 1.0, gentle: bool = False) -> list[TrialTask]:
    """The trials of one study: ``trials`` per type (tongs) or demonstrations (sabre), each
    under the configurations of ``configs`` that apply to the study."""
    configs = study_configs(study, configs)
    if study == "sabre":
        return [TrialTask(study, i, 0, SABRE_TYPES, seed, tuple(configs), noise_scale, gentle)
                for i in range(trials)]
    return [
        TrialTask(study, i, k, (c,), seed, tuple(configs), noise_scale, gentle)
        for k, c in enumerate(TONGS_TYPES)
        for i in range(trials)
    ]


def run_tasks(tasks: Sequence[TrialTask], jobs: int,
              progress: Callable[[TrialOutcome], None] | None = None) -> list[TrialOutcome]:
    """Run ``tasks`` (in a process pool of ``jobs`` workers when ``jobs > 1``), in order."""
    outcomes: list[TrialOutcome] = []
    if jobs <= 1:
        for task in tasks:
            outcomes.append(run_trial(task))
            if progress is not None:
                progress(outcomes[-1])
        return outcomes
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for out in pool.map(run_trial, tasks):
            outcomes.append(out)
            if progress is not None:
                progress(out)
    return outcomes


def score(outcomes: Sequence[TrialOutcome], config: str) -> EvaluationResult:
    """Evaluate the reports of ``config`` against the trials' truth (IoU >= 0.5 matching)."""
    truth = parse_truth([o.truth for o in outcomes])
    reports = {e.stem: parse_report(o.reports[config]) for e, o in zip(truth, outcomes,
                                                                        strict=True)}
    return evaluate(truth, reports)


# --------------------------------------------------------------------------- sampling


@dataclass(frozen=True)
class SamplingPoint:
    """Fit error of the point-on-plane model fit on ``n_samples`` samples.

    ``fit_error_m`` is the mean position criterion (paper Table 2) over the whole
    segment; for ``random`` the mean / min / max over the repeats (``repeats`` draws).
    ``normal_deg`` and ``point_body_mm`` are the parameter errors against the truth
    (mean over the repeats for ``random``).
    """

    selection: str  # "contiguous" or "random"
    n_samples: int
    fit_error_m: float
    fit_error_min_m: float
    fit_error_max_m: float
    normal_deg: float
    point_body_mm: float
    repeats: int


def _fit_point_on_plane(samples: Any, idx: np.ndarray, full: Any, truth: Mapping[str, Any],
                        rng: np.random.Generator) -> tuple[float, float, float]:
    model = MODELS["point_on_plane"]
    opts = InferenceOptions()
    try:
        fit = fit_model(model, batch_from_samples(samples.select(idx)), restarts=opts.restarts,
                        rng=rng, velocity_weight_s=opts.velocity_weight_s)
    except (CgiError, ValueError):
        return float("nan"), float("nan"), float("nan")
    err = float(np.mean(model.kinematic_error(full, fit.alpha)))
    params = model.report_parameters(fit.alpha, full)
    geo = geometric_errors(
        {k: np.asarray(v, dtype=np.float64) for k, v in truth.items()},
        {k: np.asarray(v, dtype=np.float64) for k, v in params.items()},
    )
    return err, geo.get("plane_normal_world_deg", float("nan")), geo.get("point_body_mm",
                                                                          float("nan"))


def sampling_experiment(seed: int, sizes: Sequence[int] = SAMPLING_SIZES, repeats: int = 5,
                        duration_s: float = 8.0) -> tuple[list[SamplingPoint], dict[str, Any]]:
    """The paper's sampling figure on one simulated point-on-plane segment.

    Returns the points (contiguous first, then random, by increasing ``n_samples``) and
    a description of the segment (duration, rate, samples, truth parameters).
    """
    rng = trial_rng(seed, "sampling", 0, 0)
    options = SimulationOptions(duration_s=duration_s)
    seg = simulate_segment("point_on_plane", rng, options)
    samples = seg.samples
    n = len(samples)
    full = batch_from_samples(samples)
    sizes = sorted({min(int(k), n) for k in sizes if k >= 4})
    points: list[SamplingPoint] = []
    for k in sizes:
        e, nd, pb = _fit_point_on_plane(samples, np.arange(k), full, seg.params,
                                        np.random.default_rng(0))
        points.append(SamplingPoint("contiguous", k, e, e, e, nd, pb, 1))
    for k in sizes:
        draws = [
            _fit_point_on_plane(samples, np.sort(rng.choice(n, size=k, replace=False)), full,
                                seg.params, np.random.default_rng(r))
            for r in range(repeats if k < n else 1)
        ]
        arr = np.array(draws)
        points.append(SamplingPoint(
            "random", k, float(np.nanmean(arr[:, 0])), float(np.nanmin(arr[:, 0])),
            float(np.nanmax(arr[:, 0])), float(np.nanmean(arr[:, 1])),
            float(np.nanmean(arr[:, 2])), len(draws),
        ))
    info = {"duration_s": duration_s, "rate_hz": options.rate_hz, "n_samples": n,
            "params": seg.params}
    return points, info


def sampling_csv(points: Sequence[SamplingPoint]) -> str:
    """The sampling figure's data as CSV (one row per selection and sample count)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    names = [f.name for f in fields(SamplingPoint)]
    writer.writerow(names)
    for p in points:
        writer.writerow([getattr(p, k) if not isinstance(getattr(p, k), float)
                         else f"{getattr(p, k):.6g}" for k in names])
    return buf.getvalue()


# --------------------------------------------------------------------------- rendering


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100.0 * x:.0f} %"


def _num(x: float | None) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.3g}"


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def table1(result: EvaluationResult, paper: Mapping[str, tuple[float, ...]] | None = None) -> str:
    """The paper's Table 1 for one study and configuration: per type accuracy (correct /
    trials) and statistics of the selected model's ``fit_error.mean`` (m) over the
    correctly classified trials; the paper's values beside it when given."""
    header = ["Constraint", "Accuracy", "Fit error mean", "S.D.", "Min", "Max"]
    if paper:
        header += ["Paper acc.", "Paper mean"]
    rows = []
    for t in result.per_type:
        fe = t.fit_error
        row = [t.type, f"{_pct(t.accuracy)} ({t.n_correct}/{t.n_truth})",
               _num(fe.mean if fe else None), _num(fe.sd if fe else None),
               _num(fe.min if fe else None), _num(fe.max if fe else None)]
        if paper:
            p = paper.get(t.type)
            row += [_pct(p[0]) if p else "–", _num(p[1]) if p and len(p) > 1 else "–"]
        rows.append(row)
    return _table(header, rows)


#: One study's per-trial answers: ``truth`` maps each truth segment (``"file#index"``) to
#: its type, ``reported[config]`` to the type the configuration reported for it
#: (``"missed"`` when no reported segment matched). The headline tables are computed from
#: these alone, so the page's tables can be checked against them and them against a
#: re-run of a few trials (``tests/test_results_page.py``).
StudyOutcomes = dict[str, dict[str, Any]]


def study_outcomes(by_config: Mapping[str, EvaluationResult]) -> StudyOutcomes:
    """The per-truth-segment answers of one study's configurations."""
    first = next(iter(by_config.values()))
    return {
        "truth": {f"{s.file}#{s.truth_index}": s.truth_type for s in first.segments},
        "reported": {cfg: {f"{s.file}#{s.truth_index}": s.reported_type for s in r.segments}
                     for cfg, r in by_config.items()},
    }


def _accuracies(outcomes: StudyOutcomes) -> dict[str, tuple[dict[str, float], float]]:
    """Per configuration: accuracy per truth type (in the evaluation's type order) and
    overall, from :func:`study_outcomes`."""
    truth: Mapping[str, str] = outcomes["truth"]
    types = [t for t in KNOWN_TYPES if t in set(truth.values())]
    types += sorted(set(truth.values()) - set(types))
    out: dict[str, tuple[dict[str, float], float]] = {}
    for cfg, reported in outcomes["reported"].items():
        right = {k: reported.get(k) == t for k, t in truth.items()}
        per_type = {t: sum(right[k] for k, tt in truth.items() if tt == t)
                    / sum(tt == t for tt in truth.values()) for t in types}
        out[cfg] = (per_type, sum(right.values()) / len(right))
    return out


def accuracy_table(outcomes: StudyOutcomes,
                   paper: Mapping[str, float] | None = None,
                   paper_overall: Mapping[str, float] | None = None) -> str:
    """Per-type and overall accuracy of one study (:func:`study_outcomes`), one column per
    configuration: the page's headline tables."""
    acc = _accuracies(outcomes)
    configs = list(acc)
    header = ["Constraint", *configs] + (["paper (reported)"] if paper else [])
    rows = []
    for t in acc[configs[0]][0]:
        row = [t] + [_pct(acc[c][0][t]) for c in configs]
        if paper:
            row.append(_pct(paper.get(t)))
        rows.append(row)
    overall = ["**overall**"] + [f"**{_pct(acc[c][1])}**" for c in configs]
    if paper:
        overall.append("; ".join(f"{k}: {_pct(v)}" for k, v in (paper_overall or {}).items())
                       or "–")
    rows.append(overall)
    return _table(header, rows)


def headline_table(study: str, outcomes: StudyOutcomes) -> str:
    """The accuracy-by-configuration table of ``study`` with the paper's figures beside."""
    if study == "sabre":
        return accuracy_table(outcomes, PAPER_SABRE_ACCURACY)
    paper_overall = {"with F/M (Table 1 mean)": 0.95, "without F/M": PAPER_TONGS_WITHOUT_FM}
    return accuracy_table(outcomes, {k: v[0] for k, v in PAPER_TABLE1.items()}, paper_overall)


def confusion_table(result: EvaluationResult) -> str:
    """Rows: truth type; columns: reported type (only columns with a count)."""
    cols = [c for c in result.reported_types
            if any(result.confusion[t][c] for t in result.types)]
    rows = [[t] + [str(result.confusion[t][c]) for c in cols] for t in result.types]
    return _table(["truth \\ reported", *cols], rows)


def render_markdown(summary: Mapping[str, Any],
                    results: Mapping[str, Mapping[str, EvaluationResult]],
                    sampling: Sequence[SamplingPoint], sampling_info: Mapping[str, Any]) -> str:
    """The Markdown results page."""
    out: list[str] = []
    add = out.append
    add("# cgi on the paper's experiments (simulated)\n")
    add(f"Generated by `{summary['command']}` with cgi {summary['cgi_version']} "
        f"(Python {summary['python']}, numpy {summary['numpy']}); seed {summary['seed']}, "
        f"{summary['trials']} trials per type, {summary['jobs']} job(s), noise x "
        f"{summary['noise_scale']:g} (mocap position s.d. "
        f"{1e3 * summary['noise']['position_m']:.2g} mm per axis, force s.d. "
        f"{summary['noise']['force_n']:.2g} N)"
        f"{', gentle interactions (reaction forces about 0.4 N)' if summary['gentle'] else ''}; "
        f"run time {summary['seconds_total']:.0f} s.\n")
    add("Accuracy = correct / trials (a missed or unmatched segment counts as wrong). "
        "Fit error = the selected model's `fit_error.mean` (m) over the correctly "
        "classified trials (the paper's Table 1 statistic; with `kinematic_orientation` the "
        "criterion includes the orientation term, so it is not comparable across "
        "configurations one to one).\n")
    add("Configurations:\n")
    for name, note in CONFIG_NOTES.items():
        if any(name in r for r in results.values()):
            add(f"- `{name}`: {note}; thresholds `{CONFIG_THRESHOLDS[name]}`")
    add("")
    add("Thresholds: `paper_table3` = the paper's Table 3; `noise_justified` = "
        "`NOISE_JUSTIFIED_THRESHOLDS` (Table 3 with fixed_point position "
        f"{1e3 * NOISE_JUSTIFIED_THRESHOLDS['fixed_point'].position:g} mm, moment "
        f"{NOISE_JUSTIFIED_THRESHOLDS['fixed_point'].moment:g} N m).\n")
    titles = {
        "tongs": "Instrumented tongs (paper Table 1), single segments, object weight included",
        "tongs_weightless": "Instrumented tongs, single segments, no object weight",
        "sabre": "Constraint sabre, multi-interaction demonstrations through the whole "
                 "pipeline (MCAP -> sync -> segmentation -> inference)",
    }
    for study, by_config in results.items():
        add(f"## {titles.get(study, study)}\n")
        add(f"Run time {summary['seconds'][study]:.0f} s.\n")
        add("### Accuracy by configuration\n")
        add(f"<!-- headline: {study} -->")
        add(headline_table(study, study_outcomes(by_config)))
        add("<!-- /headline -->")
        add("")
        if study == "sabre":
            seg = next(iter(by_config.values())).segmentation
            iou, ds, de = seg.iou, seg.abs_start_error_s, seg.abs_end_error_s
            add(f"Segmentation ({next(iter(by_config))}): {seg.found}/{seg.n_truth} "
                f"interactions found, {seg.missed} missed, {seg.invented} invented segments; "
                f"IoU mean {_num(iou.mean if iou else None)}, "
                f"|start error| mean {_num(ds.mean if ds else None)} s, "
                f"|end error| mean {_num(de.mean if de else None)} s.\n")
        for cfg, res in by_config.items():
            add(f"### `{cfg}`\n")
            paper = PAPER_TABLE1 if study != "sabre" else {
                k: (v,) for k, v in PAPER_SABRE_ACCURACY.items()}
            add(table1(res, paper))
            add("")
            add("Confusion matrix:\n")
            add(confusion_table(res))
            add("")
    if sampling:
        add("## Sampling (paper Figure: contiguous vs random samples)\n")
        add(f"One point-on-plane segment, {sampling_info['duration_s']:g} s at "
            f"{sampling_info['rate_hz']:g} Hz ({sampling_info['n_samples']} samples). The "
            "model is fit on the first k samples (contiguous, from the segment's start) or on "
            "k random samples (mean, min, max over the repeats); the fit error is the mean "
            "position criterion over the whole segment (m).\n")
        cont = {p.n_samples: p for p in sampling if p.selection == "contiguous"}
        rand = {p.n_samples: p for p in sampling if p.selection == "random"}
        rows = []
        for k in sorted(cont):
            c, r = cont[k], rand.get(k)
            rows.append([str(k), f"{k / sampling_info['rate_hz']:.2f}", _num(c.fit_error_m),
                         _num(c.normal_deg), _num(c.point_body_mm),
                         _num(r.fit_error_m if r else None),
                         f"{_num(r.fit_error_min_m)}–{_num(r.fit_error_max_m)}" if r else "–",
                         _num(r.normal_deg if r else None), _num(r.point_body_mm if r else None)])
        add(_table(["k", "k / rate (s)", "contiguous fit error", "normal (deg)",
                    "point_body (mm)", "random fit error", "random range", "normal (deg)",
                    "point_body (mm)"], rows))
        add("")
    return "\n".join(out) + "\n"


def write_figures(out_dir: Path, results: Mapping[str, Mapping[str, EvaluationResult]],
                  sampling: Sequence[SamplingPoint]) -> list[str]:
    """``accuracy.png`` and ``sampling.png`` via matplotlib; [] when it is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    written = []
    studies = list(results)
    fig, axes = plt.subplots(1, len(studies), figsize=(5.5 * len(studies), 4.2), squeeze=False)
    for ax, study in zip(axes[0], studies, strict=True):
        by_config = results[study]
        configs = list(by_config)
        types = list(next(iter(by_config.values())).types)
        width = 0.8 / max(1, len(configs))
        x = np.arange(len(types) + 1)
        for j, cfg in enumerate(configs):
            res = by_config[cfg]
            vals = [t.accuracy for t in res.per_type] + [res.accuracy or 0.0]
            ax.bar(x + (j - (len(configs) - 1) / 2) * width, np.array(vals) * 100, width,
                   label=cfg)
        ax.set_xticks(x, [*(t.replace("_", "\n") for t in types), "overall"], fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_ylabel("accuracy (%)")
        ax.set_title(study)
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    written.append(_save_figure(fig, out_dir / "accuracy.png"))
    plt.close(fig)
    if sampling:
        fig, ax = plt.subplots(figsize=(6, 4.2))
        for sel, style in (("contiguous", "o-"), ("random", "s-")):
            pts = [p for p in sampling if p.selection == sel]
            k = np.array([p.n_samples for p in pts])
            ax.plot(k, [p.fit_error_m for p in pts], style, label=sel)
            if sel == "random":
                ax.fill_between(k, [p.fit_error_min_m for p in pts],
                                [p.fit_error_max_m for p in pts], alpha=0.2)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("samples used in the fit")
        ax.set_ylabel("fit error over the segment (m)")
        ax.set_title("point on plane: contiguous vs random samples")
        ax.legend()
        fig.tight_layout()
        written.append(_save_figure(fig, out_dir / "sampling.png"))
        plt.close(fig)
    return written


def _save_figure(fig: Any, path: Path) -> str:
    """Save atomically (temporary name in the same folder, then rename)."""
    tmp = path.with_name(f".{path.name}.tmp.png")
    try:
        fig.savefig(tmp, dpi=110)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path.name


# --------------------------------------------------------------------------- main


def run_all(out_dir: Path, *, trials: int = 10, seed: int = 0, jobs: int = 1,
            studies: Sequence[str] = STUDIES, configs: Sequence[str] = tuple(CONFIGS),
            sampling: bool = True, sampling_repeats: int = 5,
            sampling_sizes: Sequence[int] = SAMPLING_SIZES, figures: bool = True,
            noise_scale: float = 1.0, gentle: bool = False,
            command: str = "", log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the studies and write ``results.md``, ``results.json``, ``sampling.csv`` (and the
    PNGs) into ``out_dir`` (created). Returns the JSON document."""
    say = log or (lambda msg: None)
    for cfg in configs:
        if cfg not in CONFIGS:
            raise SystemExit(f"unknown configuration {cfg!r}; choose from {', '.join(CONFIGS)}")
    for study in studies:
        if study not in STUDIES:
            raise SystemExit(f"unknown study {study!r}; choose from {', '.join(STUDIES)}")
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    seconds: dict[str, float] = {}
    results: dict[str, dict[str, EvaluationResult]] = {}
    trial_records: dict[str, list[dict[str, Any]]] = {}
    for study in studies:
        t0 = time.perf_counter()
        tasks = study_tasks(study, trials, seed, configs, noise_scale, gentle)
        used = study_configs(study, configs)
        if not used:
            continue
        say(f"{study}: {len(tasks)} trials x {len(used)} configurations")
        outcomes = run_tasks(tasks, jobs, lambda o: say(f"  {o.name}: {o.seconds:.1f} s"))
        results[study] = {cfg: score(outcomes, cfg) for cfg in used}
        trial_records[study] = [
            {"name": o.name, "truth": o.truth, "reports": o.reports, "seconds": o.seconds,
             "errors": o.errors}
            for o in outcomes
        ]
        seconds[study] = time.perf_counter() - t0
    points: list[SamplingPoint] = []
    info: dict[str, Any] = {}
    if sampling:
        t0 = time.perf_counter()
        say("sampling experiment")
        points, info = sampling_experiment(seed, sampling_sizes, sampling_repeats)
        seconds["sampling"] = time.perf_counter() - t0
    summary = {
        "command": command or "experiments/reproduce_paper.py",
        "cgi_version": cgi_infer.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "seed": seed,
        "trials": trials,
        "jobs": jobs,
        "noise_scale": noise_scale,
        "gentle": gentle,
        "noise": scaled_noise(noise_scale).__dict__,
        "seconds": seconds,
        "seconds_total": time.perf_counter() - t_start,
    }
    doc = {
        "summary": summary,
        "configs": {c: {**options_fields(CONFIGS[c]), "note": CONFIG_NOTES[c],
                        "thresholds": CONFIG_THRESHOLDS[c],
                        "studies": list(study_configs_of(c, studies))}
                    for c in configs},
        "thresholds": {name: {k: asdict(t) for k, t in th.items()}
                       for name, th in THRESHOLD_SETS.items()},
        "paper": {"tongs_table1": {k: dict(zip(("accuracy", "mean", "sd", "min", "max"), v,
                                               strict=True))
                                   for k, v in PAPER_TABLE1.items()},
                  "tongs_accuracy_without_force_moment": PAPER_TONGS_WITHOUT_FM,
                  "sabre_accuracy": PAPER_SABRE_ACCURACY},
        "studies": {s: {c: result_to_dict(r) for c, r in by.items()}
                    for s, by in results.items()},
        "trials": trial_records,
        "outcomes": {s: study_outcomes(by) for s, by in results.items()},
        "sampling": {"segment": info, "points": [p.__dict__ for p in points]},
    }
    text = json.dumps(doc, indent=1, allow_nan=False, default=_json_default)
    write_text_atomic(out_dir / "results.json", text)
    write_text_atomic(out_dir / "results.md", render_markdown(summary, results, points, info))
    write_text_atomic(out_dir / "outcomes.json", json.dumps(
        {"summary": {k: summary[k] for k in ("command", "cgi_version", "seed", "trials",
                                             "noise_scale", "gentle")},
         "outcomes": doc["outcomes"]}, indent=1) + "\n")
    if points:
        write_text_atomic(out_dir / "sampling.csv", sampling_csv(points))
    if figures:
        for name in write_figures(out_dir, results, points):
            say(f"wrote {out_dir / name}")
    say(f"wrote {out_dir / 'results.md'} and results.json in {summary['seconds_total']:.0f} s")
    return doc


def study_configs_of(config: str, studies: Sequence[str]) -> tuple[str, ...]:
    """The studies of ``studies`` that configuration ``config`` runs in."""
    return tuple(s for s in studies if config in study_configs(s, (config,)))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.floating | np.integer):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description="Reproduce the CoRL 2018 paper's experiments on simulated data with cgi.")
    parser.add_argument("--out", type=Path, default=Path("experiments/out"),
                        help="output folder (default experiments/out)")
    parser.add_argument("--trials", type=int, default=10,
                        help="trials per constraint type (tongs) / demonstrations (sabre)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument("--studies", nargs="+", default=list(STUDIES), choices=STUDIES)
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--no-sampling", action="store_true", help="skip the sampling figure")
    parser.add_argument("--sampling-repeats", type=int, default=5)
    parser.add_argument("--no-figures", action="store_true", help="CSV/Markdown only")
    parser.add_argument("--noise-scale", type=float, default=1.0,
                        help="multiply every s.d. of the simulator's default noise (the "
                        "sampling experiment keeps the default noise)")
    parser.add_argument("--gentle", action="store_true",
                        help="gentle interactions: reaction forces 0.3-0.5 N, small friction "
                        "(the regime where force and moment criteria help least)")
    args = parser.parse_args(argv)
    if args.trials < 1 or args.jobs < 1 or args.sampling_repeats < 1:
        parser.error("--trials, --jobs and --sampling-repeats must be at least 1")
    if not args.noise_scale >= 0.0:
        parser.error("--noise-scale must be >= 0")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    command = "experiments/reproduce_paper.py " + " ".join(
        sys.argv[1:] if argv is None else list(argv))
    run_all(args.out, trials=args.trials, seed=args.seed, jobs=args.jobs,
            studies=args.studies, configs=args.configs, sampling=not args.no_sampling,
            sampling_repeats=args.sampling_repeats, figures=not args.no_figures,
            noise_scale=args.noise_scale, gentle=args.gentle, command=command.strip(),
            log=lambda m: print(m, file=sys.stderr, flush=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
