"""Synchronisation benchmark (issue 12, target 2: <= 0.4 s on the 10-minute session).

The session of ``bench_pipeline.session_segmentation`` (``simulate_session`` with seed 3:
a 10-minute tongs recording, 3 mocap bodies at 120 Hz, two 1 kHz sensors, 1.59 M
messages) and the 20-interaction long recording of ``bench_pipeline.make_long_recording``
(seed 7), both in memory. Per stage of ``samples_from_streams`` (best of 3), each over
the whole recording at once: cleaning every stream, velocities, the sensors' usable
samples (poses at the wrench stamps) and grouping, the transfer to the object (with the
pose brackets), the low-pass and resampling, the sensor frames on the mocap stamps; then
the whole ``samples_from_streams`` (best of 3, wall and CPU seconds) against the target,
and its peak of traced memory (``tracemalloc``, one more run). The session's sensors
(600 k samples each) are synchronised there in 3 time blocks
(``io.frames.SYNC_BLOCK_SAMPLES``), the long recording's in one.

``--baseline REV``: the same totals for the code of git revision REV, in a temporary
worktree (a subprocess with that revision's ``src`` on ``PYTHONPATH``), measured just
before the current code, so both see about the same machine load.

Run: ``python benchmarks/bench_sync.py [--baseline REV] [--no-long] [--threads N]``.
Prints figures and ratios; asserts nothing (these machines are noisy: compare the ratios
of one run).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

TARGET_S = 0.4
REPEATS = 3


def recordings(long: bool) -> dict[str, tuple[Any, Any]]:
    """``{name: (streams, config)}``: the session and (``long``) the long recording."""
    from cgi_infer.core.sim import CONSTRAINT_TYPES
    from cgi_infer.core.sim.demonstration import simulate_demonstration, simulate_session
    from cgi_infer.io.config import config_from_mapping
    from cgi_infer.io.demonstrations import demonstration_streams
    from cgi_infer.io.streams import RecordingStreams

    demos = {"session": simulate_session(np.random.default_rng(3))}
    if long:
        rng = np.random.default_rng(7)
        types = [CONSTRAINT_TYPES[i % 6] for i in range(20)]
        demos["long"] = simulate_demonstration(types, rng, idle_s=(8.0, 12.0),
                                               free_space_s=(6.0, 9.0))
    out = {}
    for name, demo in demos.items():
        poses, wrenches = demonstration_streams(demo)
        cfg = config_from_mapping(demo.config_dict(), name)
        out[name] = (RecordingStreams(name, "mcap", {}, {p.topic: p for p in poses},
                                      {w.topic: w for w in wrenches}), cfg)
    return out


def best_of(fn: Callable[[], object], repeats: int = REPEATS) -> tuple[float, float]:
    """Best wall and best CPU seconds of ``repeats`` calls."""
    wall, cpu = np.inf, np.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def totals(streams: Any, cfg: Any, threads: int = 1) -> dict[str, float]:
    """Best wall and CPU seconds of ``samples_from_streams`` and its traced peak (MB);
    with ``threads`` > 1 also the best wall seconds with that many threads.

    Only the public entry point: runs against any revision."""
    from cgi_infer.io.loading import samples_from_streams

    wall, cpu = best_of(lambda: samples_from_streams(streams, cfg))
    tracemalloc.start()
    samples_from_streams(streams, cfg)
    peak = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    out = {"wall_s": wall, "cpu_s": cpu, "peak_mb": peak}
    if threads > 1:
        out["threads_wall_s"] = best_of(lambda: samples_from_streams(streams, cfg, threads))[0]
    return out


def stages(streams: Any, cfg: Any) -> dict[str, float]:
    """Best wall seconds of each stage of ``samples_from_streams``, in its order."""
    from cgi_infer.io.frames import (
        filter_resample,
        group_object_wrench,
        group_sensors,
        sensor_readings,
        sensors_on_mocap,
    )
    from cgi_infer.io.loading import clean_streams, wrench_cutoff_hz
    from cgi_infer.io.sync import bracket, lowpass_sos, savgol_window, track_velocities

    opts = cfg.sync
    out: dict[str, float] = {}
    out["clean streams"] = best_of(lambda: clean_streams(streams, cfg))[0]
    clean = clean_streams(streams, cfg)
    obj, t = clean.object, clean.object.stream.t_ns
    window = savgol_window(t, opts.velocity_window_s, opts.velocity_polyorder)
    out["velocities"] = best_of(
        lambda: track_velocities(obj, window, opts.velocity_polyorder))[0]
    out["poses at the wrench stamps"] = best_of(
        lambda: group_sensors(clean.wrenches, clean.bodies, obj))[0]
    groups = group_sensors(clean.wrenches, clean.bodies, obj)

    def transfer() -> list[np.ndarray]:
        return [group_object_wrench(g, cfg.sensors, clean.wrenches, clean.bodies, obj)
                for g in groups]

    out["sensors to the object"] = best_of(transfer)[0]
    rows = transfer()
    cutoff = wrench_cutoff_hz(opts, clean.object_cleaning.rate_hz)

    def filtered() -> list[np.ndarray]:
        done = []
        for g, r in zip(groups, rows, strict=True):
            to_mocap = bracket(g.stamps.stream.t_ns, t, g.step_ok, g.usable)
            sos = lowpass_sos(g.stamps.rate_hz, cutoff)
            done.append(filter_resample(r, sos, g.step_ok, to_mocap))
            for i in g.members:
                done.append(filter_resample(clean.wrenches[i].reading_rows(g.usable), sos,
                                            g.step_ok, to_mocap))
        return done

    out["low-pass and resample"] = best_of(filtered)[0]
    on_mocap = sensors_on_mocap(cfg.sensors, clean.wrenches, clean.bodies, obj, t, cutoff)
    separate = [s.body_pose not in (None, cfg.object_pose) for s in cfg.sensors]
    out["sensor frames on the mocap stamps"] = best_of(
        lambda: sensor_readings(cfg.sensors, clean.bodies, obj, separate, on_mocap))[0]
    return out


def run_baseline(rev: str, long: bool, threads: int) -> dict[str, dict[str, float]]:
    """Totals of revision ``rev`` (a subprocess in a temporary worktree)."""
    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", str(tree), rev],
                       check=True, capture_output=True)
        try:
            env = {**os.environ, "PYTHONPATH": str(tree / "src")}
            args = [sys.executable, __file__, "--totals-only", "--threads", str(threads)]
            args += [] if long else ["--no-long"]
            done = subprocess.run(args, env=env, check=True, capture_output=True, text=True)
        finally:
            subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(tree)],
                           check=True, capture_output=True)
    result: dict[str, dict[str, float]] = json.loads(done.stdout.splitlines()[-1])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", metavar="REV", help="compare with git revision REV")
    parser.add_argument("--no-long", action="store_true", help="the session only")
    parser.add_argument("--threads", type=int, default=1,
                        help="also time samples_from_streams with this many threads")
    parser.add_argument("--totals-only", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    recs = recordings(not args.no_long)
    if args.totals_only:  # the baseline's subprocess: one JSON line
        print(json.dumps({name: totals(*rec, args.threads) for name, rec in recs.items()}))
        return
    before = (run_baseline(args.baseline, not args.no_long, args.threads) if args.baseline
              else None)
    for name, (streams, cfg) in recs.items():
        n_msgs = sum(len(p) for p in streams.poses.values()) + sum(
            len(w) for w in streams.wrenches.values())
        print(f"{name}: {n_msgs:,} messages")
        for stage, seconds in stages(streams, cfg).items():
            print(f"  {stage:36s} {seconds:7.3f} s")
        now = totals(streams, cfg, args.threads)
        print(f"  {'samples_from_streams':36s} {now['wall_s']:7.3f} s (CPU {now['cpu_s']:.3f} s;"
              f" target {TARGET_S} s, ratio {now['wall_s'] / TARGET_S:.2f});"
              f" traced peak {now['peak_mb']:.0f} MB")
        if args.threads > 1:
            label = f"with {args.threads} threads"
            print(f"  {label:36s} {now['threads_wall_s']:7.3f} s")
        if before is not None:
            old = before[name]
            print(f"  baseline {args.baseline}: {old['wall_s']:.3f} s (CPU {old['cpu_s']:.3f} s;"
                  f" ratio {old['wall_s'] / TARGET_S:.2f}); traced peak {old['peak_mb']:.0f} MB;"
                  f" speed-up {old['wall_s'] / now['wall_s']:.1f}x wall,"
                  f" {old['cpu_s'] / now['cpu_s']:.1f}x CPU")
            if args.threads > 1:
                print(f"  baseline with {args.threads} threads: {old['threads_wall_s']:.3f} s")


if __name__ == "__main__":
    main()
