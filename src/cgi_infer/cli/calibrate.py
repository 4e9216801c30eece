"""``cgi calibrate RECORDING``: the recording's own noise, as a config snippet.

Prints (stdout) a YAML snippet (comments: the estimated white noise of the mocap position and
orientation and of the object force and moment, ``cgi_infer.core.noise``) with the
position threshold each constraint type would get with ``thresholds: auto`` for a
criterion point at the body origin and at ``--lever`` (body-point models). Force and
moment thresholds are the config's (``auto`` keeps them). Paste ``thresholds: auto`` to
have them derived per recording, or the printed numbers to fix them.
"""

from __future__ import annotations

from typing import Annotated

import typer

from cgi_infer.cli.app import app
from cgi_infer.cli.options import ConfigOption, RecordingArgument, ToolOption
from cgi_infer.errors import CgiError


@app.command("calibrate")
def calibrate_command(
    recording: RecordingArgument,
    config: ConfigOption = None,
    tool: ToolOption = None,
    lever: Annotated[
        float,
        typer.Option("--lever", min=0.0, help="Lever (m) of a body-point model's point "
                     "(ball joint, pen tip, collar) from the body origin."),
    ] = 0.1,
) -> None:
    """Estimate the recording's noise and print it, with derived thresholds, as YAML."""
    import numpy as np

    from cgi_infer.api import load
    from cgi_infer.core.models import MODELS
    from cgi_infer.core.noise import AUTO_FALSE_REJECTION, auto_position_threshold, estimate_noise

    loaded = load(recording, config, tool=tool)
    noise = estimate_noise(loaded.samples)
    if noise is None:
        raise CgiError(f"{recording}: too few valid samples ({len(loaded.samples)}) to "
                       "estimate the noise")
    opts = loaded.config.inference
    length = opts.moment_length_m if opts.moment_length_m is not None else 0.1
    lines = [
        f"# cgi calibrate {recording} ({noise.n_samples} samples, config "
        f"{loaded.config.source})",
        "# white noise per axis (third differences):",
        f"#   position {noise.position_m:.4g} m, orientation {noise.orientation_rad:.4g} rad,",
        f"#   force {'-' if noise.force_n is None else format(noise.force_n, '.4g')} N, "
        f"moment {'-' if noise.moment_nm is None else format(noise.moment_nm, '.4g')} N m",
        f"# position thresholds at a false rejection rate of {AUTO_FALSE_REJECTION:g} per "
        f"sample (body-point models at a {lever:g} m lever); force and moment: the config's.",
        "# thresholds: auto derives the position thresholds per segment and fitted model.",
        "thresholds:",
    ]
    for name, model in MODELS.items():
        alpha = np.zeros(model.n_params)
        if model.body_point_slice is not None:
            point = np.zeros(3)
            point[2] = lever
            alpha[model.body_point_slice] = point
        position = auto_position_threshold(model, alpha, noise, length,
                                           opts.kinematic_orientation)
        t = loaded.config.thresholds[name]
        lines.append(f"  {name}: {{position: {position:.3g}, force: {t.force:g}, "
                     f"moment: {t.moment:g}}}")
    typer.echo("\n".join(lines))
