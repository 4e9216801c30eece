"""Command-line options several commands share (one definition, one help text)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

ConfigOption = Annotated[
    Path | None,
    typer.Option(
        "--config",
        "-c",
        help="Tool config YAML (default: <stem>.yaml beside the recording, else the tongs config).",
    ),
]
ToolOption = Annotated[
    str | None,
    typer.Option(
        "--tool",
        help="Built-in tool config by name (instrumented_tongs/tongs, constraint_sabre/sabre) or a YAML path.",
    ),
]
