"""``cgi diff EXPECTED_DIR ACTUAL_DIR``: what changed between two sets of reports.

Reads every ``<stem>.json`` report of both folders (``summary.json`` aside), matches the
recordings by stem and their segments by temporal IoU, and prints a table of what
changed (:mod:`cgi_infer.core.diff`); ``--out FILE.json`` also writes it as JSON. Exit 0
when everything is within tolerance, 1 on any regression (a report missing, a segment
lost or added, a type changed, a boundary or a parameter moved beyond tolerance). The
CI job of the README runs ``cgi batch`` and then this.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cgi_infer.cli.app import app


def _reports(folder: Path) -> dict[str, object]:
    from cgi_infer.errors import CgiError
    from cgi_infer.io.evaluation import read_json

    if not folder.is_dir():
        raise CgiError(f"{folder}: not a folder of reports")
    return {p.stem: read_json(p) for p in sorted(folder.glob("*.json"))
            if p.name != "summary.json"}


@app.command("diff")
def diff_command(
    expected: Annotated[Path, typer.Argument(help="Folder of the expected reports.",
                                             metavar="EXPECTED_DIR")],
    actual: Annotated[Path, typer.Argument(help="Folder of the reports to check.",
                                           metavar="ACTUAL_DIR")],
    deg: Annotated[float, typer.Option("--deg", min=0.0,
                                       help="Angle tolerance of directions (degrees).")] = 0.5,
    mm: Annotated[float, typer.Option("--mm", min=0.0,
                                      help="Distance tolerance of points and offsets (mm).")] = 1.0,
    seconds: Annotated[float, typer.Option("--seconds", min=0.0,
                                           help="Tolerance of segment boundaries (s).")] = 0.1,
    out: Annotated[Path | None, typer.Option("--out", help="Also write the changes as JSON "
                                             "(.json).", metavar="FILE")] = None,
) -> None:
    """Compare two folders of reports; exit 1 on any regression beyond tolerance."""
    import json

    from cgi_infer.core.diff import Tolerances, compare_sets
    from cgi_infer.errors import CgiError
    from cgi_infer.io.atomic import write_text_atomic
    from cgi_infer.io.errors import OutputError

    if out is not None and out.suffix.lower() != ".json":
        raise typer.BadParameter(f"{out}: use a .json file", param_hint="--out")
    want, got = _reports(expected), _reports(actual)
    if not want:
        raise CgiError(f"{expected}: no reports (*.json) to compare against")
    tol = Tolerances(deg=deg, mm=mm, seconds=seconds)
    result = compare_sets(want, got, tol)  # type: ignore[arg-type]
    if out is not None:
        write_text_atomic(out, json.dumps(result.to_dict(tol), indent=2) + "\n", OutputError)
    rows = list(result.changes)
    typer.echo(f"{len(result.recordings)} recording(s) compared, {len(rows)} change(s), "
               f"{result.regressions} regression(s) (tolerances {deg:g} deg, {mm:g} mm, "
               f"{seconds:g} s)")
    if rows:
        widths = (max(len(c.recording) for c in rows), 7, 22)
        typer.echo(f"{'recording':<{widths[0]}}  {'segment':>7}  {'what':<22}  "
                   "expected -> actual")
        for c in rows:
            seg = "-" if c.segment is None else str(c.segment)
            mark = "REGRESSION " if c.regression else ""
            typer.echo(f"{c.recording:<{widths[0]}}  {seg:>7}  {c.what:<22}  {mark}"
                       f"{c.expected} -> {c.actual}")
    if result.regressions:
        raise typer.Exit(1)
