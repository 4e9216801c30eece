"""Constraints chained without letting go (issue 13 part 1): seeded simulated chains.

``--seeds`` tongs chains of two and of three constraints (``simulate_demonstration(...,
chain=True)``: no release between the pieces, the pose continuous across each switch,
the types a random draw of ``--types`` without repeats), each inferred with the
defaults. Prints per chain length how many chains came out entirely right (as many
pieces as simulated, each of its type, every boundary within 0.2 s), how many boundaries
were within 0.2 s, how many pieces were typed right, the wrong answers, and the seconds
per chain. Target: >= 95 % of the chains right.

Each chain is run with its config's thresholds (the tongs config: Table 3) and with
:data:`~cgi_infer.core.thresholds.NOISE_JUSTIFIED_THRESHOLDS` (Table 3 with the fixed
point's position and moment thresholds re-derived for the simulator's 0.1 mm mocap noise),
as the single-segment classification matrix is: Table 3's 0.1 mm fixed-point position
threshold is below the median 3-D distance that noise alone gives (about 0.16 mm), so
there a ball joint's votes rest on chance.

    python benchmarks/chains_matrix.py [--seeds 20] [--lengths 2,3] [--types paper|all]
                                       [--thresholds config|justified|both]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from cgi_infer.api import run_inference
from cgi_infer.core.constraint_types import MOVING_CONTACT_TYPES, PAPER_CONSTRAINT_TYPES
from cgi_infer.core.sim.demonstration import SimulatedDemonstration, simulate_demonstration
from cgi_infer.core.thresholds import NOISE_JUSTIFIED_THRESHOLDS
from cgi_infer.io.demonstrations import loaded_demonstration

BOUNDARY_S = 0.2


def chain(seed: int, k: int, types: tuple[str, ...]) -> SimulatedDemonstration:
    """The seeded chain of ``k`` constraints drawn from ``types``."""
    rng = np.random.default_rng(seed)
    kinds = [str(x) for x in rng.permutation(types)[:k]]
    return simulate_demonstration(kinds, rng, chain=True)


def score(demo: SimulatedDemonstration, thresholds: str = "config"
          ) -> tuple[bool, int, int, int, int, list[str]]:
    """(entirely right, boundaries near, boundaries, pieces typed right, pieces, misses),
    with the config's thresholds or (``"justified"``) the noise-justified ones."""
    loaded = loaded_demonstration(demo)
    if thresholds == "justified":
        loaded = replace(loaded, config=replace(loaded.config,
                                                thresholds=dict(NOISE_JUSTIFIED_THRESHOLDS)))
    run = run_inference(loaded)
    truth = demo.segments
    found = list(zip(run.segments, run.results, strict=True))
    typed = sum(r.constraint == w.constraint for (_, r), w in zip(found, truth, strict=False))
    near = sum(abs(s.start_ns - w.start_ns) * 1e-9 <= BOUNDARY_S
               for (s, _), w in zip(found[1:], truth[1:], strict=False))
    misses = [f"{w.constraint}->{r.constraint}" for (_, r), w in zip(found, truth, strict=False)
              if r.constraint != w.constraint]
    if len(found) != len(truth):
        misses.append(f"{len(truth)} pieces -> {len(found)}")
    right = len(found) == len(truth) and typed == len(truth) and near == len(truth) - 1
    return right, near, len(truth) - 1, typed, len(truth), misses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--lengths", default="2,3")
    parser.add_argument("--types", choices=("paper", "all"), default="paper",
                        help="draw from the paper's six types or the eight that move under a "
                             "contact (free and rigid do not chain)")
    parser.add_argument("--thresholds", choices=("config", "justified", "both"),
                        default="both",
                        help="the config's (Table 3), the noise-justified ones, or both")
    args = parser.parse_args()
    types = PAPER_CONSTRAINT_TYPES if args.types == "paper" else MOVING_CONTACT_TYPES
    sets = ("config", "justified") if args.thresholds == "both" else (args.thresholds,)
    for k, which in ((int(x), t) for x in args.lengths.split(",") for t in sets):
        start = time.perf_counter()
        rows = [score(chain(seed, k, types), which) for seed in range(args.seeds)]
        right = sum(r[0] for r in rows)
        near, bounds = sum(r[1] for r in rows), sum(r[2] for r in rows)
        typed, pieces = sum(r[3] for r in rows), sum(r[4] for r in rows)
        misses = sorted({m for r in rows for m in r[5]})
        per = (time.perf_counter() - start) / len(rows)
        print(f"{k} constraints, {which} thresholds: {right}/{len(rows)} chains right "
              f"({100.0 * right / len(rows):.0f} %, target 95 %); boundaries within "
              f"{BOUNDARY_S} s {near}/{bounds}; pieces typed {typed}/{pieces}; "
              f"misses: {', '.join(misses) or '-'}; {per:.1f} s per chain", flush=True)


if __name__ == "__main__":
    main()
