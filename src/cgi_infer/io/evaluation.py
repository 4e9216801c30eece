"""Files of ``cgi eval``: reading the truth and report JSON, writing the scores.

- :func:`load_truth` reads a truth file (``docs/format.md``, "Truth file").
- :func:`load_reports` reads ``REPORTS_DIR/<recording stem>.json`` for every truth
  entry (``docs/format.md``, "Report"); a missing report maps to None (all its segments missed).
- :func:`result_to_dict`, :func:`render_text`, :func:`render_markdown` present an
  :class:`~cgi_infer.core.evaluate.EvaluationResult`.
- :func:`write_outputs` writes JSON (``.json``) or Markdown (``.md``) files atomically
  (temporary file in the same folder, then rename): a failed run leaves no partial file.

Every failure raises :class:`EvaluationInputError` / :class:`EvaluationOutputError` (both
:class:`~cgi_infer.io.errors.IoError`) with a one-line message naming the file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from cgi_infer import __version__
from cgi_infer.core.evaluate import (
    METRICS,
    EvalSegment,
    EvaluationDataError,
    EvaluationResult,
    Statistics,
    TruthEntry,
    parse_report,
    parse_truth,
)
from cgi_infer.errors import describe
from cgi_infer.io.atomic import write_text_atomic
from cgi_infer.io.errors import IoError, OutputError
from cgi_infer.io.formats import EVAL_OUTPUT_SUFFIXES

#: Output formats by file suffix.
OUTPUT_SUFFIXES = EVAL_OUTPUT_SUFFIXES

#: Version of the JSON output's structure.
EVAL_SCHEMA_VERSION = 1


class EvaluationInputError(IoError):
    """A truth file, report file or reports folder cannot be read or is malformed."""


class EvaluationOutputError(OutputError):
    """An evaluation output file cannot be written."""


# --------------------------------------------------------------------------- reading


def read_json(path: Path) -> Any:
    """The parsed JSON document of ``path``.

    Raises:
        EvaluationInputError: missing/unreadable file, not UTF-8, or invalid JSON.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise EvaluationInputError(f"{path}: no such file") from err
    except IsADirectoryError as err:
        raise EvaluationInputError(f"{path}: is a directory, expected a JSON file") from err
    except UnicodeDecodeError as err:
        raise EvaluationInputError(f"{path}: not UTF-8 text") from err
    except OSError as err:
        raise EvaluationInputError(f"{path}: cannot read ({err.strerror or err})") from err
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        msg = f"{path}: invalid JSON at line {err.lineno} column {err.colno}: {err.msg}"
        raise EvaluationInputError(msg) from err


def load_truth(path: Path) -> list[TruthEntry]:
    """Read and parse a truth file.

    Raises:
        EvaluationInputError: unreadable, invalid JSON, or wrong structure (the message
            names the file and the key path).
    """
    data = read_json(path)
    try:
        return parse_truth(data)
    except EvaluationDataError as err:
        raise EvaluationInputError(f"{path}: {describe(err)}") from err


def report_path(reports_dir: Path, entry: TruthEntry) -> Path:
    """Where the report of a truth entry is expected: ``reports_dir/<stem>.json``."""
    return reports_dir / f"{entry.stem}.json"


def report_starts(reports_dir: Path, truth: Sequence[TruthEntry]) -> dict[str, float]:
    """Truth file -> the ``recording_start`` (s) its report states (reports without one,
    or absent, are left out): the tables show times from each recording's start."""
    out: dict[str, float] = {}
    for entry in truth:
        path = report_path(reports_dir, entry)
        if path.is_file():
            data = read_json(path)
            start = data.get("recording_start") if isinstance(data, dict) else None
            if isinstance(start, int | float) and math.isfinite(start):
                out[entry.file] = float(start)
    return out


def load_reports(reports_dir: Path, truth: Sequence[TruthEntry]
                 ) -> dict[str, list[EvalSegment] | None]:
    """Reported segments by recording stem, None where the report file is absent.

    Only the reports of truth entries are read; other files in the folder are ignored.

    Raises:
        EvaluationInputError: ``reports_dir`` is not a folder, or a report present is
            unreadable, invalid JSON or malformed (the message names the report file).
    """
    if not reports_dir.exists():
        raise EvaluationInputError(f"{reports_dir}: no such directory")
    if not reports_dir.is_dir():
        raise EvaluationInputError(f"{reports_dir}: not a directory")
    reports: dict[str, list[EvalSegment] | None] = {}
    for entry in truth:
        path = report_path(reports_dir, entry)
        if not path.exists():
            reports[entry.stem] = None
            continue
        data = read_json(path)
        try:
            reports[entry.stem] = parse_report(data)
        except EvaluationDataError as err:
            raise EvaluationInputError(f"{path}: {describe(err)}") from err
    return reports


# --------------------------------------------------------------------------- JSON


def _stats(stats: Statistics | None) -> dict[str, Any] | None:
    if stats is None:
        return None
    return {
        "n": stats.n,
        "mean": stats.mean,
        "sd": stats.sd,
        "min": stats.min,
        "median": stats.median,
        "max": stats.max,
    }


def result_to_dict(
    result: EvaluationResult, truth_path: str | None = None, reports_dir: str | None = None
) -> dict[str, Any]:
    """The JSON document of an evaluation (plain dicts/lists/floats; None = null).

    Units: times and boundary errors in seconds, distances in mm, angles in degrees,
    ``fit_error`` statistics in metres (as in the reports). ``sd`` is the sample
    standard deviation (N-1), null for a single value.
    """
    seg = result.segmentation
    return {
        "schema_version": EVAL_SCHEMA_VERSION,
        "generated_by": f"cgi {__version__}",
        "truth": truth_path,
        "reports_dir": reports_dir,
        "min_iou": result.min_iou,
        "files": list(result.files),
        "missing_reports": list(result.missing_reports),
        "overall": {
            "n_truth": result.n_truth,
            "n_found": seg.found,
            "n_correct": result.n_correct,
            "accuracy": result.accuracy,
            "accuracy_found": result.accuracy_found,
        },
        "per_type": {
            t.type: {
                "n_truth": t.n_truth,
                "n_found": t.n_found,
                "n_correct": t.n_correct,
                "accuracy": t.accuracy,
                "accuracy_found": t.accuracy_found,
                "errors": {m: _stats(s) for m, s in t.errors.items()},
                "fit_error": _stats(t.fit_error),
            }
            for t in result.per_type
        },
        "confusion": {
            "rows": list(result.types),
            "columns": list(result.reported_types),
            "counts": {t: dict(row) for t, row in result.confusion.items()},
        },
        "segmentation": {
            "n_truth": seg.n_truth,
            "found": seg.found,
            "missed": seg.missed,
            "invented": seg.invented,
            "iou": _stats(seg.iou),
            "start_error_s": _stats(seg.start_error_s),
            "end_error_s": _stats(seg.end_error_s),
            "abs_start_error_s": _stats(seg.abs_start_error_s),
            "abs_end_error_s": _stats(seg.abs_end_error_s),
        },
        "calibration": [dict(row) for row in result.calibration],
        "segments": [
            {
                "file": r.file,
                "truth_index": r.truth_index,
                "report_index": r.report_index,
                "truth_type": r.truth_type,
                "reported_type": r.reported_type,
                "start": r.truth_start,
                "end": r.truth_end,
                "iou": r.iou,
                "start_error_s": r.start_error_s,
                "end_error_s": r.end_error_s,
                "correct": r.correct,
                "errors": dict(r.errors),
                "fit_error_mean": r.fit_error_mean,
                "confidence": r.confidence,
            }
            for r in result.segments
        ],
        "invented": [
            {
                "file": s.file,
                "report_index": s.report_index,
                "reported_type": s.reported_type,
                "start": s.start,
                "end": s.end,
            }
            for s in result.invented
        ],
    }


# --------------------------------------------------------------------------- tables


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100.0 * x:.1f}%"


def _num(x: float | None, fmt: str = ".3g") -> str:
    return "-" if x is None else format(x, fmt)


def _is_numeric(cell: str) -> bool:
    if cell == "-":
        return True
    try:
        float(cell.removesuffix("%"))
    except ValueError:
        return False
    return True


def _right_aligned(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> list[bool]:
    """Numeric columns (every cell a number, a percentage or '-') align right."""
    return [
        i > 0 and bool(rows) and all(_is_numeric(r[i]) for r in rows) for i in range(len(headers))
    ]


def _plain_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    right = _right_aligned(headers, rows)

    def line(cells: Sequence[str]) -> str:
        padded = [
            c.rjust(w) if r else c.ljust(w) for c, w, r in zip(cells, widths, right, strict=True)
        ]
        return "  ".join(padded).rstrip()

    return [line(headers), "  ".join("-" * w for w in widths), *(line(r) for r in rows)]


def _md_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    def esc(c: str) -> str:
        return c.replace("|", "\\|")

    align = ["---:" if r else ":---" for r in _right_aligned(headers, rows)]
    out = ["| " + " | ".join(esc(h) for h in headers) + " |"]
    out.append("|" + "|".join(align) + "|")
    out.extend("| " + " | ".join(esc(c) for c in r) + " |" for r in rows)
    return out


def _sections(result: EvaluationResult, starts: Mapping[str, float] | None = None
              ) -> list[tuple[str, list[str], list[list[str]]]]:
    """(title, headers, rows) of every table, shared by the text and Markdown output;
    times in s from each recording's start where ``starts`` (truth file -> stamp of its
    first sample, s) knows it."""
    t0 = dict(starts or {})
    sections: list[tuple[str, list[str], list[list[str]]]] = []
    seg = result.segmentation

    rows = [
        [t.type, str(t.n_truth), str(t.n_found), str(t.n_correct), _pct(t.accuracy),
         _pct(t.accuracy_found)]
        for t in result.per_type
    ]  # fmt: skip
    rows.append(
        ["overall", str(result.n_truth), str(seg.found), str(result.n_correct),
         _pct(result.accuracy), _pct(result.accuracy_found)]
    )  # fmt: skip
    sections.append(
        (
            "Classification (accuracy over all truth segments; 'of found' over matched ones)",
            ["type", "truth", "found", "correct", "accuracy", "of found"],
            rows,
        )
    )

    columns = list(result.reported_types)
    sections.append(
        (
            "Confusion matrix (rows: truth type, columns: reported type)",
            ["truth \\ reported", *columns],
            [[t, *(str(result.confusion[t][c]) for c in columns)] for t in result.types],
        )
    )

    seg_rows = [
        ["segments", f"truth {seg.n_truth}", f"found {seg.found}", f"missed {seg.missed}",
         f"invented {seg.invented}"],
    ]  # fmt: skip
    for label, stats in (
        ("IoU", seg.iou),
        ("start error (s)", seg.start_error_s),
        ("end error (s)", seg.end_error_s),
        ("|start error| (s)", seg.abs_start_error_s),
        ("|end error| (s)", seg.abs_end_error_s),
    ):
        if stats is not None:
            seg_rows.append(
                [label, f"mean {stats.mean:.3g}", f"min {stats.min:.3g}",
                 f"median {stats.median:.3g}", f"max {stats.max:.3g}"]
            )  # fmt: skip
    sections.append(
        (
            f"Segmentation (match: temporal IoU >= {result.min_iou:g})",
            ["", "", "", "", ""],
            seg_rows,
        )
    )

    geo_rows = [
        [t.type, metric, str(s.n), _num(s.mean), _num(s.median), _num(s.max)]
        for t in result.per_type
        for metric in METRICS
        if (s := t.errors.get(metric)) is not None
    ]
    if geo_rows:
        sections.append(
            (
                "Geometric errors of correctly classified segments (deg / mm, axes up to sign)",
                ["type", "metric", "n", "mean", "median", "max"],
                geo_rows,
            )
        )

    fit_rows = [
        [t.type, str(f.n), _num(f.mean), _num(f.sd), _num(f.min), _num(f.max)]
        for t in result.per_type
        if (f := t.fit_error) is not None
    ]
    if fit_rows:
        sections.append(
            (
                "Fit error (m) of correctly classified segments (paper Table 1)",
                ["type", "n", "mean", "s.d.", "min", "max"],
                fit_rows,
            )
        )

    problems = [
        [r.file, str(r.truth_index), f"{r.truth_start - t0.get(r.file, 0.0):.3f}",
         f"{r.truth_end - t0.get(r.file, 0.0):.3f}", r.truth_type, r.reported_type]
        for r in result.segments
        if not r.correct
    ]  # fmt: skip
    problems += [
        [s.file, f"report {s.report_index}", f"{s.start - t0.get(s.file, 0.0):.3f}",
         f"{s.end - t0.get(s.file, 0.0):.3f}", "invented", s.reported_type]
        for s in result.invented
    ]  # fmt: skip
    if result.calibration:
        sections.append(
            (
                "Calibration (matched segments: accuracy against stated confidence)",
                ["stated", "count", "mean stated", "accuracy"],
                [[str(row["bin"]), str(row["count"]), _num(row["stated"], ".3f"),
                  _pct(row["accuracy"])] for row in result.calibration],
            )
        )
    if problems:
        sections.append(
            (
                "Missed, misclassified and invented segments" + (
                    " (times in s from each recording's start)" if t0 else ""),
                ["file", "segment", "start (s)", "end (s)", "truth", "reported"],
                problems,
            )
        )
    return sections


def _header_lines(
    result: EvaluationResult, truth_path: str | None, reports_dir: str | None
) -> list[str]:
    lines = []
    if truth_path is not None or reports_dir is not None:
        lines.append(f"truth: {truth_path}   reports: {reports_dir}")
    lines.append(
        f"{len(result.files)} recordings, {result.n_truth} truth segments, "
        f"overall accuracy {_pct(result.accuracy)}"
    )
    lines.extend(f"missing report: {f} (all its segments missed)" for f in result.missing_reports)
    return lines


def render_text(
    result: EvaluationResult, truth_path: str | None = None, reports_dir: str | None = None,
    starts: Mapping[str, float] | None = None,
) -> str:
    """A readable plain-text summary (the stdout of ``cgi eval``; ``starts``: see
    :func:`report_starts`)."""
    lines = _header_lines(result, truth_path, reports_dir)
    for title, headers, rows in _sections(result, starts):
        lines += ["", title]
        if any(headers):
            lines += _plain_table(headers, rows)
        else:
            lines += ["  ".join(r).rstrip() for r in rows]
    return "\n".join(lines) + "\n"


def render_markdown(
    result: EvaluationResult, truth_path: str | None = None, reports_dir: str | None = None,
    starts: Mapping[str, float] | None = None,
) -> str:
    """The summary as a Markdown document (GitHub tables)."""
    lines = ["# cgi eval", ""]
    lines += [f"- {line}" for line in _header_lines(result, truth_path, reports_dir)]
    for title, headers, rows in _sections(result, starts):
        lines += ["", f"## {title}", ""]
        if any(headers):
            lines += _md_table(headers, rows)
        else:
            lines += [f"- {' '.join(r)}" for r in rows]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- writing


def output_format(path: Path) -> str:
    """``"json"`` or ``"markdown"`` from the suffix of ``path``.

    Raises:
        EvaluationOutputError: unsupported suffix.
    """
    fmt = OUTPUT_SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        known = ", ".join(OUTPUT_SUFFIXES)
        raise EvaluationOutputError(f"{path}: unsupported output suffix (use {known})")
    return fmt


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`cgi_infer.io.atomic.write_text_atomic`)."""
    write_text_atomic(path, text, EvaluationOutputError)


def write_outputs(
    result: EvaluationResult,
    paths: Sequence[Path],
    truth_path: str | None = None,
    reports_dir: str | None = None,
    starts: Mapping[str, float] | None = None,
) -> None:
    """Write the result to each path, JSON or Markdown by suffix, each atomically.

    All documents are rendered (and every suffix checked) before the first file is
    written.

    Raises:
        EvaluationOutputError: unsupported suffix or a file cannot be written.
    """
    renderers: Mapping[str, Callable[[], str]] = {
        "json": lambda: (
            json.dumps(result_to_dict(result, truth_path, reports_dir), indent=2, allow_nan=False)
            + "\n"
        ),
        "markdown": lambda: render_markdown(result, truth_path, reports_dir, starts),
    }
    documents = [(path, renderers[output_format(path)]()) for path in paths]
    for path, text in documents:
        write_atomic(path, text)
