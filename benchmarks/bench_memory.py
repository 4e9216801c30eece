"""Peak memory at session scale (issue 12, target 4).

Recordings (generated once, kept in ``--keep DIR``, default a temporary folder):

* the 10-minute tongs session: object + two tongs arms at 120 Hz, two F/T sensors at
  1 kHz (``simulate_session``), as an MCAP, and (unless ``--no-bags``) as a ROS 1 bag and
  a ROS 2 bag (sqlite3);
* a 60-minute session: six simulated 10-minute sessions one after the other in time,
  written session by session into one MCAP (the writer never holds the hour).

For each recording, in its own fresh child process each (so the peak is that run's alone:
``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss`` of a wrapper child that runs it):

* ``cgi infer`` of the recording (unless ``--read-only``): wall time and peak RSS against
  the targets, 500 MB for the 10-minute session and 1 GB for the hour;
* reading only, ``open_recording(path).read(...)`` of the config's topics: wall time and
  peak RSS (the reader's share; a bare ``import cgi_infer`` child for the baseline).

``--serial`` adds ``cgi infer -j 1`` (no worker processes), to tell the workers' share.

The hour's sensors are synchronised in 14 time blocks (``io.frames.SYNC_BLOCK_SAMPLES``,
the 10-minute session's in 3), so its peak is no longer the synchronisation of the whole
hour at once; ``cgi infer`` also returns freed heap pages to the system between its
stages (``io.memory.return_freed_memory``).

Run: ``python benchmarks/bench_memory.py [--keep DIR] [--read-only] [--no-bags]
[--no-hour] [--serial]``. Prints figures and ratios; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import yaml

from cgi_infer.core.sim.demonstration import simulate_session
from cgi_infer.io.demonstrations import demonstration_streams, write_demonstration
from cgi_infer.io.streams import PoseStream, WrenchStream
from cgi_infer.io.writers import cdr_payloads

MB = 1e6
TARGET_10_MIN = 500 * MB
TARGET_HOUR = 1000 * MB
SEEDS = (3, 4, 5, 6, 7, 8)

#: Runs ``sys.argv[1:]`` as a child and prints its peak RSS (bytes) and wall time (s).
_WRAPPER = textwrap.dedent("""
    import resource, subprocess, sys, time
    start = time.perf_counter()
    r = subprocess.run(sys.argv[1:], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True)
    took = time.perf_counter() - start
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
    print(f"{r.returncode} {took} {rss}")
    sys.stdout.write(r.stdout)
    sys.stderr.write(r.stderr)
""")

#: Reads the config's topics of ``sys.argv[1]``; prints the messages read and the time
#: (with a second argument, stops before reading: the baseline).
_READ = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from cgi_infer.io.config import resolve_config
    from cgi_infer.io.loading import requested_sources
    from cgi_infer.io.readers import open_recording
    path = Path(sys.argv[1])
    poses, wrenches = requested_sources(resolve_config(path))
    reader = open_recording(path)
    if len(sys.argv) > 2:  # the baseline: everything but the read
        raise SystemExit(0)
    start = time.perf_counter()
    s = reader.read(poses, wrenches)
    took = time.perf_counter() - start
    n = sum(len(x) for x in s.poses.values()) + sum(len(x) for x in s.wrenches.values())
    print(n, took)
""")


def measure(argv: list[str]) -> tuple[int, float, float, str]:
    """(exit code, wall s, peak RSS bytes, stdout) of ``argv`` run in a fresh child."""
    r = subprocess.run([sys.executable, "-c", _WRAPPER, *argv], capture_output=True,
                       text=True, check=True)
    first, _, rest = r.stdout.partition("\n")
    code, took, rss = first.split()
    if int(code) not in (0, 1):
        raise SystemExit(f"{' '.join(argv)} failed ({code}): {r.stderr}")
    return int(code), float(took), float(rss), rest


def size_of(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


# --------------------------------------------------------------------------- recordings

def make_session(folder: Path, fmt: str, stem: str) -> Path:
    demo = simulate_session(np.random.default_rng(SEEDS[0]))
    return write_demonstration(demo, folder, stem, fmt)


def _merge_order(streams: list[PoseStream | WrenchStream]) -> tuple[np.ndarray, np.ndarray]:
    """(stream index, row) of every message of ``streams`` in stamp order."""
    which = np.concatenate([np.full(len(s), i, np.int64) for i, s in enumerate(streams)])
    rows = np.concatenate([np.arange(len(s), dtype=np.int64) for s in streams])
    order = np.argsort(np.concatenate([s.t_ns for s in streams]), kind="stable")
    return which[order], rows[order]


def _shifted(s: PoseStream | WrenchStream, dt: int) -> PoseStream | WrenchStream:
    if isinstance(s, PoseStream):
        return PoseStream(s.topic, s.t_ns + dt, s.position, s.quat_xyzw, frame_id=s.frame_id)
    return WrenchStream(s.topic, s.t_ns + dt, s.force, s.torque, frame_id=s.frame_id)


def make_hour(path: Path) -> Path:
    """Six 10-minute sessions, each shifted to start after the previous one, written one
    session at a time with the ``mcap`` writer (zstd, 1 MiB chunks)."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    tmp = path.with_name(path.name + ".part")
    config = None
    with tmp.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="cgi bench_memory")
        cids: dict[str, int] = {}
        sids: dict[str, int] = {}
        shift = 0
        for seed in SEEDS:
            demo = simulate_session(np.random.default_rng(seed))
            config = config or demo.config_dict()
            poses, wrenches = demonstration_streams(demo)
            streams: list[PoseStream | WrenchStream] = [_shifted(s, shift) for s in poses]
            streams += [_shifted(s, shift) for s in wrenches]
            del demo, poses, wrenches
            for s in streams:
                name = ("geometry_msgs/msg/PoseStamped" if isinstance(s, PoseStream)
                        else "geometry_msgs/msg/WrenchStamped")
                if name not in sids:
                    text = store.generate_msgdef(name, ros_version=2)[0]
                    sids[name] = w.register_schema(name, "ros2msg", text.encode())
                if s.topic not in cids:
                    cids[s.topic] = w.register_channel(s.topic, "cdr", sids[name])
            packed = [cdr_payloads(s) for s in streams]
            which, rows = _merge_order(streams)
            ids = [cids[s.topic] for s in streams]
            stamps = [s.t_ns.tolist() for s in streams]
            for k, i in zip(which.tolist(), rows.tolist(), strict=True):
                data, size = packed[k]
                t = stamps[k][i]
                w.add_message(ids[k], log_time=t, data=data[i * size : (i + 1) * size],
                              publish_time=t, sequence=i)
            last = max(int(s.t_ns[-1]) for s in streams)
            first = min(int(s.t_ns[0]) for s in streams) - shift
            shift = last - first + 10_000_000  # the next session 10 ms after this one
            del streams, packed, stamps
        w.finish()  # type: ignore[no-untyped-call]
    tmp.replace(path)
    path.with_suffix(".yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    return path


# --------------------------------------------------------------------------- report

def report(label: str, path: Path, target: float, out: Path, read_only: bool,
           serial: bool) -> None:
    _, _, base_rss, _ = measure([sys.executable, "-c", _READ, str(path), "baseline"])
    _, _, rss, stdout = measure([sys.executable, "-c", _READ, str(path)])
    n_s, took_s = stdout.split()
    n = int(n_s)
    print(f"{label}: {path.name}, {size_of(path) / MB:.1f} MB, {n:,} messages")
    print(f"  read only   {float(took_s):7.2f} s  peak RSS {rss / MB:7.0f} MB "
          f"({(rss - base_rss) / MB:.0f} MB over the {base_rss / MB:.0f} MB before the "
          f"read; ratio to target {rss / target:.2f})")
    if read_only:
        return
    _, wall, rss, _ = measure([sys.executable, "-m", "cgi_infer", "infer", str(path),
                               "--out", str(out), "-q"])
    print(f"  cgi infer   {wall:7.2f} s  peak RSS {rss / MB:7.0f} MB "
          f"(target {target / MB:.0f} MB, ratio {rss / target:.2f})")
    if serial:
        _, wall1, rss1, _ = measure([sys.executable, "-m", "cgi_infer", "infer", str(path),
                                     "--out", str(out), "-q", "-j", "1"])
        print(f"  cgi infer -j 1 {wall1:4.2f} s  peak RSS {rss1 / MB:7.0f} MB "
              f"(ratio {rss1 / target:.2f})")
    segments = len(json.loads(out.read_text())["segments"])
    print(f"  ({segments} segments in the report)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", type=Path, help="Folder to keep the generated recordings in.")
    ap.add_argument("--read-only", action="store_true", help="Only the reading figures.")
    ap.add_argument("--no-bags", action="store_true", help="Skip the ROS 1 / ROS 2 bags.")
    ap.add_argument("--no-hour", action="store_true", help="Skip the 60-minute session.")
    ap.add_argument("--serial", action="store_true",
                    help="Also cgi infer -j 1 (no worker processes).")
    args = ap.parse_args()
    folder = args.keep or Path(tempfile.mkdtemp(prefix="cgi-bench-memory-"))
    folder.mkdir(parents=True, exist_ok=True)
    todo: list[tuple[str, Path, float]] = []
    cases = [("10-minute session, MCAP", "mcap", "session10", ".mcap")]
    if not args.no_bags:
        cases += [("10-minute session, ROS 1 bag", "ros1bag", "session10_ros1", ".bag"),
                  ("10-minute session, ROS 2 bag", "ros2bag", "session10_ros2", "")]
    for label, fmt, stem, suffix in cases:
        path = folder / f"{stem}{suffix}"
        if not path.exists():
            start = time.perf_counter()
            make_session(folder, fmt, stem)
            print(f"generated {path} in {time.perf_counter() - start:.0f} s")
        todo.append((label, path, TARGET_10_MIN))
    if not args.no_hour:
        hour = folder / "session60.mcap"
        if not hour.exists():
            start = time.perf_counter()
            make_hour(hour)
            print(f"generated {hour} in {time.perf_counter() - start:.0f} s")
        todo.append(("60-minute session, MCAP", hour, TARGET_HOUR))
    for label, path, target in todo:
        report(label, path, target, folder / f"{path.name}.report.json", args.read_only,
               args.serial)


if __name__ == "__main__":
    main()
