"""``cgi simulate``: synthetic demonstrations with their configs and a truth file."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cgi_infer.cli.app import app
from cgi_infer.cli.choices import CONSTRAINT_TYPES, RECORDING_FORMATS, SIM_TOOLS
from cgi_infer.core.constraint_types import PAPER_CONSTRAINT_TYPES
from cgi_infer.errors import describe
from cgi_infer.io.atomic import write_text_atomic
from cgi_infer.io.errors import OutputError
from cgi_infer.io.files import make_output_dir

if TYPE_CHECKING:  # the simulator (numpy, scipy) is imported when the command runs
    from cgi_infer.core.sim import NoiseModel

#: Aliases of the simulated tools (``cgi_infer.io.config.BUILTIN_CONFIGS``).
_TOOL_ALIASES = {"tongs": "instrumented_tongs", "sabre": "constraint_sabre"}


def _scaled_noise(scale: float) -> NoiseModel:
    from cgi_infer.core.sim import NoiseModel

    base = NoiseModel()
    return NoiseModel(*(scale * getattr(base, f) for f in base.__dataclass_fields__))


def read_truth(path: Path) -> list[dict[str, object]]:
    """The entries of an existing truth file (none when there is no file)."""
    existing: list[dict[str, object]] = []
    if path.is_file():
        try:
            existing = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise OutputError(f"{path}: existing truth file is not valid JSON ({describe(err)})") from err
        if not isinstance(existing, list):
            raise OutputError(f"{path}: existing truth file is not a list")
    return existing


def merge_truth(
    path: Path, existing: list[dict[str, object]], entries: list[dict[str, object]]
) -> None:
    """Write ``existing`` truth entries plus ``entries`` (which replace those of the same file)."""
    new_files = {e["file"] for e in entries}
    merged = [e for e in existing if e.get("file") not in new_files] + entries
    write_text_atomic(path, json.dumps(merged, indent=2) + "\n")


@app.command("simulate")
def simulate_command(
    out: Annotated[
        Path,
        typer.Option(
            "--out", "-o", help="Folder for the recordings, their configs and truth.json."
        ),
    ],
    types: Annotated[
        list[str] | None,
        typer.Option(
            "--type",
            "-t",
            help="Constraint type of an interaction; repeat for a sequence in one recording (default: the paper's six; point_on_line, screw, free and rigid only when named; free: a carry through the air, rigid: the object pressed against a fixture). With --session: the types cycled through.",
        ),
    ] = None,
    tool: Annotated[
        str, typer.Option("--tool", help="instrumented_tongs (tongs) or constraint_sabre (sabre).")
    ] = "instrumented_tongs",
    fmt: Annotated[
        list[str] | None,
        typer.Option(
            "--format",
            "-f",
            help=f"Recording format, repeatable: {', '.join(RECORDING_FORMATS)}; with several, stems get a _<format> suffix.",
        ),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the first recording.")] = 0,
    count: Annotated[
        int,
        typer.Option(
            "--count", "-n", min=1, help="Number of recordings (seeds seed, seed+1, ...)."
        ),
    ] = 1,
    name: Annotated[
        str,
        typer.Option(
            "--name", help="Stem of the recordings (a _<seed> suffix is added when --count > 1)."
        ),
    ] = "demo",
    noise_scale: Annotated[
        float,
        typer.Option(
            "--noise-scale", min=0.0, help="Multiply every default noise level (0 = noise-free)."
        ),
    ] = 1.0,
    gentle: Annotated[
        bool,
        typer.Option(
            "--gentle",
            help="Short (1.5 s) interactions with small forces (with --session: small forces only).",
        ),
    ] = False,
    rate_hz: Annotated[float, typer.Option("--rate", help="Mocap rate (Hz).")] = 120.0,
    ft_rate_hz: Annotated[
        float, typer.Option("--ft-rate", help="Force/torque sensor rate (Hz).")
    ] = 1000.0,
    truth: Annotated[
        Path | None,
        typer.Option("--truth", help="Truth file to write or update (default: OUT/truth.json)."),
    ] = None,
    session: Annotated[
        float | None,
        typer.Option(
            "--session",
            metavar="SECONDS",
            min=1.0,
            help="Write a recording session of about SECONDS instead: interactions of 1.5-4 s cycling through the --type list in random order, with releases of 0.5-3 s between them (tongs: open, arms moving freely, no carry; sabre: free-space transits); untared, drifting sensors; object inertia in the wrench.",
        ),
    ] = None,
    interactions: Annotated[
        int | None,
        typer.Option(
            "--interactions",
            metavar="N",
            min=1,
            help="Number of interactions of a --session (default: 0.15 per second, 90 for 600 s).",
        ),
    ] = None,
    chain: Annotated[
        bool,
        typer.Option(
            "--chain",
            help="Chain the --type interactions back to back without letting go: no release or free space between them, each constraint placed through the pose where the last one stopped (truth: one segment each).",
        ),
    ] = False,
    dropouts: Annotated[
        float,
        typer.Option(
            "--dropouts",
            metavar="HZ",
            min=0.0,
            help="Random mocap dropouts per second (up to 30 ms each) in every pose stream.",
        ),
    ] = 0.0,
) -> None:
    """Write simulated demonstrations with their configs and a truth file (docs/format.md)."""
    tool_name = _TOOL_ALIASES.get(tool, tool)
    if tool_name not in SIM_TOOLS:
        raise typer.BadParameter(
            f"--tool {tool!r}: use one of {', '.join(SIM_TOOLS)} (or tongs, sabre)"
        )
    kinds = list(types) if types else list(PAPER_CONSTRAINT_TYPES)
    for t in kinds:
        if t not in CONSTRAINT_TYPES:
            raise typer.BadParameter(f"--type {t!r}: use one of {', '.join(CONSTRAINT_TYPES)}")
    if interactions is not None and session is None:
        raise typer.BadParameter("--interactions needs --session")
    if chain and session is not None:
        raise typer.BadParameter("--chain: not with --session (a session releases between "
                                 "its interactions)")
    formats = list(fmt) if fmt else ["mcap"]
    for f in formats:
        if f not in RECORDING_FORMATS:
            raise typer.BadParameter(f"--format {f!r}: use one of {', '.join(RECORDING_FORMATS)}")
    if out.exists() and not out.is_dir():
        make_output_dir(out)  # the error: a file, not a folder
    truth_path = truth if truth is not None else out / "truth.json"
    existing = read_truth(truth_path)  # a bad truth file fails before anything is written
    make_output_dir(out)

    import numpy as np

    from cgi_infer.core.sim import SimulationOptions
    from cgi_infer.core.sim.demonstration import simulate_demonstration, simulate_session
    from cgi_infer.io.demonstrations import write_demonstration

    options = replace(SimulationOptions(), rate_hz=rate_hz, noise=_scaled_noise(noise_scale))
    entries = []
    for k in range(count):
        s = seed + k
        if session is not None:
            demo = simulate_session(
                np.random.default_rng(s),
                duration_s=session,
                n_interactions=(
                    interactions if interactions is not None else max(1, round(0.15 * session))
                ),
                tool=tool_name,
                rate_hz=rate_hz,
                ft_rate_hz=ft_rate_hz,
                options=options,
                types=kinds,
                gentle=gentle,
                dropout_rate_hz=dropouts,
            )
        else:
            demo = simulate_demonstration(
                kinds,
                np.random.default_rng(s),
                tool=tool_name,
                options=options,
                ft_rate_hz=ft_rate_hz,
                gentle=gentle,
                dropout_rate_hz=dropouts,
                chain=chain,
            )
        stem = name if count == 1 else f"{name}_{s}"
        for f in formats:
            # Several formats: one stem each (demo_mcap.mcap, demo_ros1bag.bag, ...), so
            # `cgi batch` on the folder writes one report per recording.
            fstem = stem if len(formats) == 1 else f"{stem}_{f.replace('-', '_')}"
            path = write_demonstration(demo, out, fstem, f)
            entries.append(
                demo.truth_entry(path.name, f"{path.stem if path.suffix else path.name}.yaml")
            )
            print(f"cgi: wrote {path}", file=sys.stderr)
    merge_truth(truth_path, existing, entries)
    print(f"cgi: wrote {truth_path}", file=sys.stderr)
