"""``cgi calibrate RECORDING``: the recording's own noise, as a config snippet.

Prints (stdout) a YAML snippet (comments: the estimated white noise of the mocap position and
orientation and of the object force and moment, ``cgi_infer.core.noise``) with the
position threshold each constraint type would get with ``thresholds: auto`` for a
criterion point at the body origin and at ``--lever`` (body-point models), and the force
and moment thresholds ``auto`` derived on this recording: it is inferred with
``thresholds: auto`` (the config's options, joint friction unless the config is already
``auto``), and each type's per-sample thresholds are summarised by the median over the
segments of their medians. A type without a derived value (no segment, no wrenches, a
sensor that never rests) keeps the config's number, and the snippet says so. Paste
``thresholds: auto`` to have them derived per recording, or the printed numbers to fix
them.
"""

from __future__ import annotations

from typing import Annotated

import typer

from cgi_infer.cli.app import app
from cgi_infer.cli.options import ConfigOption, RecordingArgument, ToolOption
from cgi_infer.errors import CgiError

#: A derived median below this (N, N m) is the rounding floor: no residual dimension.
_NO_DIMENSION = 1e-6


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
    from dataclasses import replace

    import numpy as np

    from cgi_infer.api import load, run_inference
    from cgi_infer.core.models import MODELS
    from cgi_infer.core.noise import AUTO_FALSE_REJECTION, auto_position_threshold, estimate_noise

    loaded = load(recording, config, tool=tool)
    if not loaded.config.inference.auto_thresholds:
        auto_options = replace(loaded.config.inference, auto_thresholds=True, friction="joint")
        loaded = replace(loaded, config=replace(loaded.config, inference=auto_options))
    report = run_inference(loaded).report.to_dict()
    derived: dict[str, dict[str, list[float]]] = {"force": {}, "moment": {}}
    sources = set()
    for seg in report["segments"]:
        info = seg.get("thresholds_auto") or {}
        sources.add(str((info.get("noise") or {}).get("wrench_source", "-")))
        for key, per_type in derived.items():
            for name, limit in (info.get(key) or {}).items():
                per_type.setdefault(name, []).append(float(limit["median"]))
    quiet = next(((float(n["force_n"]), float(n["moment_nm"])) for seg in report["segments"]
                  if (n := (seg.get("thresholds_auto") or {}).get("noise"))
                  and n.get("wrench_source") == "quiet_periods"), None)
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
        *([f"#   from the sensors' quiet periods: force {quiet[0]:.4g} N, moment "
           f"{quiet[1]:.4g} N m (what auto uses)"] if quiet else []),
        f"# position thresholds at a false rejection rate of {AUTO_FALSE_REJECTION:g} per "
        f"sample (body-point models at a {lever:g} m lever); force and moment: the medians",
        f"# of what auto derived per sample on this recording ({len(report['segments'])} "
        f"segments, wrench noise from {', '.join(sorted(sources)) or '-'}); '# config'",
        "# marks a type auto derived none for (the config's number).",
        "# thresholds: auto derives them per segment, fitted model and sample.",
        *[f"# warning: {w}" for w in report["warnings"] if "thresholds: auto" in w],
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
        values, notes = [], []
        for key, fixed in (("force", t.force), ("moment", t.moment)):
            got = derived[key].get(name)
            value = float(np.median(got)) if got else fixed
            if not got:
                notes.append(f"{key}: config")
            elif value < _NO_DIMENSION:
                # the reaction and the friction take every residual dimension: nothing
                # to derive a fixed number from
                value = fixed
                notes.append(f"{key}: config (no residual dimension)")
            values.append(value)
        f_val, m_val = values
        note = f"  # {'; '.join(notes)}" if notes else ""
        lines.append(f"  {name}: {{position: {position:.3g}, force: {f_val:.3g}, "
                     f"moment: {m_val:.3g}}}{note}")
    typer.echo("\n".join(lines))
