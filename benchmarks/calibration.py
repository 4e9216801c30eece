"""Calibration of the stated confidence (issue 10): seeded simulated segments of every
type under three noise levels and two durations, with forces (votes) and kinematics
only (description lengths). The vote curve of ``cgi_infer.core.confidence.PLATT`` is
refitted on the even seeds (compare with the shipped constants); the calibration table
(accuracy against stated confidence, in bins) is printed for the odd seeds with the
shipped constants.

    python benchmarks/calibration.py [--trials 10]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
from scipy.optimize import minimize

from cgi_infer.core import confidence as conf
from cgi_infer.core.infer import infer_segment
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.sim import CONSTRAINT_TYPES, NoiseModel, SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import PAPER_THRESHOLDS

NOISE = {
    "default": NoiseModel(),
    "noisy": NoiseModel(position_m=1e-3, orientation_rad=5e-3, force_n=0.2, moment_nm=0.01),
    "very noisy": NoiseModel(position_m=3e-3, orientation_rad=1e-2, force_n=0.5,
                             moment_nm=0.03),
}
DURATIONS_S = (2.0, 6.0)


def collect(trials: int) -> dict[str, list[tuple[int, float, bool]]]:
    """(seed, stated probability, margin, winner's share, right) per margin kind."""
    rows: dict[str, list[tuple[int, float, float, float, bool]]] = {
        "votes": [], "description_length": []}
    options = InferenceOptions()
    for k, constraint in enumerate(CONSTRAINT_TYPES):
        for j, noise in enumerate(NOISE.values()):
            for d, duration in enumerate(DURATIONS_S):
                for trial in range(trials):
                    seed = 1_000_000 + 10_000 * k + 1000 * j + 100 * d + trial
                    sim = simulate_segment(constraint, np.random.default_rng(seed),
                                           SimulationOptions(duration_s=duration, noise=noise))
                    bare = replace(sim.samples, force=None, moment=None)
                    for kind, samples in (("votes", sim.samples),
                                          ("description_length", bare)):
                        result = infer_segment(samples, PAPER_THRESHOLDS, options)
                        c = result.extra.get("confidence")
                        if c is None:  # unknown / no winner: not an answer
                            continue
                        margin = np.inf if c["margin"] is None else float(c["margin"])
                        share = result.votes[result.constraint] / result.n_samples
                        rows[kind].append((trial, float(c["probability"]), margin, share,
                                           result.constraint == constraint))
    return rows


def fit_votes(margin: np.ndarray, share: np.ndarray, right: np.ndarray
              ) -> tuple[float, float, float]:
    """Logistic fit of right ~ a + b margin + c share (an unopposed winner's margin is
    its share, as :func:`~cgi_infer.core.confidence.segment_confidence` has it)."""
    m = np.where(np.isfinite(margin), margin, share)
    x = np.column_stack([np.ones_like(m), m, share])
    y = right.astype(float)

    def nll(w: np.ndarray) -> float:
        z = x @ w
        return float(np.sum(np.logaddexp(0.0, z) - y * z))

    sol = minimize(nll, np.zeros(3), method="BFGS")
    return float(sol.x[0]), float(sol.x[1]), float(sol.x[2])


def table(p: np.ndarray, right: np.ndarray) -> None:
    print(f"  {'stated':>10} {'count':>6} {'mean stated':>12} {'accuracy':>9}")
    for row in conf.calibration_table(p, right):
        stated = "-" if row["stated"] is None else f"{row['stated']:.3f}"
        acc = "-" if row["accuracy"] is None else f"{row['accuracy']:.3f}"
        print(f"  {row['bin']:>10} {row['count']:6d} {stated:>12} {acc:>9}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    args = parser.parse_args()
    start = time.perf_counter()
    rows = collect(args.trials)
    for kind, data in rows.items():
        seeds = np.array([r[0] for r in data])
        stated = np.array([r[1] for r in data])
        margin = np.array([r[2] for r in data])
        share = np.array([r[3] for r in data])
        right = np.array([r[4] for r in data])
        test = seeds % 2 == 1
        print(f"{kind}: {len(data)} answers, {100 * right.mean():.1f} % right")
        if kind == "votes":
            w = fit_votes(margin[~test], share[~test], right[~test])
            print(f" refitted on the even seeds (a, b, c) = ({w[0]:.3f}, {w[1]:.3f}, "
                  f"{w[2]:.3f}); shipped {conf.PLATT[kind]}")
        print(" held-out (odd) seeds, shipped constants:")
        table(stated[test], right[test])
    print(f"{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
