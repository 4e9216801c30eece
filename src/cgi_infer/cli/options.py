"""Command-line options several commands share (one definition, one help text)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from cgi_infer.io.loading import LoadedRecording

RecordingArgument = Annotated[
    Path, typer.Argument(help="MCAP file, ROS 1 .bag, ROS 2 bag directory or CSV.")
]
ConfigOption = Annotated[
    Path | None,
    typer.Option(
        "--config",
        "-c",
        help="Tool config YAML (default: <stem>.yaml beside the recording, else the built-in wide_csv config for a wide CSV and the tongs config for other formats).",
    ),
]
ToolOption = Annotated[
    str | None,
    typer.Option(
        "--tool",
        help="Built-in tool config by name (instrumented_tongs/tongs, constraint_sabre/sabre, wide_csv) or a YAML path.",
    ),
]


def out_format(out: Path, suffixes: dict[str, str], explicit: str | None = None) -> str:
    """The format of an ``--out FILE``: by its suffix (a key of ``suffixes``), or
    ``explicit`` (``--format``) for a file without one of those suffixes. A usage error
    (exit 2) when the suffix is unknown and no ``--format`` is given, or when the suffix
    and ``--format`` disagree (``r.json --format yaml``)."""
    fmt = suffixes.get(out.suffix.lower())
    if fmt is None:
        if explicit is not None:
            return explicit
        known = ", ".join(suffixes)
        raise typer.BadParameter(f"{out}: unsupported output suffix (use {known})",
                                 param_hint="--out")
    if explicit is not None and explicit != fmt:
        raise typer.BadParameter(f"{out}: the suffix says {fmt}, --format says {explicit}; "
                                 "drop --format or change the suffix", param_hint="--out")
    return fmt


def config_note(loaded: LoadedRecording, chosen: bool) -> str:
    """Which config a command uses, for its stderr note; for the built-in wide CSV config
    that the command picked itself (``chosen`` False: no --config / --tool), also why and
    what it does with this CSV."""
    source = loaded.config.source
    if source == "default:wide_csv" and not chosen:
        wrench = ("its wrench columns are the object wrench" if loaded.samples.has_wrench
                  else "no wrench columns: kinematics only")
        return f"{source} (a wide CSV without <stem>.yaml, --config or --tool; {wrench})"
    return source
