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
have an axis more than 2 degrees off, how many of those the report flags as not
observable (``not_observable``: standard error above 1.16 degrees, not determined to 2
degrees with 95 % probability), and how many of those the
noise alone explains: an error within ``NOISE_EXPLAINS`` (2.5) times the axis's standard
error at the true geometry on the outlier-free poses (:func:`noise_limit_deg`, about the
Cramer-Rao bound: an axis error, two-dimensional, exceeds 2.5 times its rms once in 500).
No estimator gets those within 2 degrees reliably; the rest are the method's to fix.

    python benchmarks/kinematics_matrix.py [--trials 20] [--rates 10,30,120] [--outliers 0.03]
                                           [--loader]

The loader's own pose-outlier detection is not applied here (this measures the fit)
unless ``--loader`` is given: then each pose stream is cleaned as `cgi infer` cleans a
recording's before its velocities are differentiated (what a user gets).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cgi_infer.core.fit import batch_from_samples
from cgi_infer.core.infer import infer_segment
from cgi_infer.core.models import MODELS
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.rotations import (
    continuous_quats_xyzw,
    multiply_quats_xyzw,
    quats_xyzw_from_rotvecs,
)
from cgi_infer.core.samples import Samples
from cgi_infer.core.sim import (
    CONSTRAINT_TYPES,
    NoiseModel,
    SimulatedSegment,
    SimulationOptions,
    simulate_segment,
)
from cgi_infer.core.thresholds import PAPER_THRESHOLDS
from cgi_infer.core.uncertainty import parameter_errors
from cgi_infer.errors import CgiError
from cgi_infer.io.streams import PoseStream
from cgi_infer.io.sync import SyncOptions, clean_pose_stream, pose_velocities

AXES = {"prismatic": "axis_direction_world", "axial_rotation": "axis_direction_world",
        "concentric_cylinder": "axis_direction_world", "planar": "plane_normal_world",
        "point_on_plane": "plane_normal_world", "point_on_line": "line_direction_world",
        "screw": "axis_direction_world"}
#: An axis error within this many times the noise's own limit is the noise's doing.
NOISE_EXPLAINS = 2.5
NOISE = NoiseModel(position_m=2e-3, orientation_rad=5e-3, velocity_mps=0.0,
                   angular_velocity_radps=0.0, force_n=0.0, moment_nm=0.0)


def noise_limit_deg(constraint: str, key: str, seg: SimulatedSegment, clean: Samples,
                    angle_weight_m: float) -> float | None:
    """The axis's standard error at the true geometry on the outlier-free segment: the
    Gauss-Newton error of its pose equations with the noise of the data itself
    (:func:`~cgi_infer.core.uncertainty.parameter_errors` at the truth, where the residuals
    are the noise), about the Cramer-Rao bound of any estimator on these poses (for the
    pen tip's single position equation it is the bound: 2.05 deg against 2.28 deg rms over
    200 noise draws of one 10 Hz trial). None where it cannot be computed."""
    model = MODELS[constraint]
    truth = seg.truth
    reference = (truth.position[0], truth.quat_xyzw[0])
    try:
        alpha = model.alpha_from_report(seg.params, reference)
    except (CgiError, KeyError, ValueError):
        return None
    errors, _ = parameter_errors(model, batch_from_samples(clean), alpha, angle_weight_m)
    value = errors.get(f"{key}_deg")
    return None if value is None else float(value)


def corrupted(constraint: str, rate: float, seed: int, fraction: float, loader: bool = False
              ) -> tuple[Samples, SimulatedSegment]:
    """A kinematics-only segment with ``fraction`` of its frames gross outliers, and the
    simulated segment it comes from (truth and parameters). ``loader``: the pose stream is
    cleaned as the loader cleans a recording's (its pose-outlier detection drops the frames
    it finds) before the velocities are differentiated."""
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
    sync = SyncOptions(max_gap_s=1.0)
    if loader:
        stream, _ = clean_pose_stream(stream, sync.stamps, "<simulated>", sync)
    v, w, ok = pose_velocities(stream, sync)
    return Samples(stream.t_ns[ok], stream.position[ok], stream.quat_xyzw[ok], v[ok],
                   w[ok]), seg


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--rates", default="10,30,120")
    parser.add_argument("--outliers", type=float, default=0.03)
    parser.add_argument("--loader", action="store_true",
                        help="clean each pose stream as the loader does (its pose-outlier "
                             "detection) before differentiating: what `cgi infer` sees")
    args = parser.parse_args()
    options = InferenceOptions()
    clean_options = InferenceOptions(loss="linear")
    angle_weight = options.angle_weight_m or options.moment_length_m or 0.1  # kinematics
    print(f"{args.trials} trials per type and rate, {100 * args.outliers:g} % gross outliers,"
          " 2 mm / 0.005 rad noise, kinematics only"
          + (", poses cleaned as the loader does" if args.loader else ""))
    print(f"{'rate':>6}  {'type':20s} {'right':>7}  {'axis median / max (deg)':>23}  "
          f"{'clean excess':>12}  {'>2 deg / flagged / noise':>25}  wrong answers")
    total = right_all = 0
    start = time.perf_counter()
    for rate in [float(r) for r in args.rates.split(",")]:
        for k, constraint in enumerate(CONSTRAINT_TYPES):
            right, errors, excess, wrong, over, flagged, limited = 0, [], [], [], 0, 0, 0
            for trial in range(args.trials):
                seed = 100_000 * k + 1000 * trial + int(rate)
                samples, seg = corrupted(constraint, rate, seed, args.outliers, args.loader)
                params = seg.params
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
                    clean, _ = corrupted(constraint, rate, seed, 0.0)
                    if errors[-1] > 2.0:
                        over += 1
                        flagged += key in result.extra.get("not_observable", {})
                        limit = noise_limit_deg(constraint, key, seg, clean, angle_weight)
                        limited += limit is not None and errors[-1] <= NOISE_EXPLAINS * limit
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
                  f"{more:>12}  {f'{over} / {flagged} / {limited}':>25}  "
                  f"{', '.join(sorted(set(wrong))) or '-'}", flush=True)
    print(f"overall {right_all}/{total} ({100.0 * right_all / total:.1f} %) in "
          f"{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
