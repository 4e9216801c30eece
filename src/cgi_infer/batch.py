"""Batch inference over many recordings: one report each plus a summary.

Each recording is one task (:func:`run_one`, a top-level function so process pools
and Dask can ship it). A failing recording is recorded with its error and the batch
goes on. Reports are written atomically, so an interrupted batch never leaves a
truncated report; ``skip_existing`` resumes one.
"""

from __future__ import annotations

import glob
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from cgi_infer import __version__
from cgi_infer.api import infer
from cgi_infer.errors import CgiError, describe
from cgi_infer.io.atomic import write_text_atomic
from cgi_infer.io.readers import READERS, detect_format
from cgi_infer.io.report import write_report
from cgi_infer.parallel import process_pool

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
    """Run the batch on this machine, ``jobs`` processes (1 = in this process)."""
    args = [(str(p), str(out_dir), config, tool, skip_existing) for p in recordings]
    results: list[TaskResult] = []
    if jobs <= 1 or len(args) <= 1:
        for a in args:
            results.append(run_one(*a))
            on_result(results[-1])
        return results
    from concurrent.futures import as_completed

    with process_pool(min(jobs, len(args))) as pool:
        futures = [pool.submit(run_one, *a) for a in args]
        try:
            for fut in as_completed(futures):
                results.append(fut.result())
                on_result(results[-1])
        except KeyboardInterrupt:
            for fut in futures:
                fut.cancel()
            raise
    return results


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


def write_summary(document: dict[str, Any], out_dir: Path) -> Path:
    """Write ``out_dir/summary.json`` atomically."""
    import json

    path = out_dir / "summary.json"
    write_text_atomic(path, json.dumps(document, indent=2) + "\n")
    return path
