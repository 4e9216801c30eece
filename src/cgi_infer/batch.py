"""Batch inference over many recordings: one report each plus a summary.

Each recording is one task (:func:`run_one`, a top-level function so process pools
and Dask can ship it). A failing recording is recorded with its error and the batch
goes on. Reports are written atomically, so an interrupted batch never leaves a
truncated report; ``skip_existing`` resumes one.
"""

from __future__ import annotations

import contextlib
import gc
import glob
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from cgi_infer import __version__
from cgi_infer.api import infer
from cgi_infer.errors import CgiError, describe, show
from cgi_infer.io.atomic import write_text_atomic
from cgi_infer.io.readers import READERS, detect_format
from cgi_infer.io.report import write_report

RECORDING_SUFFIXES = (".mcap", ".bag", ".csv")


class BatchInputError(CgiError):
    """The batch's inputs cannot be resolved (nothing found, duplicate stems)."""


@dataclass(frozen=True)
class TaskResult:
    """The outcome of one recording in a batch."""

    recording: str
    report: str
    status: str  # "ok", "failed" or "skipped"
    error: str | None = None
    n_segments: int | None = None
    constraints: tuple[str, ...] = ()
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["constraints"] = list(self.constraints)
        return out


def _is_recording_dir(path: Path) -> bool:
    """A ROS 2 bag directory, or a folder of per-topic CSVs and nothing else a
    recording could be (a folder of wide CSVs or MCAPs is a folder of recordings)."""
    try:
        fmt = detect_format(path)
    except CgiError:
        return False
    if fmt != "csv-topics":
        return fmt in READERS
    children = [c for c in path.iterdir() if not c.name.startswith(".")]
    if any(c.suffix.lower() in (".mcap", ".bag") or c.is_dir() for c in children):
        return False
    return all(detect_format(c) == "csv-topics" for c in children if c.suffix.lower() == ".csv")


def find_recordings(inputs: Sequence[str]) -> list[Path]:
    """Recordings named by ``inputs``: files, ROS 2 bag directories, folders (searched
    for recordings, not recursively into bag directories) and glob patterns."""
    found: list[Path] = []
    for item in inputs:
        # A pattern the shell did not expand (quoted, or from a batch script).
        matches = sorted(glob.glob(item)) if glob.has_magic(item) else [item]  # noqa: PTH207
        if not matches:
            raise BatchInputError(f"{item}: no file matches this pattern")
        for match in matches:
            path = Path(match)
            if not path.exists():
                raise BatchInputError(f"{path}: no such file or directory")
            if path.is_dir() and not _is_recording_dir(path):
                found += _scan_folder(path)
            else:
                found.append(path)
    unique = list(dict.fromkeys(found))
    if not unique:
        raise BatchInputError(f"{', '.join(inputs)}: no recordings found")
    stems: dict[str, Path] = {}
    for path in unique:
        other = stems.setdefault(report_stem(path), path)
        if other != path:
            raise BatchInputError(
                f"{other} and {path} would both write {report_stem(path)}.json; rename one"
            )
    return unique


def _scan_folder(folder: Path) -> list[Path]:
    out = []
    for child in sorted(folder.iterdir()):
        if child.name.startswith("."):
            continue
        if child.is_dir():
            if _is_recording_dir(child):
                out.append(child)
            else:
                out += _scan_folder(child)
        elif child.suffix.lower() in RECORDING_SUFFIXES:
            out.append(child)
    return out


def report_stem(recording: Path) -> str:
    """The stem of a recording's report (``DIR/<stem>.json``)."""
    return recording.name if recording.is_dir() else recording.stem


def run_one(
    recording: str,
    out_dir: str,
    config: str | None = None,
    tool: str | None = None,
    skip_existing: bool = False,
) -> TaskResult:
    """Infer one recording and write ``out_dir/<stem>.json``; never raises for bad data."""
    path = Path(recording)
    report_path = Path(out_dir) / f"{report_stem(path)}.json"
    if skip_existing and report_path.is_file():
        return TaskResult(recording, str(report_path), "skipped")
    start = time.perf_counter()
    try:
        report = infer(path, config, tool=tool)
        write_report(report, report_path)
    except CgiError as err:
        return TaskResult(
            recording,
            str(report_path),
            "failed",
            error=str(err),
            seconds=time.perf_counter() - start,
        )
    except Exception as err:  # an internal error must not stop the batch
        return TaskResult(
            recording,
            str(report_path),
            "failed",
            error=f"internal error: {type(err).__name__}: {describe(err)}",
            seconds=time.perf_counter() - start,
        )
    return TaskResult(
        recording,
        str(report_path),
        "ok",
        n_segments=len(report.segments),
        constraints=tuple(s.constraint for s in report.segments),
        seconds=time.perf_counter() - start,
    )


def run_local(
    recordings: Sequence[Path],
    out_dir: Path,
    *,
    config: str | None,
    tool: str | None,
    skip_existing: bool,
    jobs: int,
    on_result: Callable[[TaskResult], None],
) -> list[TaskResult]:
    """Run the batch on this machine, ``jobs`` processes (1 = in this process).

    With ``jobs`` > 1 the recordings run in ``jobs`` worker processes (forked where the
    platform can, with the pipeline already imported:
    :func:`cgi_infer.parallel.preload_pipeline`), each taking the next recording when
    it is done, the largest recordings first (so the batch does not end on one long
    recording running alone): a worker killed by a signal (the out-of-memory killer's
    SIGKILL) is the failure of the recording it was running, and the batch goes on in a
    new worker; the workers die with this process; on Ctrl-C (KeyboardInterrupt here)
    the running workers are stopped before the interrupt goes on up.
    """
    args = [(str(p), str(out_dir), config, tool, skip_existing) for p in recordings]
    results: list[TaskResult] = []
    if jobs <= 1 or len(args) <= 1:
        for a in args:
            results.append(run_one(*a))
            on_result(results[-1])
        return results
    args.sort(key=lambda a: -_size_bytes(Path(a[0])))  # stable: ties keep their order
    for result in _run_processes(args, min(jobs, len(args))):
        results.append(result)
        on_result(result)
    return results


_Args = tuple[str, str, str | None, str | None, bool]


def _size_bytes(path: Path) -> int:
    """Bytes of a recording (a file, or the files of a bag or CSV folder), a proxy for
    its work; 0 when it cannot be read (it will fail quickly)."""
    try:
        if not path.is_dir():
            return path.stat().st_size
        return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
    except OSError:
        return 0


def _worker(conn: Any, parent: int) -> None:
    """A worker process: runs the recordings ``conn`` sends, one at a time, sending each
    one's TaskResult back, until it is sent None (or the batch is gone)."""
    import signal
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle

    def stop(signum: int, frame: Any) -> None:
        sys.exit(128 + signum)  # unwinds: a report being written is removed, not left

    signal.signal(signal.SIGTERM, stop)
    from cgi_infer.parallel import die_with_parent, single_threaded_blas

    die_with_parent(parent)

    single_threaded_blas()
    while True:
        try:
            args: _Args | None = conn.recv()
        except (EOFError, OSError):  # the batch has gone
            return
        if args is None:
            break
        try:
            result = run_one(*args)
        except BaseException as err:  # run_one catches Exception; SystemExit from stop()
            if isinstance(err, SystemExit):
                raise
            result = TaskResult(args[0], str(_report_path(args)), "failed",
                                error=f"internal error: {type(err).__name__}")
        conn.send(result)
    conn.close()


def _report_path(args: _Args) -> Path:
    return Path(args[1]) / f"{report_stem(Path(args[0]))}.json"


def _signal_name(code: int) -> str:
    import signal

    try:
        return signal.Signals(code).name
    except ValueError:
        return f"signal {code}"


@dataclass
class _Slot:
    """A worker process of :func:`_run_processes` and the recording it is running."""

    proc: Any
    conn: Any
    task: _Args | None = None
    start: float = 0.0
    closed: bool = False  # its end of the pipe is closed: it died


def _run_processes(args: Sequence[_Args], jobs: int) -> Iterator[TaskResult]:
    """Results of ``run_one(*a)`` for every ``a``, in ``jobs`` worker processes that
    each take the next recording when they are done (in the order of ``args``).

    A worker that dies (killed by a signal) fails the recording it was running and is
    replaced while recordings remain. Forked workers start with the pipeline imported
    and keep it, and their warm heap, from one recording to the next: process start,
    imports and set-up are paid once per worker, not once per recording.
    """
    import multiprocessing
    import os
    from collections import deque
    from multiprocessing.connection import wait

    methods = multiprocessing.get_all_start_methods()
    forking = "fork" in methods
    ctx: Any = multiprocessing.get_context("fork" if forking else "spawn")
    if forking:  # the workers inherit the imports instead of each doing them again
        from cgi_infer.parallel import preload_pipeline

        preload_pipeline()
        # The workers' garbage collections then skip the inherited objects (and so do not
        # write to, and copy, the pages that hold them).
        gc.freeze()
    pending = deque(args)
    slots: dict[Any, _Slot] = {}  # sentinel -> worker

    def start_worker() -> None:
        here, there = ctx.Pipe(duplex=True)
        proc = ctx.Process(target=_worker, args=(there, os.getpid()), daemon=True,
                           name=f"cgi-batch-worker-{len(slots) + 1}")
        proc.start()
        there.close()
        slot = _Slot(proc, here)
        slots[proc.sentinel] = slot
        assign(slot)

    def assign(slot: _Slot) -> None:
        """The next recording to ``slot``, or None (it exits) when none is left."""
        slot.task = pending.popleft() if pending else None
        slot.start = time.perf_counter()
        try:
            slot.conn.send(slot.task)
        except OSError:  # it died: the recording goes to its replacement
            if slot.task is not None:
                pending.appendleft(slot.task)
            slot.task = None
            slot.closed = True

    try:
        for _ in range(min(jobs, len(pending))):
            start_worker()
        while slots:
            busy = {s.conn: s for s in slots.values() if s.task is not None and not s.closed}
            ready: list[Any] = wait([*busy, *slots])
            for conn in ready:  # results first: a worker may send one and then die
                if conn not in busy:
                    continue
                slot = busy[conn]
                try:
                    result: TaskResult = conn.recv()
                except (EOFError, OSError):  # died; its exit is handled below
                    slot.closed = True
                    continue
                slot.task = None
                yield result
                assign(slot)
            for sentinel in ready:
                if sentinel not in slots:
                    continue
                slot = slots.pop(sentinel)
                slot.proc.join()
                task = slot.task
                if task is not None and not slot.closed and slot.conn.poll():
                    with contextlib.suppress(EOFError, OSError):  # sent just before dying
                        yield slot.conn.recv()
                        task = None
                slot.conn.close()
                if task is not None:
                    yield _died(task, slot.proc.exitcode, time.perf_counter() - slot.start)
                if pending:
                    start_worker()
    finally:  # Ctrl-C, or the caller stopped early: no worker outlives the batch
        for slot in slots.values():
            if slot.proc.is_alive():
                slot.proc.terminate()
        for slot in slots.values():
            slot.proc.join(5)
            if slot.proc.is_alive():
                slot.proc.kill()
                slot.proc.join()
            slot.conn.close()
        if forking:
            gc.unfreeze()


def _died(args: _Args, exitcode: int | None, seconds: float) -> TaskResult:
    """The result of a worker that ended without one (killed); removes the temporary
    file of a report it was writing."""
    report = _report_path(args)
    for tmp in report.parent.glob(f".{glob.escape(report.name)}.*.tmp"):
        with contextlib.suppress(OSError):
            tmp.unlink()
    if exitcode is not None and exitcode < 0:
        how = f"killed by {_signal_name(-exitcode)}"
        if -exitcode == 9:
            how += ", as the out-of-memory killer does"
    else:
        how = f"exit code {exitcode}"
    return TaskResult(args[0], str(report), "failed",
                      error=f"{show(args[0])}: the worker process died without a result: {how}",
                      seconds=seconds)


def reports_on_disk(recordings: Sequence[Path], out_dir: Path, done: Iterable[TaskResult],
                    since: float) -> list[TaskResult]:
    """Results for the recordings not in ``done`` whose report is in ``out_dir`` (an
    interrupted batch: written by a stopped worker, "ok" when newer than ``since`` (a
    ``time.time()``), else kept from an earlier run, "skipped")."""
    import json

    seen = {r.recording for r in done}
    out: list[TaskResult] = []
    for rec in recordings:
        if str(rec) in seen:
            continue
        path = out_dir / f"{report_stem(rec)}.json"
        try:
            fresh = path.stat().st_mtime >= since
            doc = json.loads(path.read_text(encoding="utf-8"))
            segments = doc["segments"]
            constraints = tuple(str(seg["constraint"]) for seg in segments)
        except (OSError, ValueError, KeyError, TypeError):
            continue
        out.append(TaskResult(str(rec), str(path), "ok" if fresh else "skipped",
                              n_segments=len(constraints), constraints=constraints))
    return out


def run_dask(
    recordings: Sequence[Path],
    out_dir: Path,
    *,
    scheduler: str,
    config: str | None,
    tool: str | None,
    skip_existing: bool,
    on_result: Callable[[TaskResult], None],
) -> list[TaskResult]:
    """Run the batch on a Dask distributed cluster (``pip install 'cgi-infer[dask]'``).

    The workers must see the recordings and ``out_dir`` at the same paths (a shared
    file system) and have cgi installed.
    """
    try:
        from dask.distributed import Client, as_completed
    except ImportError as err:
        raise CgiError("--scheduler needs Dask: pip install 'cgi-infer[dask]'") from err
    results: list[TaskResult] = []
    with Client(scheduler) as client:  # type: ignore[no-untyped-call]
        futures = [
            client.submit(run_one, str(p), str(out_dir), config, tool, skip_existing, pure=False)
            for p in recordings
        ]
        for fut in as_completed(futures):  # type: ignore[no-untyped-call]
            results.append(fut.result())
            on_result(results[-1])
    return results


def summary_document(
    results: Iterable[TaskResult], out_dir: Path, *, config: str | None, interrupted: bool
) -> dict[str, Any]:
    """The JSON-able ``summary.json`` of a batch (results sorted by recording)."""
    rows = sorted(results, key=lambda r: r.recording)
    return {
        "schema_version": 1,
        "generated_by": f"cgi {__version__}",
        "out_dir": str(out_dir),
        "config": config,
        "interrupted": interrupted,
        "n_recordings": len(rows),
        "n_ok": sum(r.status == "ok" for r in rows),
        "n_failed": sum(r.status == "failed" for r in rows),
        "n_skipped": sum(r.status == "skipped" for r in rows),
        "recordings": [r.to_dict() for r in rows],
    }


@contextlib.contextmanager
def batch_lock(out_dir: Path) -> Iterator[None]:
    """Hold the lock of the output folder for a batch (``flock`` on the folder itself, so
    no lock file is left in it): a second batch into the same folder, which would replace
    the first one's summary.json, fails at once."""
    import fcntl
    import os

    try:
        fd = os.open(out_dir, os.O_RDONLY)
    except OSError as err:
        raise BatchInputError(f"{show(out_dir)}: cannot open the output folder: "
                              f"{err.strerror or describe(err)}") from err
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            raise BatchInputError(
                f"{show(out_dir)}: another cgi batch is writing into this folder; wait for "
                "it to finish or choose another --out") from err
        yield
    finally:
        os.close(fd)  # releases the lock


def write_summary(document: dict[str, Any], out_dir: Path) -> Path:
    """Write ``out_dir/summary.json`` atomically."""
    import json

    path = out_dir / "summary.json"
    write_text_atomic(path, json.dumps(document, indent=2) + "\n")
    return path
