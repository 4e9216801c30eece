"""Inference-core throughput: fit + score every candidate model on one simulated segment.

For each simulated type (default noise, 120 Hz, ``--samples`` samples, default
``InferenceOptions``: every registered model; ``--models paper``: the paper's six, which
issue 12's target is for) this times, best of ``--repeat`` runs,

* ``infer_segment`` end to end (the number issue 12 targets: 0.05 s for 2,000 samples;
  issue 2's target was 0.3 s),
* the same work split per model: the kinematic fit (``fit_model`` on the random fit
  samples) and the scoring (kinematic, force and moment criteria on all samples),

and prints the per-model breakdown with ``nfev``, what the end-to-end time spends beyond
the fits and scores (refits of the winner and runners-up, the winner's geometry refit and
standard errors, the selection) and the ratio to the target.

    python benchmarks/bench_core.py [--samples 2000] [--repeat 3] [--types planar,prismatic]
                                    [--models default|paper]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from cgi_infer.core.constraint_types import PAPER_CONSTRAINT_TYPES
from cgi_infer.core.fit import batch_from_samples, fit_model, fit_sample_indices
from cgi_infer.core.infer import infer_segment, score_candidate
from cgi_infer.core.models import MODELS
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.samples import Samples
from cgi_infer.core.sim import CONSTRAINT_TYPES, SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import PAPER_THRESHOLDS, required_thresholds

TARGET_S = 0.05
RATE_HZ = 120.0


@dataclass
class ModelTiming:
    fit_s: float
    score_s: float
    nfev: int
    starts: int


def time_breakdown(samples: Samples, options: InferenceOptions) -> dict[str, ModelTiming]:
    """One pass of infer_segment's work, timed per model (same seeds and calls)."""
    rng = np.random.default_rng(options.seed)
    n = len(samples)
    fit_batch = batch_from_samples(samples.select(fit_sample_indices(n, options.fit_samples,
                                                                     rng)))
    out: dict[str, ModelTiming] = {}
    for name in options.models:
        model = MODELS[name]
        t0 = time.perf_counter()
        fit = fit_model(model, fit_batch, restarts=options.restarts,
                        optimizer=options.optimizer, rng=rng)
        t1 = time.perf_counter()
        score_candidate(model, samples, fit, required_thresholds(name, PAPER_THRESHOLDS),
                        options, use_wrench=True)
        t2 = time.perf_counter()
        out[name] = ModelTiming(t1 - t0, t2 - t1, fit.nfev, fit.starts)
    return out


def best_of(repeat: int, samples: Samples, options: InferenceOptions
            ) -> tuple[float, dict[str, ModelTiming], str]:
    best_total = np.inf
    winner = ""
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = infer_segment(samples, PAPER_THRESHOLDS, options)
        best_total = min(best_total, time.perf_counter() - t0)
        winner = result.constraint
    best: dict[str, ModelTiming] = {}
    for _ in range(repeat):
        for name, timing in time_breakdown(samples, options).items():
            old = best.get(name)
            if old is None or timing.fit_s + timing.score_s < old.fit_s + old.score_s:
                best[name] = timing
    return float(best_total), best, winner


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--types", default="planar,axial_rotation,point_on_plane,fixed_point",
                        help="comma-separated simulated constraint types, or 'all'")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--models", choices=("default", "paper"), default="default",
                        help="the default candidates (every registered type) or the "
                             "paper's six (issue 12's target is for six models)")
    args = parser.parse_args()
    types = list(CONSTRAINT_TYPES) if args.types == "all" else args.types.split(",")
    options = (InferenceOptions() if args.models == "default"
               else InferenceOptions(models=PAPER_CONSTRAINT_TYPES))
    sim_options = SimulationOptions(rate_hz=RATE_HZ, duration_s=args.samples / RATE_HZ)
    print(f"{args.samples} samples at {RATE_HZ:.0f} Hz, best of {args.repeat}; options: "
          f"fit_samples={options.fit_samples}, restarts={options.restarts}, "
          f"optimizer={options.optimizer}, {len(options.models)} models; "
          f"target {TARGET_S} s per segment")
    totals = []
    for ctype in types:
        sim = simulate_segment(ctype, np.random.default_rng(args.seed), sim_options)
        total, per_model, winner = best_of(args.repeat, sim.samples, options)
        totals.append(total)
        print(f"\n== simulated {ctype}: inferred {winner}; infer_segment {total * 1e3:.1f} ms "
              f"= {total / TARGET_S:.2f} x target")
        print(f"   {'model':20s} {'fit ms':>8s} {'score ms':>9s} {'nfev':>5s} {'starts':>6s}")
        fit_sum = score_sum = 0.0
        for name, t in per_model.items():
            fit_sum += t.fit_s
            score_sum += t.score_s
            print(f"   {name:20s} {t.fit_s * 1e3:8.1f} {t.score_s * 1e3:9.1f} {t.nfev:5d} "
                  f"{t.starts:6d}")
        print(f"   {'sum':20s} {fit_sum * 1e3:8.1f} {score_sum * 1e3:9.1f}")
        rest = total - fit_sum - score_sum
        print(f"   rest (refits, winner's geometry and SE, selection): {rest * 1e3:.1f} ms")
    worst = max(totals)
    print(f"\nworst infer_segment {worst * 1e3:.1f} ms, mean {np.mean(totals) * 1e3:.1f} ms; "
          f"ratio to the {TARGET_S} s target: {worst / TARGET_S:.2f} (worst), "
          f"{np.mean(totals) / TARGET_S:.2f} (mean)")


if __name__ == "__main__":
    main()
