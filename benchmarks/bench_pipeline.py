"""End-to-end benchmark of ``cgi infer`` and ``cgi batch`` (issue 4 targets).

* ``cgi infer`` on a 10-minute tongs recording (object + 2 tongs arms at 120 Hz, two F/T
  streams at 1 kHz, about 1.4 M messages, 20 interactions): wall time (target < 5 s)
  and peak memory (target < 1 GiB), with a per-stage breakdown from the library.
* ``cgi batch`` on 2 cores against ``--jobs 1`` (target >= 1.7x), over a folder of
  eight one-minute tongs recordings.
* Segmentation of a simulated 10-minute, 90-interaction tongs session as real ones are
  (released tongs with free arms, untared drifting sensors; ``simulate_session``): the
  recognizer's time (target <= 0.5 s) and interactions found / invented (target >= 98 %
  found, none invented).
* Start-up of the console script, best of 5 fresh processes: ``cgi --version`` and
  ``cgi --help`` (target < 0.3 s; the test suite allows 0.5 s), and ``cgi infer`` up to
  the reading of the recording (the library imported; target < 0.5 s), measured on a
  recording that does not exist.

Run: ``python benchmarks/bench_pipeline.py [--keep DIR] [--startup-only]``. Prints figures
and ratios; asserts nothing (these machines are noisy: compare the ratios of one run).
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cgi_infer.core.sim import CONSTRAINT_TYPES
from cgi_infer.core.sim.demonstration import simulate_demonstration, simulate_session
from cgi_infer.io.demonstrations import write_demonstration


def make_long_recording(folder: Path) -> Path:
    rng = np.random.default_rng(7)
    types = [CONSTRAINT_TYPES[i % 6] for i in range(20)]
    demo = simulate_demonstration(types, rng, idle_s=(8.0, 12.0), free_space_s=(6.0, 9.0))
    return write_demonstration(demo, folder, "long_tongs", "mcap")


def session_segmentation() -> None:
    """Recognizer time and found/invented interactions on a 10-minute session."""
    from cgi_infer.core.segment import segment
    from cgi_infer.io.config import config_from_mapping
    from cgi_infer.io.demonstrations import demonstration_streams
    from cgi_infer.io.loading import samples_from_streams
    from cgi_infer.io.streams import RecordingStreams

    demo = simulate_session(np.random.default_rng(3))
    poses, wrenches = demonstration_streams(demo)
    cfg = config_from_mapping(demo.config_dict(), "session")
    streams = RecordingStreams("session", "mcap", {}, {p.topic: p for p in poses},
                               {w.topic: w for w in wrenches})
    samples, _ = samples_from_streams(streams, cfg)
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        found = segment(samples, cfg.segmentation)
        best = min(best, time.perf_counter() - t)
    hits = 0
    for tr in demo.segments:
        ious = [(min(tr.end_ns, f.end_ns) - max(tr.start_ns, f.start_ns))
                / (max(tr.end_ns, f.end_ns) - min(tr.start_ns, f.start_ns)) for f in found]
        hits += int(max(ious, default=0.0) >= 0.9)
    n = len(demo.segments)
    print(f"segmentation, 10-minute session ({len(samples):,} samples, {n} interactions): "
          f"{best:.3f} s (target 0.5 s, ratio {best / 0.5:.2f}); found {hits}/{n} "
          f"({100.0 * hits / n:.1f} %, target 98 %), invented {max(len(found) - hits, 0)}")


def start_up() -> None:
    """Wall time of ``cgi`` answering before any work, best of 5 runs each."""
    entry = "import sys; from cgi_infer.cli.main import main; sys.exit(main(sys.argv[1:]))"
    missing = str(Path(tempfile.gettempdir()) / "cgi-bench-no-such-recording.mcap")
    print("start-up (best of 5 fresh processes):")
    for label, args, target, ok in (
        ("cgi --version", ["--version"], 0.3, 0),
        ("cgi --help", ["--help"], 0.3, 0),
        ("cgi infer, up to reading", ["infer", missing, "-q"], 0.5, 1),
    ):
        best = float("inf")
        for _ in range(5):
            start = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", entry, *args], check=False,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            best = min(best, time.perf_counter() - start)
            if proc.returncode != ok:
                raise SystemExit(f"{label}: exit {proc.returncode}: {proc.stderr}")
        print(f"  {label:<26} {best:6.3f} s (target {target} s, ratio {best / target:.2f})")


def run_cli(args: list[str]) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MiB) of one ``cgi`` run in a fresh process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "cgi_infer", *args], check=False,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"cgi {' '.join(args)} failed ({proc.returncode}): {proc.stderr}")
    wall = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return wall, max(peak, before) / 1024.0


def stages(path: Path) -> None:
    from cgi_infer.api import run_inference
    from cgi_infer.core.segment import segment
    from cgi_infer.io.config import resolve_config
    from cgi_infer.io.loading import load_recording, requested_sources
    from cgi_infer.io.readers import open_recording

    cfg = resolve_config(path)
    t0 = time.perf_counter()
    reader = open_recording(path)
    poses, wrenches = requested_sources(cfg)
    streams = reader.read(poses, wrenches)
    t1 = time.perf_counter()
    loaded = load_recording(path, cfg)
    t2 = time.perf_counter()
    segs = segment(loaded.samples, cfg.segmentation)
    t3 = time.perf_counter()
    run = run_inference(loaded)
    t4 = time.perf_counter()
    n_msgs = sum(len(s) for s in streams.poses.values()) + sum(
        len(s) for s in streams.wrenches.values())
    rate = n_msgs / (t1 - t0) / 1e6
    print(f"  read {n_msgs:,} messages      {t1 - t0:6.2f} s  ({rate:.2f} M msg/s)")
    print(f"  read + synchronise         {t2 - t1:6.2f} s  ({len(loaded.samples):,} samples)")
    print(f"  segment                    {t3 - t2:6.2f} s  ({len(segs)} segments)")
    print(f"  segment + infer            {t4 - t3:6.2f} s  "
          f"({len(run.results)} segments, {(t4 - t3) / max(len(run.results), 1):.3f} s each)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="Folder to keep the generated recordings in.")
    parser.add_argument("--startup-only", action="store_true",
                        help="Only the start-up figures (a few seconds).")
    args = parser.parse_args()
    start_up()
    if args.startup_only:
        return
    folder = args.keep or Path(tempfile.mkdtemp(prefix="cgi-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "long_tongs.mcap"
    if not path.exists():
        t = time.perf_counter()
        path = make_long_recording(folder)
        print(f"generated {path} ({path.stat().st_size / 2**20:.1f} MiB) in "
              f"{time.perf_counter() - t:.1f} s")

    session_segmentation()
    print("cgi infer, 10-minute tongs recording (20 interactions):")
    wall, peak = run_cli(["infer", str(path), "--out", str(folder / "long_tongs.json"), "-q"])
    print(f"  wall {wall:.2f} s (target 5 s, ratio {wall / 5.0:.2f}); "
          f"peak RSS {peak:.0f} MiB (target 1024 MiB, ratio {peak / 1024:.2f})")
    stages(path)

    # A folder of 8 one-minute tongs recordings with six interactions each.
    batch_dir = folder / "batch"
    batch_dir.mkdir(exist_ok=True)
    for seed in range(8):
        if not (batch_dir / f"b{seed}.mcap").exists():
            demo = simulate_demonstration(list(CONSTRAINT_TYPES), np.random.default_rng(100 + seed))
            write_demonstration(demo, batch_dir, f"b{seed}", "mcap")
    one, _ = run_cli(["batch", str(batch_dir), "--out", str(folder / "r1"), "--jobs", "1", "-q"])
    two, _ = run_cli(["batch", str(batch_dir), "--out", str(folder / "r2"), "--jobs", "2", "-q"])
    print(f"cgi batch, 8 recordings: --jobs 1 {one:.2f} s, --jobs 2 {two:.2f} s, "
          f"speed-up {one / two:.2f}x (target 1.7x)")
    # The end-to-end ratio includes the one-off start-up (the library's imports, see the
    # start-up figures) that no number of workers shortens; the work itself scales as the
    # summed per-recording times show.
    import json

    def work_s(d: Path) -> float:
        rows = json.loads((d / "summary.json").read_text())["recordings"]
        return float(sum(r["seconds"] for r in rows))

    w1, w2 = work_s(folder / "r1"), work_s(folder / "r2")
    startup, _ = run_cli(["--version"])
    print(f"  per-recording work: {w1:.2f} s serial, {w2:.2f} s on 2 workers "
          f"(parallel efficiency {w1 / w2:.2f}); start-up {startup:.2f} s per run")


if __name__ == "__main__":
    main()
