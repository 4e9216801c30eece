"""Ablation of the inference core: what the force/moment criteria and each departure from
the paper buy, on simulated segments of every type (default noise, 120 Hz).

Configurations (all with the paper's Table 3 thresholds):

* ``full``: default ``InferenceOptions`` (force/moment voting, gravity estimation,
  moment weighting L = 0.1 m, orientation term in the kinematic criterion);
* ``position_votes``: the paper's voting on the kinematic criterion alone (the paper
  reports 57 % without force and moment information);
* ``position_votes (paper)``: the same with the paper's position-only kinematic criterion;
* ``kinematics``: least-DOF model whose positions pass (kinematics-only recordings);
* ``no gravity`` / ``no moment weighting`` / ``no orientation term``: one departure off;
* ``no velocity weight``: delta Phi weighted 1 s in the fit objective (the paper);
* ``paper``: every departure off (force/moment voting as published);
* ``paper, position_votes``: the published method without force and moment.

Each segment is fitted once per fit objective (only ``velocity_weight_s`` changes the
fit); every configuration then scores and votes, exactly as ``infer_segment`` does.

    python benchmarks/ablation_core.py [--trials 10] [--duration 5] [--seed 0]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from cgi_infer.core.constraint_types import PAPER_CONSTRAINT_TYPES as CONSTRAINT_TYPES
from cgi_infer.core.fit import batch_from_samples, fit_model, fit_sample_indices
from cgi_infer.core.infer import resolve_mode, score_candidate
from cgi_infer.core.models import MODELS
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.samples import Samples
from cgi_infer.core.select import select
from cgi_infer.core.sim import SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import PAPER_THRESHOLDS

BASE = InferenceOptions()
CONFIGS: dict[str, InferenceOptions] = {
    "full": BASE,
    "position_votes": dataclasses.replace(BASE, selection="position_votes"),
    "position_votes (paper)": dataclasses.replace(BASE, selection="position_votes",
                                                  kinematic_orientation=False),
    "kinematics": dataclasses.replace(BASE, selection="kinematics"),
    "no gravity": dataclasses.replace(BASE, gravity=False),
    "no moment weighting": dataclasses.replace(BASE, moment_length_m=None),
    "no orientation term": dataclasses.replace(BASE, kinematic_orientation=False),
    "no velocity weight": dataclasses.replace(BASE, velocity_weight_s=1.0),
    "paper": dataclasses.replace(BASE, gravity=False, moment_length_m=None,
                                 kinematic_orientation=False, velocity_weight_s=1.0),
    "paper, position_votes": dataclasses.replace(
        BASE, selection="position_votes", gravity=False, moment_length_m=None,
        kinematic_orientation=False, velocity_weight_s=1.0),
}

#: The paper's six models: this ablation reproduces the paper's method and its variants.
PAPER_MODELS = {name: MODELS[name] for name in CONSTRAINT_TYPES}


def classify_all(samples: Samples, base: InferenceOptions) -> dict[str, str]:
    """The winner under every configuration for one segment (one fit per model)."""
    n = len(samples)
    fits_by_weight = {}
    for weight in sorted({o.velocity_weight_s for o in CONFIGS.values()}):
        rng = np.random.default_rng(base.seed)
        fit_batch = batch_from_samples(samples.select(fit_sample_indices(n, base.fit_samples,
                                                                         rng)))
        fits_by_weight[weight] = {
            name: fit_model(model, fit_batch, restarts=base.restarts,
                            optimizer=base.optimizer, rng=rng, velocity_weight_s=weight)
            for name, model in PAPER_MODELS.items()
        }
    out = {}
    for label, options in CONFIGS.items():
        fits = fits_by_weight[options.velocity_weight_s]
        mode = resolve_mode(samples, options)
        votes = [
            score_candidate(model, samples, fits[name], PAPER_THRESHOLDS[name], options,
                            use_wrench=mode == "force").votes()
            for name, model in PAPER_MODELS.items()
        ]
        out[label] = select(votes, n, mode, min_fraction=options.min_eligible_fraction,
                            kinematic_fraction=options.kinematic_fraction)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10, help="segments per type")
    parser.add_argument("--duration", type=float, default=5.0, help="segment length (s)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    sim_options = SimulationOptions(duration_s=args.duration)
    correct = {label: dict.fromkeys(CONSTRAINT_TYPES, 0) for label in CONFIGS}
    confusions: dict[str, dict[tuple[str, str], int]] = {label: {} for label in CONFIGS}
    t0 = time.perf_counter()
    for i, ctype in enumerate(CONSTRAINT_TYPES):
        for trial in range(args.trials):
            seed = args.seed + 1000 * i + trial
            sim = simulate_segment(ctype, np.random.default_rng(seed), sim_options)
            for label, winner in classify_all(sim.samples, BASE).items():
                correct[label][ctype] += winner == ctype
                if winner != ctype:
                    key = (ctype, winner)
                    confusions[label][key] = confusions[label].get(key, 0) + 1
    elapsed = time.perf_counter() - t0

    short = {"fixed_point": "fixed", "point_on_plane": "pt/plane",
             "concentric_cylinder": "cylinder", "planar": "planar", "prismatic": "prism",
             "axial_rotation": "hinge"}
    print(f"{args.trials} segments per type, {args.duration:g} s at "
          f"{sim_options.rate_hz:g} Hz, default noise; accuracy (%)")
    header = f"{'configuration':24s}" + "".join(f"{short[c]:>9s}" for c in CONSTRAINT_TYPES)
    print(header + f"{'all':>8s}")
    for label in CONFIGS:
        row = correct[label]
        cells = "".join(f"{100 * row[c] / args.trials:9.0f}" for c in CONSTRAINT_TYPES)
        total = 100 * sum(row.values()) / (args.trials * len(CONSTRAINT_TYPES))
        print(f"{label:24s}{cells}{total:8.1f}")
    print("\nmisclassifications (true -> chosen: count)")
    for label in CONFIGS:
        items = sorted(confusions[label].items(), key=lambda kv: -kv[1])
        text = ", ".join(f"{short[t]}->{short.get(w, w)}: {k}" for (t, w), k in items)
        print(f"  {label:24s} {text or '-'}")
    print(f"\n{elapsed:.1f} s")


if __name__ == "__main__":
    main()
