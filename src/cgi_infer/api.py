"""The pipeline as a library: recording -> samples -> segments -> inference -> report.

``cgi infer`` and ``cgi batch`` are thin wrappers around :func:`infer`::

    import cgi_infer
    report = cgi_infer.infer("take_07.mcap", tool="sabre")
    for seg in report.segments:
        print(seg.start, seg.end, seg.constraint, seg.parameters)
    report.to_json()
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cgi_infer.core.errors import CoreError
from cgi_infer.core.timebase import seconds_to_ns
from cgi_infer.errors import CgiError, show
from cgi_infer.io.config import ToolConfig, resolve_config
from cgi_infer.io.loading import VALUES_TOO_LARGE, LoadedRecording, load_recording
from cgi_infer.io.memory import return_freed_memory
from cgi_infer.parallel import process_pool
from cgi_infer.report import Report, SegmentReport

if TYPE_CHECKING:
    from cgi_infer.core.forces import GravityEstimate
    from cgi_infer.core.infer import SegmentResult
    from cgi_infer.core.noise import NoiseLevels, QuietNoise
    from cgi_infer.core.options import InferenceOptions
    from cgi_infer.core.samples import Samples
    from cgi_infer.core.segment import Segment
    from cgi_infer.core.sensor_bias import SensorBias
    from cgi_infer.core.thresholds import Thresholds

    _Task = tuple[Samples, dict[str, Thresholds], InferenceOptions, GravityEstimate | None,
                  NoiseLevels | None]

# The inference (cgi_infer.core.infer, .segment, .merge: scipy.optimize, scipy.stats) is
# imported where it runs, so a recording is read, and a bad one reported, without it.

MIN_SEGMENT_SAMPLES = 10

#: A window (start, end) in seconds on the recording's clock; ``relative=True``
#: counts from the recording's first sample instead.
Window = tuple[float, float]


class PipelineError(CgiError):
    """The request cannot be carried out on this recording (e.g. an empty window)."""


@dataclass(frozen=True)
class InferenceRun:
    """Everything one inference produced: the report plus the in-memory results
    (samples, segments, per-candidate per-sample errors) for plots and notebooks."""

    report: Report
    loaded: LoadedRecording
    segments: tuple[Segment, ...]
    results: tuple[SegmentResult, ...]


def format_seconds(value: float) -> str:
    """``100.0`` -> ``100``, ``3.5`` -> ``3.5``; epoch times keep all their digits (the
    shortest text that reads back as the same float)."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def window_text(window: Window, relative: bool) -> str:
    """A window as ``cgi infer --window`` takes it: ``3.5:9``, or ``+3.5:+9`` when it
    counts from the recording's first sample."""
    sign = "+" if relative else ""
    return ":".join(f"{sign}{format_seconds(v)}" for v in window)


def _span_hint(t_ns: np.ndarray, window: Window, relative: bool) -> str:
    """Why a window wholly outside the recording holds nothing: the recording's span and,
    for an absolute window, the relative form to use instead."""
    first, last = int(t_ns[0]), int(t_ns[-1])
    duration = (last - first) * 1e-9
    if relative:
        return f"; the recording lasts {duration:.3f} s"
    return (f"; the recording spans {first * 1e-9:.3f} to {last * 1e-9:.3f} s on its clock "
            f"({duration:.3f} s): for seconds from its first sample write "
            f"--window {window_text(window, True)}")


def _window_segments(
    t_ns: np.ndarray, windows: Sequence[Window], relative: bool, path: str
) -> list[Segment]:
    from cgi_infer.core.segment import Segment

    out = []
    origin = int(t_ns[0]) if relative else 0
    for start_s, end_s in windows:
        text = window_text((start_s, end_s), relative)
        if not end_s > start_s:
            raise PipelineError(f"{path}: window {text}: end must be after start")
        lo_ns = origin + seconds_to_ns(start_s)
        hi_ns = origin + seconds_to_ns(end_s)
        lo = int(np.searchsorted(t_ns, lo_ns, side="left"))
        hi = int(np.searchsorted(t_ns, hi_ns, side="right"))
        if hi - lo < MIN_SEGMENT_SAMPLES:
            outside = hi_ns < int(t_ns[0]) or lo_ns > int(t_ns[-1])
            raise PipelineError(
                f"{path}: window {text} holds {hi - lo} valid samples "
                f"(at least {MIN_SEGMENT_SAMPLES} needed)"
                + (_span_hint(t_ns, (start_s, end_s), relative) if outside else "")
            )
        out.append(Segment(lo, hi, int(t_ns[lo]), int(t_ns[hi - 1])))
    return sorted(out, key=lambda s: s.start_ns)


def _infer_one(task: _Task) -> SegmentResult:
    from cgi_infer.core.infer import infer_segment

    samples, thresholds, options, prior, noise = task
    return infer_segment(samples, thresholds, options, gravity_prior=prior, noise=noise)


#: The wrench noise of ``thresholds: auto``: from each segment's own object wrench.
_SEGMENT_NOISE = "segment"


def _quiet_noise(loaded: LoadedRecording, bias: SensorBias | None,
                 ) -> tuple[QuietNoise | str | None, list[str]]:
    """The object wrench's noise for ``thresholds: auto``: from the sensors' quiet periods
    (the idle samples of the bias estimate), :data:`_SEGMENT_NOISE` without separately
    tracked sensors (third differences of each segment's object wrench), or None with a
    warning when a sensor never rests (the config's force and moment thresholds then
    apply)."""
    from cgi_infer.core.noise import quiet_wrench_noise

    samples = loaded.samples
    if not loaded.config.inference.auto_thresholds or not samples.has_wrench:
        return None, []
    if bias is None:
        return _SEGMENT_NOISE, []
    quiet = quiet_wrench_noise(samples, bias.idle)
    if quiet is None:
        return None, ["thresholds: auto: no quiet period of the force/torque sensors to "
                      "estimate their noise from; force and moment thresholds are the "
                      "config's (or Table 3's)"]
    return quiet, []


def _velocity_gain(loaded: LoadedRecording) -> float:
    """The noise gain (1/s) of the velocity differentiation of ``loaded`` (0: not auto)."""
    from cgi_infer.io.sync import savgol_noise_gain

    if not loaded.config.inference.auto_thresholds:
        return 0.0
    sync = loaded.config.sync
    return savgol_noise_gain(loaded.samples.t_ns, sync.velocity_window_s, sync.velocity_polyorder)


def _segment_noise(part: Samples, quiet: QuietNoise | str | None,
                   options: InferenceOptions, gain: float) -> NoiseLevels | None:
    """The noise ``thresholds: auto`` derives ``part``'s thresholds from (None: not auto);
    ``gain`` (1/s) the velocity filter's noise gain (:func:`savgol_noise_gain`: the
    velocity noise is at least the pose noise times it)."""
    from cgi_infer.core.noise import estimate_noise, with_wrench_noise

    if not options.auto_thresholds:
        return None
    noise = estimate_noise(part)
    if noise is None:
        return None
    if gain > 0.0:  # the velocities are the poses' Savitzky-Golay derivatives: their noise
        #            is correlated, its third differences understate it
        noise = replace(
            noise, velocity_mps=max(noise.velocity_mps, gain * noise.position_m),
            angular_velocity_radps=max(noise.angular_velocity_radps,
                                       gain * noise.orientation_rad))
    if quiet == _SEGMENT_NOISE:
        return noise
    return with_wrench_noise(noise, quiet if not isinstance(quiet, str) else None)


def free_space_gravity(loaded: LoadedRecording) -> GravityEstimate | None:
    """The object's weight fitted by the segmentation to free-space motion, if any."""
    from cgi_infer.core.forces import GravityEstimate
    from cgi_infer.core.segment import contact_score

    if not loaded.samples.has_wrench:
        return None
    weight = contact_score(loaded.samples, loaded.config.segmentation).weight
    if weight is None or weight.mass_kg <= 0.0:
        return None
    return GravityEstimate(
        mass_kg=weight.mass_kg, com_body=np.asarray(weight.mass_com_body) / weight.mass_kg
    )


def _infer_segments(
    loaded: LoadedRecording,
    segs: Sequence[Segment],
    jobs: int,
    progress: Callable[[int, int], None] | None,
    quiet: QuietNoise | str | None = None,
) -> list[SegmentResult]:
    config = loaded.config
    opts = config.inference
    prior = (
        free_space_gravity(loaded) if opts.gravity and opts.gravity_source == "free_space" else None
    )
    parts = [loaded.samples.select(slice(s.start_index, s.end_index)) for s in segs]
    gain = _velocity_gain(loaded)
    tasks: list[_Task] = [
        (part, config.thresholds, opts, prior, _segment_noise(part, quiet, opts, gain))
        for part in parts
    ]
    if jobs > 1 and len(tasks) > 1:
        try:
            with process_pool(min(jobs, len(tasks))) as pool:
                results = []
                for i, result in enumerate(pool.map(_infer_one, tasks)):
                    results.append(result)
                    if progress is not None:
                        progress(i + 1, len(tasks))
                return results
        except BrokenProcessPool as err:  # a worker killed (the out-of-memory killer)
            raise PipelineError(f"{show(loaded.path)}: a worker process inferring its "
                                "segments died (killed by a signal?); try --jobs 1") from err
    results = []
    for i, task in enumerate(tasks):
        results.append(_infer_one(task))
        if progress is not None:
            progress(i + 1, len(tasks))
    return results


def _without_sensor_bias(
    loaded: LoadedRecording,
) -> tuple[LoadedRecording, list[str], dict[str, Any], SensorBias | None]:
    """``loaded`` with the separately tracked sensors' idle bias tracks removed from their
    readings and the object wrench (``segmentation.sensor_bias_removal``), the warnings
    of the estimate, its per-sensor summary for the report (empty when not done) and the
    estimate removed (None when not done), which the segmentation then uses."""
    from cgi_infer.core.segment import sensor_bias
    from cgi_infer.core.sensor_bias import remove_sensor_bias

    samples = loaded.samples
    params = loaded.config.segmentation
    sensors = samples.sensors
    if (not params.sensor_bias_removal or sensors is None or not samples.has_wrench
            or not any(sensors.separate)):
        return loaded, [], {}, None
    bias = sensor_bias(samples, params)
    if bias is None:
        return loaded, [], {}, None
    names = tuple(n for n, sep in zip(sensors.names, sensors.separate, strict=True) if sep)
    summary = {k: v for k, v in bias.summary(sensors.names, samples.t_ns).items() if k in names}
    cleaned = replace(loaded, samples=remove_sensor_bias(samples, bias))
    return cleaned, list(bias.warnings), summary, bias


def _tidy_recognized(
    loaded: LoadedRecording, segs: Sequence[Segment], results: Sequence[SegmentResult],
    quiet: QuietNoise | str | None = None,
) -> tuple[list[Segment], list[SegmentResult], list[str]]:
    """Recognized segments less the static ones (dropped with a warning: nothing moved,
    nothing to classify) and, with ``inference.keep_rigid`` false, the rigid ones, with
    neighbours one constraint explains merged."""
    from cgi_infer.core.infer import RIGID, STATIC, infer_segment
    from cgi_infer.core.merge import merge_adjacent

    config = loaded.config
    samples = loaded.samples
    t0 = int(samples.t_ns[0])
    notes: list[str] = []
    kept_s: list[Segment] = []
    kept_r: list[SegmentResult] = []
    for seg, res in zip(segs, results, strict=True):
        if res.constraint == STATIC:
            extent = float(res.extra.get("motion_extent_m", 0.0))
            notes.append(
                f"segment {(seg.start_ns - t0) * 1e-9:.2f}-{(seg.end_ns - t0) * 1e-9:.2f} s "
                f"dropped: the object moved {extent * 1e3:.1f} mm (< inference.min_motion_m "
                f"{config.inference.min_motion_m * 1e3:g} mm), too little to classify"
            )
            continue
        if res.constraint == RIGID and not config.inference.keep_rigid:
            notes.append(
                f"segment {(seg.start_ns - t0) * 1e-9:.2f}-{(seg.end_ns - t0) * 1e-9:.2f} s "
                "dropped: rigid (held still against a fixture; inference.keep_rigid is false)")
            continue
        kept_s.append(seg)
        kept_r.append(res)
    opts = config.inference
    prior = (
        free_space_gravity(loaded) if opts.gravity and opts.gravity_source == "free_space" else None
    )

    gain = _velocity_gain(loaded)

    def infer_union(part: Samples) -> SegmentResult:
        return infer_segment(part, config.thresholds, opts, gravity_prior=prior,
                             noise=_segment_noise(part, quiet, opts, gain))

    merged = merge_adjacent(samples, kept_s, kept_r, infer_union, config.segmentation,
                            config.thresholds, opts, prior)
    notes.extend(merged.notes)
    if not config.segmentation.change_detection:
        return list(merged.segments), list(merged.results), notes
    from cgi_infer.core.changepoint import split_run

    out_s: list[Segment] = []
    out_r: list[SegmentResult] = []
    for seg, res in zip(merged.segments, merged.results, strict=True):
        split = split_run(samples, seg, res, infer_union, config.segmentation,
                          config.thresholds, opts, prior)
        if split is None:
            out_s.append(seg)
            out_r.append(res)
            continue
        notes.append(split.note)
        start = (seg.start_ns - t0) * 1e-9
        end = (seg.end_ns - t0) * 1e-9
        for k, (piece, piece_res) in enumerate(zip(split.segments, split.results, strict=True)):
            out_s.append(piece)
            out_r.append(replace(piece_res, extra={
                **piece_res.extra,
                "split_from": {"start": seg.start_ns * 1e-9, "end": seg.end_ns * 1e-9,
                               "constraint": res.constraint, "piece": k,
                               "pieces": len(split.segments),
                               "reason": f"the best-explaining model changes within "
                                         f"{start:.2f}-{end:.2f} s"}}))
    return out_s, out_r, notes


def run_inference(
    loaded: LoadedRecording,
    *,
    whole: bool = False,
    windows: Sequence[Window] | None = None,
    relative_windows: bool = False,
    recording_name: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    jobs: int = 1,
) -> InferenceRun:
    """Segment ``loaded`` (or take the whole recording / the given windows) and infer
    each segment with the config's thresholds and inference options.

    ``jobs`` > 1 infers the segments in that many processes (the result is the same).
    """
    name = recording_name if recording_name is not None else str(loaded.path)
    try:
        return _run_inference(loaded, whole=whole, windows=windows,
                              relative_windows=relative_windows, name=name,
                              progress=progress, jobs=jobs)
    except CoreError as err:  # the core's checks do not know the file
        raise PipelineError(f"{show(name)}: {err}{VALUES_TOO_LARGE}") from err


def _run_inference(
    loaded: LoadedRecording,
    *,
    whole: bool,
    windows: Sequence[Window] | None,
    relative_windows: bool,
    name: str,
    progress: Callable[[int, int], None] | None,
    jobs: int,
) -> InferenceRun:
    from cgi_infer.core.segment import Segment, segment

    config = loaded.config
    if len(loaded.samples) < MIN_SEGMENT_SAMPLES:
        raise PipelineError(
            f"{name}: only {len(loaded.samples)} valid samples (at least "
            f"{MIN_SEGMENT_SAMPLES} needed): {loaded.summary.why_few()}"
        )
    warnings = list(loaded.summary.warnings)
    streams: dict[str, Any] = {"format": loaded.format, **loaded.summary.to_dict()}
    loaded, bias_warnings, bias_summary, bias = _without_sensor_bias(loaded)
    return_freed_memory()  # the estimate's temporaries: not under the segmentation's peak
    if bias_summary:
        streams["sensor_bias"] = bias_summary
    warnings.extend(bias_warnings)
    samples = loaded.samples
    if windows:
        segs = _window_segments(samples.t_ns, windows, relative_windows, name)
        how = {
            "method": "windows",
            "windows": [list(w) for w in windows],
            "relative": relative_windows,
            "windows_text": [window_text(w, relative_windows) for w in windows],
        }
    elif whole:
        segs = [Segment(0, len(samples), int(samples.t_ns[0]), int(samples.t_ns[-1]))]
        how = {"method": "whole"}
    else:
        segs = [
            s for s in segment(samples, config.segmentation, bias)
            if s.n_samples >= MIN_SEGMENT_SAMPLES
        ]
        how = {"method": config.segmentation.method}
    return_freed_memory()  # nor under the workers' (forked with this process's pages)
    quiet, quiet_warnings = _quiet_noise(loaded, bias)
    warnings.extend(quiet_warnings)
    results = _infer_segments(loaded, segs, jobs, progress, quiet)
    if not windows and not whole:
        segs, results, notes = _tidy_recognized(loaded, segs, results, quiet)
        warnings.extend(notes)
    mode = results[0].mode if results else ("force" if samples.has_wrench else "kinematics")
    report = Report(
        recording=name,
        config=config.source,
        tool=config.tool,
        segments=tuple(SegmentReport.from_dict(r.to_report()) for r in results),
        selection=mode,
        thresholds={
            k: {"position": t.position, "force": t.force, "moment": t.moment}
            for k, t in config.thresholds.items()
        },
        streams=streams,
        segmentation={**how, "n_segments": len(segs)},
        warnings=tuple(warnings),
        recording_start=int(samples.t_ns[0]) * 1e-9 if len(samples) else None,
    )
    return InferenceRun(report=report, loaded=loaded, segments=tuple(segs), results=tuple(results))


def load(
    recording: str | Path,
    config: str | Path | ToolConfig | None = None,
    *,
    tool: str | None = None,
    format: str | None = None,
    jobs: int = 1,
) -> LoadedRecording:
    """Read and synchronise a recording with its tool config (``docs/format.md``, "Tool
    configuration", for which config is used).

    ``jobs`` > 1 processes the force/torque sensors in parallel threads.
    """
    path = Path(recording)
    if isinstance(config, ToolConfig):
        cfg = config
    else:
        cfg = resolve_config(path, None if config is None else Path(config), tool, format)
    return load_recording(path, cfg, format, threads=jobs)


def infer(
    recording: str | Path,
    config: str | Path | ToolConfig | None = None,
    *,
    tool: str | None = None,
    whole: bool = False,
    windows: Sequence[Window] | None = None,
    relative_windows: bool = False,
    format: str | None = None,
    options: InferenceOptions | None = None,
    jobs: int = 1,
) -> Report:
    """Infer the constraints of one recording and return its :class:`Report`.

    ``config``: a YAML path or a :class:`ToolConfig`; default: ``<stem>.yaml`` beside the
    recording, else the built-in tongs config (``tool=`` picks a built-in by name).
    ``whole``: one segment, no segmentation. ``windows``: ``[(start_s, end_s), ...]``
    on the recording's clock (from its first sample with ``relative_windows``).
    ``options``: the :class:`~cgi_infer.core.options.InferenceOptions` to use instead of
    the config's, e.g. ``InferenceOptions(gravity=False)`` or ``InferenceOptions.paper()``.
    ``jobs``: cores (sensors in threads, segments in processes).
    """
    loaded = load(recording, config, tool=tool, format=format, jobs=jobs)
    if options is not None:
        loaded = replace(loaded, config=replace(loaded.config, inference=options))
    return run_inference(
        loaded,
        jobs=jobs,
        whole=whole,
        windows=windows,
        relative_windows=relative_windows,
        recording_name=str(recording),
    ).report
