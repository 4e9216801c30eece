"""``cgi annotate RECORDING --report REPORT --out OUT.mcap``: the recording with its
report's constraints as Foxglove scene channels (:mod:`cgi_infer.io.annotate`).

The Foxglove schemas are optional (``pip install 'cgi-infer[foxglove]'``); without them
the command prints the install hint and exits 1.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from cgi_infer.cli.app import app
from cgi_infer.cli.options import ConfigOption, ToolOption
from cgi_infer.errors import one_line


@app.command("annotate")
def annotate_command(
    recording: Annotated[Path, typer.Argument(help="The MCAP recording the report was made from.")],
    report: Annotated[Path, typer.Option("--report", "-r", help="Its report (JSON/YAML, from cgi infer or cgi batch).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="The annotated MCAP to write (.mcap; its folder must exist; not the recording).")],
    config: ConfigOption = None,
    tool: ToolOption = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Nothing on stderr but errors.")] = False,
) -> None:
    """Write the recording plus Foxglove channels showing the report's constraints over the
    motion: /cgi/scene (foxglove.SceneUpdate, one per segment: axis arrow, plane disc,
    fixed-point sphere, body point, label), /cgi/object_frame (foxglove.FrameTransform
    world -> cgi/object) and /cgi/segments (foxglove.Event: type, confidence, fit error).
    The recording's own channels are copied unchanged. Open OUT in Foxglove."""
    if out.suffix.lower() != ".mcap":
        raise typer.BadParameter(f"{out}: use a .mcap file", param_hint="--out")

    from cgi_infer.io.annotate import annotate_recording

    result = annotate_recording(recording, report, out, config=config, tool=tool)
    if not quiet:
        how = "data copied unchanged" if result.spliced else "rewritten record by record"
        print(one_line(
            f"cgi: wrote {out} ({how}; {result.n_segments} segment(s) on "
            f"{', '.join(result.topics)}; world frame {result.world_frame!r})"), file=sys.stderr)
