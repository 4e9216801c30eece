"""``cgi batch INPUT... --out DIR``: one report per recording plus ``summary.json``."""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cgi_infer.cli.app import app
from cgi_infer.cli.options import ToolOption
from cgi_infer.errors import one_line, show
from cgi_infer.io.files import make_output_dir

if TYPE_CHECKING:  # cgi_infer.batch (the library) is imported when the command runs
    from cgi_infer.batch import TaskResult


class Progress:
    """A progress bar on stderr (a line per recording when stderr is not a terminal)."""

    def __init__(self, total: int, quiet: bool) -> None:
        self.total = total
        self.done = 0
        self.failed = 0
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.start = time.perf_counter()

    def rate_and_eta(self) -> str:
        """``12.3 s, 0.81 rec/s, ETA 4.9 s`` from the recordings done so far."""
        elapsed = time.perf_counter() - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        eta_text = "-" if not math.isfinite(eta) else f"{eta:.1f} s"
        return f"{elapsed:.1f} s, {rate:.2f} rec/s, ETA {eta_text}"

    def __call__(self, result: TaskResult) -> None:
        self.done += 1
        self.failed += result.status == "failed"
        if self.quiet:
            return
        name = show(Path(result.recording).name)
        status = result.status if result.error is None else f"failed: {result.error}"
        status = one_line(status)
        if self.tty:
            width = 30
            filled = int(width * self.done / max(self.total, 1))
            bar = "#" * filled + "-" * (width - filled)
            sys.stderr.write(f"\r[{bar}] {self.done}/{self.total} ({self.failed} failed) "
                             f"{self.rate_and_eta()}")
            if result.status == "failed":
                sys.stderr.write(f"\n{name}: {status}\n")
            if self.done == self.total:
                sys.stderr.write("\n")
        else:
            sys.stderr.write(f"cgi: [{self.done}/{self.total}] {name}: {status} "
                             f"({self.rate_and_eta()})\n")
        sys.stderr.flush()


def summary_lines(document: dict[str, object]) -> list[str]:
    rows = document["recordings"]
    assert isinstance(rows, list)
    lines = [f"  {'recording':<32} {'status':<8} {'segments':>8}  constraints"]
    for row in rows:
        cons = ", ".join(row["constraints"]) if row["constraints"] else (row["error"] or "")
        seg = "" if row["n_segments"] is None else str(row["n_segments"])
        name = show(Path(row["recording"]).name)
        lines.append(one_line(f"  {name:<32} {row['status']:<8} {seg:>8}  {cons}"))
    lines.append(
        f"  {document['n_ok']} ok, {document['n_failed']} failed, {document['n_skipped']} skipped"
    )
    return lines


@app.command("batch")
def batch_command(
    inputs: Annotated[list[str], typer.Argument(help="Recordings, folders of recordings, or glob patterns.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the reports (<stem>.json) and summary.json.")],
    config: Annotated[Path | None, typer.Option("--config", "-c", help="One tool config for all (default: each recording's <stem>.yaml, else the built-in wide_csv config for a wide CSV and the tongs config for other formats).")] = None,
    tool: ToolOption = None,
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1, help="Parallel processes (default: all cores).")] = os.cpu_count() or 1,
    skip_existing: Annotated[bool, typer.Option("--skip-existing", help="Keep reports already in --out (resume an interrupted batch).")] = False,
    scheduler: Annotated[str | None, typer.Option("--scheduler", help="Dask distributed scheduler address (needs cgi-infer[dask]); workers must share the file system.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress or summary on stderr.")] = False,
) -> None:
    """Infer many recordings; keeps going past bad ones (exit 1 if any failed)."""
    from cgi_infer.batch import batch_lock, find_recordings, report_stem

    recordings = find_recordings(inputs)
    make_output_dir(out)
    if any(report_stem(p) == "summary" for p in recordings):
        raise typer.BadParameter("a recording named 'summary' would overwrite summary.json")
    with batch_lock(out):
        _run_batch(recordings, out, config, tool, jobs, skip_existing, scheduler, quiet)


def _run_batch(recordings: list[Path], out: Path, config: Path | None, tool: str | None,
               jobs: int, skip_existing: bool, scheduler: str | None, quiet: bool) -> None:
    from cgi_infer.batch import (
        reports_on_disk,
        run_dask,
        run_local,
        summary_document,
        write_summary,
    )

    progress = Progress(len(recordings), quiet)
    cfg = None if config is None else str(config)
    results: list[TaskResult] = []
    started = time.time()

    def on_result(result: TaskResult) -> None:
        results.append(result)
        progress(result)

    interrupted = False
    try:
        if scheduler is not None:
            run_dask(recordings, out, scheduler=scheduler, config=cfg, tool=tool,
                     skip_existing=skip_existing, on_result=on_result)
        else:
            run_local(recordings, out, config=cfg, tool=tool, skip_existing=skip_existing,
                      jobs=jobs, on_result=on_result)
    except KeyboardInterrupt:
        interrupted = True
    if interrupted:
        # A second Ctrl-C must not lose the summary of what is on disk.
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            found = reports_on_disk(recordings, out, results, since=started)
            document = summary_document([*results, *found], out, config=cfg,
                                        interrupted=True)
            path = write_summary(document, out)
        finally:
            signal.signal(signal.SIGINT, previous)
        n_reports = document["n_ok"] + document["n_skipped"]
        print(f"cgi: interrupted: {path} lists the {n_reports} report(s) on disk and "
              f"{document['n_failed']} failure(s); rerun with --skip-existing to finish",
              file=sys.stderr)
        raise typer.Exit(130)
    document = summary_document(results, out, config=cfg, interrupted=False)
    path = write_summary(document, out)
    if not quiet:
        for line in summary_lines(document):
            print(line, file=sys.stderr)
        print(one_line(f"cgi: wrote {path}"), file=sys.stderr)
    if document["n_failed"]:
        raise typer.Exit(1)
