"""Reading and writing reports: JSON or YAML by suffix (written atomically), and the human
summary table."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from cgi_infer.errors import describe, show
from cgi_infer.io.atomic import write_text_atomic
from cgi_infer.io.errors import IoError, OutputError, RecordingError
from cgi_infer.io.formats import REPORT_FORMATS
from cgi_infer.report import Report


class ReportFileError(IoError):
    """A report file cannot be read or is not a cgi report."""


def read_report(path: Path) -> Report:
    """The report at ``path`` (JSON, or YAML for ``.yaml``/``.yml``);
    :class:`ReportFileError`, naming the file, if it cannot be read or is not a report."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ReportFileError(f"{show(path)}: cannot read report ({describe(err)})") from err
    try:
        if path.suffix.lower() in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text)
        else:
            import json

            data = json.loads(text)
    except Exception as err:  # json's ValueError; yaml.YAMLError is not a ValueError
        raise ReportFileError(f"{show(path)}: not a valid report file ({describe(err)})") from err
    if not isinstance(data, dict):
        raise ReportFileError(f"{show(path)}: not a cgi report (expected a mapping)")
    try:
        return Report.from_dict(data)
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise ReportFileError(
            f"{show(path)}: not a cgi report (bad or missing key {describe(err)})") from err


def report_format(path: Path, explicit: str | None = None) -> str:
    """``"json"`` or ``"yaml"``: ``explicit`` if given, else from the suffix of ``path``."""
    if explicit is not None:
        if explicit not in ("json", "yaml"):
            raise OutputError(f"unknown report format {explicit!r} (use json or yaml)")
        return explicit
    fmt = REPORT_FORMATS.get(Path(path).suffix.lower())
    if fmt is None:
        raise OutputError(f"{path}: unknown report suffix (use .json, .yaml or .yml)")
    return fmt


def _non_finite(value: Any, where: str) -> str | None:
    """The key path of the first infinite number in a report document, or None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else where
    if isinstance(value, dict):
        for k, v in value.items():
            found = _non_finite(v, f"{where}.{k}" if where else str(k))
            if found is not None:
                return found
    elif isinstance(value, list):
        for i, v in enumerate(value):
            found = _non_finite(v, f"{where}[{i}]")
            if found is not None:
                return found
    return None


def check_finite(report: Report) -> None:
    """Raise :class:`RecordingError` when the report holds an infinite number (from
    absurd input such as a force of 1e308): neither JSON nor a sane YAML report can
    carry it, and it would mean nothing."""
    where = _non_finite(report.to_dict(), "")
    if where is not None:
        raise RecordingError(
            f"{show(report.recording)}: the report would hold an infinite number "
            f"({show(where)}): the recording holds values too large to compute with "
            "(e.g. 1e308); no report written")


def render_report(report: Report, fmt: str) -> str:
    """The report as JSON or YAML text (see :func:`check_finite`)."""
    check_finite(report)
    return report.to_json() if fmt == "json" else report.to_yaml()


def write_report(report: Report, path: Path, fmt: str | None = None) -> None:
    """Write ``report`` to ``path`` (temporary file, then rename: never a partial file)."""
    write_text_atomic(Path(path), render_report(report, report_format(path, fmt)))


def _fmt_vec(values: object) -> str:
    if isinstance(values, list):
        return "[" + ", ".join(f"{float(v):.4f}" for v in values) + "]"
    if isinstance(values, float | int):
        return f"{float(values):.4f}"
    return str(values)


def summary_table(report: Report) -> str:
    """A few lines a person reads on stderr: one line per segment, then its geometry.
    Times are seconds from the recording's first sample (``recording_start``, stated in
    the header; the JSON keeps the absolute stamps)."""
    t0 = report.recording_start or 0.0
    lines = [
        f"{report.recording}: {len(report.segments)} segment(s), "
        f"selection {report.selection}, config {report.config}"
        + (f"; times in s from its start, {t0:.3f} s" if report.recording_start else "")
    ]
    if report.segments:
        lines.append(
            f"  {'#':>2}  {'start (s)':>10}  {'end (s)':>10}  {'samples':>7}  "
            f"{'constraint':<20} {'votes':>6}  {'conf.':>5}  fit error mean (mm)"
        )
    for i, seg in enumerate(report.segments):
        votes = seg.votes.get(seg.constraint, 0)
        fit = "-" if seg.fit_error is None else f"{seg.fit_error['mean'] * 1e3:.3f}"
        conf = seg.details.get("confidence")
        stated = "-" if not conf else f"{conf['probability']:.2f}"
        lines.append(
            f"  {i:>2}  {seg.start - t0:>10.3f}  {seg.end - t0:>10.3f}  {seg.n_samples:>7}  "
            f"{seg.constraint:<20} {votes:>6}  {stated:>5}  {fit}"
        )
        if conf and conf.get("ambiguous"):
            lines.append(f"        ambiguous: the runner-up {conf['runner_up']} is close")
        params = {} if seg.parameters is None else seg.parameters.to_report()
        for key, value in params.items():
            lines.append(f"        {key}: {_fmt_vec(value)}")
    for warning in report.warnings:
        lines.append(f"  warning: {warning}")
    return "\n".join(lines)
