"""End-to-end benchmark of ``cgi infer`` and ``cgi batch`` (issue 12, targets 3 and 5).

* End to end: ``cgi infer FILE --jobs 2`` in a fresh process on a simulated 10-minute,
  90-interaction tongs session (``simulate_session``: released tongs with free arms,
  untared drifting sensors, the situations of the segmentation issue), written as MCAP
  (object + 2 tongs arms at 120 Hz, two F/T streams at 1 kHz, about 1.4 M messages):
  wall time (target <= 2.0 s) and its ratio to the reference decode of the same file in
  the same run (every message decoded by ``mcap_ros2``; target <= 0.07), peak memory;
  the interactions the report finds (IoU >= 0.9 with the simulator's truth) of the 90,
  and how many it classifies as simulated; a per-stage breakdown from the library in
  this process (read, synchronise, sensor bias, segment (the recognizer, target 0.5 s),
  infer (per segment), merge and report).
* Change detection (issue 13): the same ``cgi infer --jobs 2`` with
  ``segmentation.change_detection`` off and on, alternating fresh runs (target: on adds
  at most 30 %), and the segments each reports.
* Batch: ``cgi batch`` over eight one-minute tongs recordings, ``--jobs 2`` against
  ``--jobs 1`` (target >= 1.85x), and where the fixed and per-recording overhead goes:
  the interpreter and the batch command's imports, the pipeline's imports (once, in the
  main process before its workers fork), a worker's start, set-up and hand-over per
  recording, the recordings' own work on one and on two workers (two workers slow each
  other down on two cores), and the time the workers wait at the end.
* Start-up of the console script, best of 5 fresh processes: ``cgi --version`` and
  ``cgi --help`` (target < 0.3 s; the test suite allows 0.5 s), and ``cgi infer`` up to
  the reading of the recording (the library imported; target < 0.5 s), measured on a
  recording that does not exist.

* Annotate (issue 13): ``cgi annotate`` of the session with its report, against copying
  the file (target: at most 2 s beyond the copy).
* ``thresholds: auto`` (issue 10): on the session, the noise estimation alone (the
  sensors' quiet periods, each segment's third differences, the velocity filter's gain)
  against ``cgi infer`` (target: at most 10 %), and fresh ``cgi infer --jobs 2`` runs
  with ``thresholds: auto`` and with the config's thresholds, alternating (what deriving
  every model's thresholds costs on top), and the segments each classifies as simulated.

Run: ``python benchmarks/bench_pipeline.py [--keep DIR]
[--only startup,infer,annotate,batch,auto]``.
Generating the session takes about 15 s (kept with ``--keep``). Prints figures and
ratios; asserts nothing (this machine's two cores are shared: compare the ratios of one
run, not the seconds of two).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from cgi_infer.core.sim import CONSTRAINT_TYPES
from cgi_infer.core.sim.demonstration import simulate_demonstration, simulate_session
from cgi_infer.io.demonstrations import write_demonstration

ANNOTATE_TARGET_S = 2.0
SECTIONS = ("startup", "infer", "annotate", "batch", "auto")
AUTO_TARGET = 0.10
END_TO_END_TARGET_S = 2.0
DECODE_RATIO_TARGET = 0.07
BATCH_TARGET = 1.85
IOU = 0.9
NS = 1_000_000_000


def seconds(ns: int) -> str:
    return f"{ns / NS:.3f} s"


def machine() -> str:
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{os.cpu_count()} cores ({model}), Python {platform.python_version()}, "
            f"load average {os.getloadavg()[0]:.1f}")


# -- the recordings --------------------------------------------------------------------


def make_session(folder: Path) -> tuple[Path, list[tuple[int, int, str]]]:
    """The 10-minute session as MCAP (kept in ``folder``) and its truth (start_ns, end_ns,
    constraint) per interaction."""
    path = folder / "session.mcap"
    truth_path = folder / "session.truth.json"
    if path.exists() and truth_path.exists():
        kept = [(int(a), int(b), str(c)) for a, b, c in json.loads(truth_path.read_text())]
        return path, kept
    t0 = time.perf_counter_ns()
    demo = simulate_session(np.random.default_rng(3))
    path = write_demonstration(demo, folder, "session", "mcap")
    truth = [(s.start_ns, s.end_ns, s.constraint) for s in demo.segments]
    truth_path.write_text(json.dumps(truth))
    print(f"generated {path} ({path.stat().st_size / 2**20:.1f} MiB, {len(truth)} "
          f"interactions) in {seconds(time.perf_counter_ns() - t0)}")
    return path, truth


def make_batch(folder: Path) -> Path:
    """Eight one-minute tongs recordings with six interactions each."""
    batch_dir = folder / "batch"
    batch_dir.mkdir(exist_ok=True)
    for seed in range(8):
        if not (batch_dir / f"b{seed}.mcap").exists():
            demo = simulate_demonstration(list(CONSTRAINT_TYPES), np.random.default_rng(100 + seed))
            write_demonstration(demo, batch_dir, f"b{seed}", "mcap")
    return batch_dir


# -- fresh processes -------------------------------------------------------------------


def run_cli(args: list[str], ok: tuple[int, ...] = (0, 1)) -> tuple[int, float]:
    """Wall time (ns) and peak RSS (MiB) of one ``cgi`` run in a fresh process."""
    wall, peak, _ = run_cli_cpu(args, ok)
    return wall, peak


def run_cli_cpu(args: list[str], ok: tuple[int, ...] = (0, 1)) -> tuple[int, float, int]:
    """Wall time (ns), peak RSS (MiB) and CPU time (ns, its worker processes included)
    of one ``cgi`` run in a fresh process: the child's own resource usage (``wait4``),
    not this process's running maximum over every child so far. The peak is an upper
    bound: it counts this process's pages the child had between fork and exec
    (``benchmarks/bench_memory.py`` measures from a small parent)."""
    start = time.perf_counter_ns()
    proc = subprocess.Popen([sys.executable, "-m", "cgi_infer", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter_ns() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    proc.stderr.close()
    if proc.returncode not in ok:
        raise SystemExit(f"cgi {' '.join(args)} failed ({proc.returncode}): {err}")
    return wall, usage.ru_maxrss / 1024.0, round((usage.ru_utime + usage.ru_stime) * NS)


def run_python(code: str) -> str:
    """The standard output of ``code`` run by a fresh interpreter."""
    proc = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True,
                          text=True)
    if proc.returncode != 0:
        raise SystemExit(f"child failed ({proc.returncode}): {proc.stderr}")
    return proc.stdout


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
        best = None
        for _ in range(5):
            start = time.perf_counter_ns()
            proc = subprocess.run([sys.executable, "-c", entry, *args], check=False,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            wall = time.perf_counter_ns() - start
            best = wall if best is None else min(best, wall)
            if proc.returncode != ok:
                raise SystemExit(f"{label}: exit {proc.returncode}: {proc.stderr}")
        assert best is not None
        print(f"  {label:<26} {seconds(best):>9} (target {target} s, "
              f"ratio {best / NS / target:.2f})")


# -- end to end ------------------------------------------------------------------------


def reference_decode(path: Path) -> tuple[int, int]:
    """Wall time (ns) and count of decoding every message of ``path`` with mcap_ros2's
    decoder (one field of each read, so nothing is skipped lazily)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    start = time.perf_counter_ns()
    count = 0
    checksum = 0.0
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, _channel, _message, msg in reader.iter_decoded_messages(
                log_time_order=False):
            count += 1
            checksum += msg.header.stamp.nanosec
    wall = time.perf_counter_ns() - start
    if not checksum > 0:
        raise SystemExit("reference decode read no stamps")
    return wall, count


def matches(truth: list[tuple[int, int, str]], found: list[tuple[int, int, str]]
            ) -> tuple[int, int, int]:
    """Interactions found (IoU >= 0.9 with a found segment), of them classified as
    simulated, and found segments matching no interaction (invented)."""
    hits = right = 0
    used: set[int] = set()
    for t0, t1, ctype in truth:
        best, which = 0.0, -1
        for j, (f0, f1, _) in enumerate(found):
            inter = min(t1, f1) - max(t0, f0)
            if inter > 0:
                iou = inter / (max(t1, f1) - min(t0, f0))
                if iou > best:
                    best, which = iou, j
        if best >= IOU:
            hits += 1
            used.add(which)
            right += int(found[which][2] == ctype)
    return hits, right, len(found) - len(used)


def end_to_end(path: Path, truth: list[tuple[int, int, str]], folder: Path) -> None:
    n_truth = len(truth)
    out = folder / "session.json"
    decode_ns, n_msgs = reference_decode(path)
    wall, peak = run_cli(["infer", str(path), "--jobs", "2", "--out", str(out), "-q"])
    report = json.loads(out.read_text())
    found = [(round(s["start"] * NS), round(s["end"] * NS), s["constraint"])
             for s in report["segments"]]
    hits, right, invented = matches(truth, found)
    ratio = wall / decode_ns
    print(f"cgi infer --jobs 2, 10-minute session ({path.stat().st_size / 2**20:.0f} MiB, "
          f"{n_msgs:,} messages, {n_truth} interactions), fresh process:")
    print(f"  wall {seconds(wall)} (target {END_TO_END_TARGET_S} s, "
          f"ratio {wall / NS / END_TO_END_TARGET_S:.2f}); peak RSS <= {peak:.0f} MiB "
          "(see bench_memory.py)")
    print(f"  reference decode (mcap_ros2, every message) {seconds(decode_ns)} "
          f"({n_msgs / (decode_ns / NS):,.0f} msg/s); cgi infer / decode = {ratio:.3f} "
          f"(target {DECODE_RATIO_TARGET}, ratio {ratio / DECODE_RATIO_TARGET:.2f})")
    print(f"  interactions found {hits}/{n_truth} ({100.0 * hits / n_truth:.1f} %), "
          f"classified as simulated {right}/{hits}, invented {invented} "
          f"({len(found)} segments reported)")
    stages(path, truth, wall)


def stages(path: Path, truth: list[tuple[int, int, str]], wall_ns: int) -> None:
    """The pipeline's stages timed one by one in this process (the library imported),
    as ``cgi infer --jobs 2`` runs them; what the fresh process spent beyond them."""
    from cgi_infer import api
    from cgi_infer.core.segment import segment
    from cgi_infer.io.config import resolve_config
    from cgi_infer.io.loading import LoadedRecording, requested_sources, samples_from_streams
    from cgi_infer.io.readers import open_recording

    jobs = 2
    marks = [time.perf_counter_ns()]
    cfg = resolve_config(path)
    reader = open_recording(path)
    streams = reader.read(*requested_sources(cfg))
    marks.append(time.perf_counter_ns())
    samples, summary = samples_from_streams(streams, cfg, jobs)
    loaded = LoadedRecording(path=path, format=streams.format, config=cfg, samples=samples,
                             summary=summary)
    marks.append(time.perf_counter_ns())
    loaded, _, _, bias = api._without_sensor_bias(loaded)
    marks.append(time.perf_counter_ns())
    segs = [s for s in segment(loaded.samples, cfg.segmentation, bias)
            if s.n_samples >= api.MIN_SEGMENT_SAMPLES]
    marks.append(time.perf_counter_ns())
    results = api._infer_segments(loaded, segs, jobs, None)
    marks.append(time.perf_counter_ns())
    kept, _, _ = api._tidy_recognized(loaded, segs, results)
    marks.append(time.perf_counter_ns())
    n_msgs = sum(len(s) for s in streams.poses.values()) + sum(
        len(s) for s in streams.wrenches.values())
    t_ns = loaded.samples.t_ns
    hits, _, invented = matches(truth, [(int(t_ns[s.start_index]), int(t_ns[s.end_index - 1]),
                                         "") for s in segs])
    d = [int(x) for x in np.diff(marks)]
    n_seg = max(len(segs), 1)

    def line(label: str, ns: int, note: str = "") -> None:
        print(f"    {label:<30} {seconds(ns):>10}  {note}")

    print(f"  stages in this process (library imported, --jobs {jobs}):")
    line(f"read {n_msgs:,} messages", d[0], f"({n_msgs / (d[0] / NS) / 1e6:.2f} M msg/s)")
    line("synchronise", d[1], f"({len(samples):,} samples)")
    line("sensor bias removal", d[2])
    line("segment (recognizer)", d[3], f"({len(segs)} segments, target 0.5 s, ratio "
         f"{d[3] / NS / 0.5:.2f}; found {hits}/{len(truth)}, invented {invented})")
    line(f"infer, {jobs} processes", d[4], f"({seconds(d[4] // n_seg)} per segment, "
         f"{seconds(d[4] * jobs // n_seg)} of a core each)")
    line("merge neighbours", d[5], f"({len(kept)} segments)")
    line("sum of the stages", sum(d), f"(the fresh process: {seconds(wall_ns)}, with its "
         "start-up, imports and report; the load may have changed in between)")


def change_detection(path: Path, folder: Path, rounds: int = 2) -> None:
    """What change detection (``segmentation.change_detection``, issue 13: <= 30 % of
    ``cgi infer``) costs on the session: fresh ``cgi infer --jobs 2`` runs with it off
    and on, alternating (the machine's load drifts), and the segments each reports."""
    import yaml

    config = yaml.safe_load(path.with_suffix(".yaml").read_text())
    off_config = folder / "session_change_detection_off.yaml"
    off_config.write_text(yaml.safe_dump(
        {**config, "segmentation": {**(config.get("segmentation") or {}),
                                    "change_detection": False}}))
    walls: dict[str, list[int]] = {"off": [], "on": []}
    found: dict[str, int] = {}
    for _ in range(rounds):
        for label, cfg in (("off", off_config), ("on", path.with_suffix(".yaml"))):
            out = folder / f"session_change_detection_{label}.json"
            wall, _ = run_cli(["infer", str(path), "--config", str(cfg), "--jobs", "2",
                               "--out", str(out), "-q"])
            walls[label].append(wall)
            report = json.loads(out.read_text())
            found[label] = len(report["segments"])
            found[f"{label}_split"] = sum("split_from" in s for s in report["segments"])
    off, on = min(walls["off"]), min(walls["on"])
    print(f"change detection, cgi infer --jobs 2 of the session, best of {rounds} "
          "alternating fresh runs:")
    print(f"  off {seconds(off)}, on {seconds(on)}: on / off = {on / off:.2f} "
          f"(target <= 1.30); segments off {found['off']}, on {found['on']} "
          f"({found['on_split']} from splits)")


# -- batch -----------------------------------------------------------------------------


OVERHEAD_CHILD = textwrap.dedent("""
    import time
    t0 = time.perf_counter_ns()
    import cgi_infer.cli.batch, cgi_infer.batch as b
    t1 = time.perf_counter_ns()
    from cgi_infer.parallel import preload_pipeline
    preload_pipeline()
    t2 = time.perf_counter_ns()
    args = [(f"{OUT}/missing{i}.mcap", "{OUT}", None, None, False) for i in range(16)]
    t3 = time.perf_counter_ns()
    assert all(r.status == "failed" for r in b._run_processes(args, 2))
    t4 = time.perf_counter_ns()
    for a in args:
        b.run_one(*a)
    t5 = time.perf_counter_ns()
    print(t1 - t0, t2 - t1, t4 - t3, t5 - t4)
""")


def annotate(path: Path, folder: Path) -> None:
    """``cgi annotate`` of the session with its report (issue 13: <= 2 s beyond copying
    the file), against copying the file, in fresh processes."""
    report = folder / "session.json"
    if not report.exists():
        run_cli(["infer", str(path), "--jobs", "2", "--out", str(report), "-q"])
    out = folder / "session_annotated.mcap"
    out.unlink(missing_ok=True)
    start = time.perf_counter_ns()
    shutil.copyfile(path, folder / "session_copy.mcap")
    copy = time.perf_counter_ns() - start
    (folder / "session_copy.mcap").unlink()
    wall, peak, cpu = run_cli_cpu(["annotate", str(path), "--report", str(report),
                                   "--out", str(out)], ok=(0,))
    beyond = (wall - copy) / NS
    print(f"cgi annotate, the session ({path.stat().st_size / 2**20:.0f} MiB), fresh "
          f"process: wall {seconds(wall)}, CPU {seconds(cpu)}, peak RSS <= {peak:.0f} MiB; "
          f"copying the file {seconds(copy)}; beyond the copy {beyond:.2f} s "
          f"(target {ANNOTATE_TARGET_S} s, ratio {beyond / ANNOTATE_TARGET_S:.2f})")


def batch(folder: Path) -> None:
    batch_dir = make_batch(folder)
    walls, cpus = {}, {}
    for jobs in (1, 2):
        walls[jobs], _, cpus[jobs] = run_cli_cpu(
            ["batch", str(batch_dir), "--out", str(folder / f"r{jobs}"), "--jobs", str(jobs),
             "-q"], ok=(0,))
    one, two = walls[1], walls[2]
    speedup = one / two
    print(f"cgi batch, 8 one-minute recordings: --jobs 1 {seconds(one)}, --jobs 2 "
          f"{seconds(two)}, speed-up {speedup:.2f}x (target {BATCH_TARGET}x, "
          f"ratio {speedup / BATCH_TARGET:.2f})")

    def work_ns(d: Path) -> int:
        rows = json.loads((d / "summary.json").read_text())["recordings"]
        return round(sum(float(r["seconds"]) for r in rows) * NS)

    w1, w2 = work_ns(folder / "r1"), work_ns(folder / "r2")
    version, _ = run_cli(["--version"], ok=(0,))
    command, _ = run_cli(["batch", str(folder / "no-such-input"), "--out",
                          str(folder / "r0")], ok=(1,))
    imports_cmd, preload, workers16, serial16 = (
        int(x) for x in run_python(OVERHEAD_CHILD.replace("{OUT}", str(folder))).split())
    per_rec = (workers16 * 2 - serial16) // 16  # a worker's share, less the failing read
    fixed = command + preload
    idle = two - fixed - w2 // 2
    best = (fixed + w1) / (fixed + w1 / 2)
    print("  where the time goes (fresh processes; seconds of wall unless said):")
    print(f"    interpreter + cgi --version        {seconds(version)}")
    print(f"    cgi batch up to its inputs          {seconds(command)} (imports of the "
          f"batch command {seconds(imports_cmd)})")
    print(f"    pipeline imports, once              {seconds(preload)} (in the main "
          "process before the workers fork; with --jobs 1 on first use)")
    print(f"    worker per recording                {per_rec / 1e6:.1f} ms (start, "
          "set-up, hand-over: 16 failing recordings on 2 workers, less their own time)")
    print(f"    recordings' own work                {seconds(w1)} on one worker, "
          f"{seconds(w2)} summed over two ({w2 / w1:.2f}x: two workers on two shared "
          "cores slow each other)")
    print(f"    --jobs 2 beyond start-up + work/2   {seconds(idle)} (the last recording "
          "alone, hand-over, the summary)")
    print(f"  the best --jobs 2 can do with this fixed cost and no slow-down: {best:.2f}x; "
          f"with the measured slow-down: {(fixed + w1) / (fixed + w2 / 2):.2f}x")
    # CPU time leaves out the time other jobs of a shared machine hold the cores (though
    # not what they do to the caches): what two workers cost beyond one.
    print(f"  CPU time, workers included: --jobs 1 {seconds(cpus[1])}, --jobs 2 "
          f"{seconds(cpus[2])} ({cpus[2] / cpus[1]:.2f}x)")


def auto_thresholds(path: Path, truth: list[tuple[int, int, str]], folder: Path,
                    rounds: int = 2) -> None:
    """What ``thresholds: auto`` costs on the session (issue 10: the noise estimation at
    most 10 % of ``cgi infer``)."""
    import yaml

    from cgi_infer import api
    from cgi_infer.core.segment import segment
    from cgi_infer.io.config import resolve_config
    from cgi_infer.io.loading import LoadedRecording, requested_sources, samples_from_streams
    from cgi_infer.io.readers import open_recording

    cfg_path = path.with_suffix(".yaml")
    auto_path = folder / "session_auto.yaml"
    data = yaml.safe_load(cfg_path.read_text())
    data["thresholds"] = "auto"
    auto_path.write_text(yaml.safe_dump(data))
    cfg = resolve_config(path, auto_path)
    streams = open_recording(path).read(*requested_sources(cfg))
    samples, summary = samples_from_streams(streams, cfg, 2)
    loaded = LoadedRecording(path=path, format=streams.format, config=cfg, samples=samples,
                             summary=summary)
    loaded, _, _, bias = api._without_sensor_bias(loaded)
    segs = [s for s in segment(loaded.samples, cfg.segmentation, bias)
            if s.n_samples >= api.MIN_SEGMENT_SAMPLES]
    parts = [loaded.samples.select(slice(s.start_index, s.end_index)) for s in segs]
    best = None
    for _ in range(3):
        t0 = time.perf_counter_ns()
        quiet, _ = api._quiet_noise(loaded, bias)
        gain = api._velocity_gain(loaded)
        for part in parts:
            api._segment_noise(part, quiet, cfg.inference, gain)
        took = time.perf_counter_ns() - t0
        best = took if best is None else min(best, took)
    assert best is not None
    walls: dict[str, list[int]] = {"config": [], "auto": []}
    found: dict[str, tuple[int, int]] = {}
    for _ in range(rounds):
        for mode, config in (("config", cfg_path), ("auto", auto_path)):
            out = folder / f"session_{mode}.json"
            wall, _ = run_cli(["infer", str(path), "-c", str(config), "--jobs", "2",
                               "--out", str(out), "-q"])
            walls[mode].append(wall)
            report = json.loads(out.read_text())
            got = [(round(s["start"] * NS), round(s["end"] * NS), s["constraint"])
                   for s in report["segments"]]
            hits, right, _ = matches(truth, got)
            found[mode] = (hits, right)
    w_cfg, w_auto = min(walls["config"]), min(walls["auto"])
    print(f"thresholds: auto on the 10-minute session ({len(segs)} segments):")
    print(f"  noise estimation (quiet periods, {len(parts)} segments' third differences, "
          f"velocity gain): {seconds(best)} = {best / w_cfg:.3f} of cgi infer "
          f"(target {AUTO_TARGET}, ratio {best / w_cfg / AUTO_TARGET:.2f})")
    print(f"  cgi infer --jobs 2, best of {rounds}: config thresholds {seconds(w_cfg)}, "
          f"auto {seconds(w_auto)} (auto / config = {w_auto / w_cfg:.2f}: the estimation "
          "and every model's per-sample force and moment thresholds)")
    for mode, (hits, right) in found.items():
        print(f"  {mode}: interactions found {hits}/{len(truth)}, classified as simulated "
              f"{right}/{hits}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="Folder to keep the generated recordings in.")
    parser.add_argument("--only", default=",".join(SECTIONS),
                        help=f"Comma-separated sections to run, of {', '.join(SECTIONS)}.")
    parser.add_argument("--startup-only", action="store_true",
                        help="Only the start-up figures (a few seconds): --only startup.")
    args = parser.parse_args()
    sections = ["startup"] if args.startup_only else args.only.split(",")
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        parser.error(f"unknown section(s) {', '.join(sorted(unknown))}")
    print(f"machine: {machine()}")
    if "startup" in sections:
        start_up()
    folder = args.keep or Path(tempfile.mkdtemp(prefix="cgi-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    if "infer" in sections:
        path, truth = make_session(folder)
        end_to_end(path, truth, folder)
        change_detection(path, folder)
    if "annotate" in sections:
        path, _ = make_session(folder)
        annotate(path, folder)
    if "batch" in sections:
        batch(folder)
    if "auto" in sections:
        path, truth = make_session(folder)
        auto_thresholds(path, truth, folder)


if __name__ == "__main__":
    main()
