"""Kinematics-only classification on simulated segments with gross outliers (issue 9 matrix).

Every constraint type, ``--trials`` seeded trials per type and rate, 2 mm position noise,
0.005 rad orientation noise, ``--outliers`` of the frames replaced by gross outliers
(position jumps of 0.05-0.5 m or orientation flips of 10-45 degrees), velocities
differentiated from the corrupted poses (Savitzky-Golay on the stamps, so an outlier's
neighbours are corrupted too, as on a real stream), no wrench: the selection by
description length. Prints the accuracy and the median and worst axis error of the right
answers per type and rate (target: the true type >= 95 %, axes within 2 degrees), and
the worst excess of that error over the same model's plain least-squares fit to the same
segment without the outliers ("clean excess"): what the noise and the motion allow is
the clean fit's error; the excess is what the outliers cost; and how many right answers
have an axis more than 2 degrees off and how many of those the report flags as not
observable (``not_observable``: standard error above 2 degrees).

    python benchmarks/kinematics_matrix.py [--trials 20] [--rates 10,30,120] [--outliers 0.03]

The loader's own pose-outlier detection is not applied here: this measures the fit.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cgi_infer.core.infer import infer_segment
from cgi_infer.core.models import MODELS
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.rotations import (
    continuous_quats_xyzw,
    multiply_quats_xyzw,
    quats_xyzw_from_rotvecs,
)
from cgi_infer.core.samples import Samples
from cgi_infer.core.sim import CONSTRAINT_TYPES, NoiseModel, SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import PAPER_THRESHOLDS
from cgi_infer.io.streams import PoseStream
from cgi_infer.io.sync import SyncOptions, pose_velocities

AXES = {"prismatic": "axis_direction_world", "axial_rotation": "axis_direction_world",
        "concentric_cylinder": "axis_direction_world", "planar": "plane_normal_world",
        "point_on_plane": "plane_normal_world", "point_on_line": "line_direction_world",
        "screw": "axis_direction_world"}
NOISE = NoiseModel(position_m=2e-3, orientation_rad=5e-3, velocity_mps=0.0,
                   angular_velocity_radps=0.0, force_n=0.0, moment_nm=0.0)


def corrupted(constraint: str, rate: float, seed: int, fraction: float
              ) -> tuple[Samples, dict[str, object]]:
    """A kinematics-only segment with ``fraction`` of its frames gross outliers."""
    rng = np.random.default_rng(seed)
    seg = simulate_segment(constraint, rng, SimulationOptions(rate_hz=rate, duration_s=6.0,
                                                              noise=NOISE))
    s = seg.samples
    n = len(s)
    pos, quat = s.position.copy(), s.quat_xyzw.copy()
    idx = rng.choice(np.arange(2, n - 2), round(fraction * n), replace=False)
    flip = rng.random(idx.size) < 0.5
    d = rng.normal(size=(idx.size, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pos[idx[~flip]] += rng.uniform(0.05, 0.5, size=(~flip).sum())[:, None] * d[~flip]
    turn = np.deg2rad(rng.uniform(10.0, 45.0, size=flip.sum()))[:, None] * d[flip]
    quat[idx[flip]] = multiply_quats_xyzw(quats_xyzw_from_rotvecs(turn), quat[idx[flip]])
    stream = PoseStream("/object", s.t_ns, pos, continuous_quats_xyzw(quat))
    v, w, ok = pose_velocities(stream, SyncOptions(max_gap_s=1.0))
    return Samples(s.t_ns[ok], pos[ok], stream.quat_xyzw[ok], v[ok], w[ok]), seg.params


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--rates", default="10,30,120")
    parser.add_argument("--outliers", type=float, default=0.03)
    args = parser.parse_args()
    options = InferenceOptions()
    clean_options = InferenceOptions(loss="linear")
    print(f"{args.trials} trials per type and rate, {100 * args.outliers:g} % gross outliers,"
          " 2 mm / 0.005 rad noise, kinematics only")
    print(f"{'rate':>6}  {'type':20s} {'right':>7}  {'axis median / max (deg)':>23}  "
          f"{'clean excess':>12}  {'>2 deg / flagged':>16}  wrong answers")
    total = right_all = 0
    start = time.perf_counter()
    for rate in [float(r) for r in args.rates.split(",")]:
        for k, constraint in enumerate(CONSTRAINT_TYPES):
            right, errors, excess, wrong, over, flagged = 0, [], [], [], 0, 0
            for trial in range(args.trials):
                seed = 100_000 * k + 1000 * trial + int(rate)
                samples, params = corrupted(constraint, rate, seed, args.outliers)
                result = infer_segment(samples, PAPER_THRESHOLDS, options)
                if result.constraint != constraint:
                    wrong.append(result.constraint)
                    continue
                right += 1
                key = AXES.get(constraint)
                if key is not None and result.winner is not None:
                    a = np.asarray(params[key], dtype=float)
                    b = np.asarray(result.winner.parameters[key], dtype=float)
                    cos = abs(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
                    errors.append(float(np.degrees(np.arccos(min(1.0, cos)))))
                    if errors[-1] > 2.0:
                        over += 1
                        flagged += key in result.extra.get("not_observable", {})
                    clean, _ = corrupted(constraint, rate, seed, 0.0)
                    ref = infer_segment(clean, PAPER_THRESHOLDS, clean_options,
                                        models={constraint: MODELS[constraint]})
                    c = np.asarray(ref.candidates[0].parameters[key], dtype=float)
                    cos = abs(a @ c) / (np.linalg.norm(a) * np.linalg.norm(c))
                    excess.append(errors[-1] - float(np.degrees(np.arccos(min(1.0, cos)))))
            total += args.trials
            right_all += right
            axis = f"{np.median(errors):.2f} / {max(errors):.2f}" if errors else "-"
            more = f"{max(excess):+.2f}" if excess else "-"
            print(f"{rate:6.0f}  {constraint:20s} {right:3d}/{args.trials:<3d}  {axis:>23}  "
                  f"{more:>12}  {f'{over} / {flagged}':>16}  "
                  f"{', '.join(sorted(set(wrong))) or '-'}", flush=True)
    print(f"overall {right_all}/{total} ({100.0 * right_all / total:.1f} %) in "
          f"{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
