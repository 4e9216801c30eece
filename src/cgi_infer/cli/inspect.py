"""``cgi inspect RECORDING [--json] [--config FILE] [--format FMT]``.

Describes a recording: per topic its type, message count, rate (Hz, from the header
stamps), duration, largest stamp gap and the number of gaps longer than 3x the median
period; the recording's start / duration span the topics with two or more messages
(a latched ``/tf_static`` may be stamped on another clock); with ``--config`` also which
of the config's topics the recording lacks (the description is printed, then exit 1 with
one error line naming them).
A human table goes to stdout, or JSON with ``--json``. Times in seconds.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from cgi_infer.cli.app import app
from cgi_infer.errors import CgiError

if TYPE_CHECKING:  # the readers (numpy) are imported when a command runs
    from cgi_infer.core.arrays import IntArray
    from cgi_infer.io.streams import TopicInfo


def stamp_stats(t_ns: IntArray) -> dict[str, Any]:
    """Rate, duration and gaps of one topic's stamps (sorted first); seconds / Hz."""
    import numpy as np

    t = np.sort(np.asarray(t_ns, dtype=np.int64))
    out: dict[str, Any] = {"start": None, "end": None, "duration": 0.0, "rate_hz": None,
                           "max_gap": None, "gaps_over_3x_median": 0}
    if t.shape[0] == 0:
        return out
    out["start"] = int(t[0]) * 1e-9
    out["end"] = int(t[-1]) * 1e-9
    out["duration"] = float(t[-1] - t[0]) * 1e-9
    if t.shape[0] >= 2:
        dt = np.diff(t)
        if t[-1] > t[0]:
            out["rate_hz"] = (t.shape[0] - 1) / out["duration"]
        out["max_gap"] = float(dt.max()) * 1e-9
        med = float(np.median(dt))
        out["gaps_over_3x_median"] = int(np.count_nonzero(dt > 3.0 * med)) if med > 0 else 0
    return out


def _topic_stamps(reader: Any, topics: dict[str, TopicInfo], warnings: list[str]
                  ) -> dict[str, IntArray]:
    from cgi_infer.io.readers._base import MessageReader
    from cgi_infer.io.readers._decode import POSE_TYPES, WRENCH_TYPES, normalize_msgtype
    from cgi_infer.io.streams import PoseSource

    if isinstance(reader, MessageReader):  # header stamps batch by batch, no payloads kept
        stamps, warn = reader.stamps(list(topics))
        warnings += warn
        return stamps
    out: dict[str, IntArray] = {}
    for topic, info in topics.items():
        kind = normalize_msgtype(info.msgtype)
        if kind in WRENCH_TYPES:
            out[topic] = reader.read([], [topic]).wrenches[topic].t_ns
        elif kind in POSE_TYPES:
            out[topic] = reader.read([PoseSource(topic)], []).poses[topic].t_ns
        else:  # the wide CSV: one table
            out[topic] = next(iter(reader.read([], []).poses.values())).t_ns
    return out


def describe(path: Path, format: str | None = None, config: Path | None = None
             ) -> dict[str, Any]:
    """What ``cgi inspect`` reports, as a JSON-ready dict."""
    import numpy as np

    from cgi_infer.io.readers import open_recording

    reader = open_recording(path, format)
    topics = reader.topics()
    warnings: list[str] = []
    stamps = _topic_stamps(reader, topics, warnings)
    rows = []
    spans: list[tuple[int, int]] = []
    for topic, info in topics.items():
        t = stamps.get(topic, np.zeros(0, np.int64))
        rows.append({"topic": topic, "type": info.msgtype, "count": info.count,
                     **stamp_stats(t)})
        if t.shape[0] >= 2:  # latched single messages (/tf_static) may use another clock
            spans.append((int(t.min()), int(t.max())))
    lo = min(a for a, _ in spans) if spans else None
    hi = max(b for _, b in spans) if spans else None
    out: dict[str, Any] = {
        "recording": str(path),
        "format": reader.format,
        "start": None if lo is None else lo * 1e-9,
        "end": None if hi is None else hi * 1e-9,
        "duration": 0.0 if lo is None or hi is None else (hi - lo) * 1e-9,
        "topics": rows,
        "warnings": warnings,
    }
    if config is not None:
        from cgi_infer.io.config import load_config

        cfg = load_config(config)
        wanted = [cfg.object_pose.topic]
        for s in cfg.sensors:
            wanted.append(s.wrench_topic)
            if s.body_pose is not None:
                wanted.append(s.body_pose.topic)
        wanted = list(dict.fromkeys(wanted))
        out["config"] = str(config)
        # A wide CSV holds synchronised object samples: the config topics are unused.
        out["missing_topics"] = [] if reader.format == "csv" else [
            t for t in wanted if t not in topics]
    return out


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def render_table(desc: dict[str, Any]) -> str:
    """The human table of :func:`describe`'s result."""
    lines = [
        f"recording: {desc['recording']}  (format {desc['format']})",
        f"start {_fmt(desc['start'], '.3f')} s, duration {_fmt(desc['duration'], '.3f')} s, "
        f"{len(desc['topics'])} topic(s)",
    ]
    rows = desc["topics"]
    tw = max([len("topic"), *(len(r["topic"]) for r in rows)])
    yw = max([len("type"), *(len(r["type"]) for r in rows)])
    lines.append(f"{'topic':<{tw}}  {'type':<{yw}}  {'count':>8}  {'rate Hz':>9}  "
                 f"{'duration s':>10}  {'max gap s':>9}  {'gaps>3x':>7}")
    for r in rows:
        lines.append(
            f"{r['topic']:<{tw}}  {r['type']:<{yw}}  {r['count']:>8d}  "
            f"{_fmt(r['rate_hz'], '.2f'):>9}  {_fmt(r['duration'], '.3f'):>10}  "
            f"{_fmt(r['max_gap'], '.4f'):>9}  {r['gaps_over_3x_median']:>7d}"
        )
    lines += [f"warning: {w}" for w in desc.get("warnings", [])]
    if "missing_topics" in desc:
        missing = desc["missing_topics"]
        lines.append(f"config {desc['config']}: "
                     + ("all topics present" if not missing
                        else "missing topic(s): " + ", ".join(missing)))
    return "\n".join(lines)


@app.command("inspect")
def inspect_command(
    recording: Annotated[Path, typer.Argument(
        help="MCAP, .bag, ROS 2 bag directory or CSV.", metavar="RECORDING")],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")
                       ] = False,
    config: Annotated[Path | None, typer.Option(
        "--config", help="Report the config's topics missing from the recording.")] = None,
    format: Annotated[str | None, typer.Option(
        "--format", help="Force the input format (mcap, ros1bag, ros2bag, csv, csv-topics).")
    ] = None,
) -> None:
    """Streams, types, counts, rates, duration and gaps of a recording."""
    desc = describe(recording, format, config)
    typer.echo(json.dumps(desc, indent=2) if as_json else render_table(desc))
    missing = desc.get("missing_topics")
    if missing:  # the description is printed; the recording does not fit the config
        raise CgiError(f"{recording}: lacks topic(s) of the config {config}: "
                       + ", ".join(missing))
