"""A recording and its tool config -> the core's :class:`~cgi_infer.core.samples.Samples`.

The data flow once downward (``docs/format.md``: conventions, inputs, tool
configuration), each stage a function over whole arrays:

1. read: ask the reader for the config's topics only (:func:`load_recording`);
2. clean each stream once (:func:`clean_streams`): invalid messages dropped, stamps
   repaired, quaternion norm and sign, pose outliers dropped (:mod:`cgi_infer.io.sync`),
   wrenches tared; each stream's gap threshold and rate are fixed here;
3. velocities on the time base, the object pose's mocap stamps: Savitzky-Golay
   differentiation per contiguous run (:func:`~cgi_infer.io.sync.track_velocities`);
4. bring the sensors to the object at the wrench stamps, low-pass, resample onto the time
   base and sum (:func:`~cgi_infer.io.frames.sensors_on_mocap`; a long recording in time
   blocks of the time base, so that its 1 kHz temporaries are a block's);
5. ``Samples``: a time-base sample is kept when it has velocities (its run is at least
   one window long) and, with sensors, a wrench from every sensor
   (:func:`samples_from_streams`, which reads ``config.sync`` once for these stages).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from cgi_infer.core.errors import CoreError
from cgi_infer.core.samples import Samples, SensorReadings
from cgi_infer.errors import show
from cgi_infer.io.config import ToolConfig
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.frames import (
    SYNC_BLOCK_SAMPLES,
    WrenchTrack,
    sensor_readings,
    sensors_on_mocap,
)
from cgi_infer.io.memory import return_freed_memory
from cgi_infer.io.readers._decode import normalize_msgtype
from cgi_infer.io.streams import (
    PoseSource,
    PoseStream,
    RecordingStreams,
    TopicInfo,
    WrenchStream,
)
from cgi_infer.io.sync import (
    GAP_FACTOR,
    MIN_GAP_S,
    Cleaning,
    PoseTrack,
    SyncOptions,
    bracket,
    clean_pose_stream,
    clean_wrench_stream,
    median_rate_hz,
    min_savgol_window,
    run_bounds,
    run_ids,
    savgol_window,
    steps_within,
    track_velocities,
)

_POSE_TYPES = frozenset({
    "geometry_msgs/PoseStamped", "geometry_msgs/PoseWithCovarianceStamped",
    "geometry_msgs/TransformStamped", "nav_msgs/Odometry",
})
_TF_TYPES = frozenset({"tf2_msgs/TFMessage"})
_WRENCH_TYPES = frozenset({"geometry_msgs/WrenchStamped"})
#: The explanation a core error on a recording's values gets.
VALUES_TOO_LARGE = (" (the recording holds values too large or too irregular to compute with, "
                    "e.g. 1e308)")
_DEFAULT_CUTOFF_FRACTION = 0.4  # wrench low-pass cutoff / mocap rate when not configured


EXCLUSION_REASONS = ("gap", "short_run", "no_wrench", "outlier", "invalid")


@dataclass(frozen=True)
class StreamSummary:
    """What the loader saw and kept; JSON-able via :meth:`to_dict` (goes into the report).

    ``topics``: per topic (or pose-source key) its ``role``, ``type``, ``count``,
    ``rate_hz``, ``duplicates``, ``reordered``, ``invalid`` (messages dropped for a
    non-finite value or a zero-length quaternion), ``outliers`` (pose samples dropped as
    outliers), ``gap_s`` (the gap threshold used for it), ``gaps`` (steps longer than
    that), ``largest_step_s``, ``first_s``/``last_s``; wrench topics also ``lowpass_hz``
    (None = not filtered) and ``usable`` (samples with both poses available).
    ``n_samples``: mocap samples on the time base (the object pose after cleaning);
    ``n_valid``: samples kept; ``n_excluded`` = ``n_samples - n_valid``.
    ``excluded_reasons``: why, per rule (see :data:`EXCLUSION_REASONS`):
    ``gap``: time-base samples in runs shorter than the velocity window that a gap cut
    off; ``short_run``: in runs shorter than the window with no gap at either end (the
    whole stream is shorter than one window); ``no_wrench``: with velocities but no
    wrench from every sensor — these three sum to ``n_excluded``; ``outlier`` and
    ``invalid``: object-pose messages dropped before the time base was formed (not in
    ``n_samples``). ``hints``: per reason, the clause :meth:`why_few` uses (which setting
    would keep them).
    """

    topics: dict[str, dict[str, Any]]
    n_samples: int
    n_valid: int
    n_excluded: int
    warnings: list[str] = field(default_factory=list)
    excluded_reasons: dict[str, int] = field(default_factory=dict)
    hints: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able mapping."""
        return {
            "topics": {k: dict(v) for k, v in self.topics.items()},
            "n_samples": self.n_samples,
            "n_valid": self.n_valid,
            "n_excluded": self.n_excluded,
            "excluded_reasons": dict(self.excluded_reasons),
            "warnings": list(self.warnings),
        }

    def why_few(self) -> str:
        """One sentence: how many samples there were, what each rule removed and why.

        For an error such as "only 3 valid samples": names the object pose, the samples on
        its time base and the valid ones, then per rule that removed any the count and the
        setting that would keep them.
        """
        source = next((k for k, v in self.topics.items() if v.get("role") == "object_pose"),
                      "the object pose")
        head = f"{source}: {self.n_valid} of {self.n_samples} samples are valid"
        clauses = [self.hints.get(reason, f"{count} excluded ({reason})")
                   for reason, count in self.excluded_reasons.items() if count]
        if not clauses:
            return head + (", none was excluded." if self.n_samples else
                           " (the object pose has no usable message).")
        return f"{head}: {'; '.join(clauses)}."


@dataclass(frozen=True)
class LoadedRecording:
    """A recording read, synchronised and checked: valid samples on the mocap time base."""

    path: Path
    format: str
    config: ToolConfig
    samples: Samples
    summary: StreamSummary


def requested_sources(config: ToolConfig) -> tuple[list[PoseSource], list[str]]:
    """The pose sources and wrench topics a config needs, without repeats."""
    poses = [config.object_pose]
    for sensor in config.sensors:
        if sensor.body_pose is not None and sensor.body_pose not in poses:
            poses.append(sensor.body_pose)
    wrenches = list(dict.fromkeys(s.wrench_topic for s in config.sensors))
    return poses, wrenches


def validate_topics(topics: dict[str, TopicInfo], config: ToolConfig, file: str) -> None:
    """Raise :class:`RecordingError` when a topic the config needs is missing or mistyped.

    The message names the file, the topic and (when missing) the topics the file has.
    """
    if not topics:
        raise RecordingError(f"{file}: no topic could be read: the recording is empty, or "
                             "truncated or damaged before its first complete chunk")
    poses, wrenches = requested_sources(config)
    wanted = [(p.topic, _TF_TYPES if p.child is not None else _POSE_TYPES, "pose")
              for p in poses] + [(w, _WRENCH_TYPES, "wrench") for w in wrenches]
    for topic, allowed, role in wanted:
        info = topics.get(topic)
        if info is None:
            have = ", ".join(show(t) for t in sorted(topics)) or "none"
            raise RecordingError(
                f"{show(file)}: topic {show(topic)} (from config {show(config.source)}) not in "
                f"the recording (topics: {have})"
            )
        if normalize_msgtype(info.msgtype) not in allowed:
            raise RecordingError(
                f"{show(file)}: topic {show(topic)} has type {show(info.msgtype)}, not usable "
                f"as a {role} "
                f"source (expected {', '.join(sorted(allowed))})"
            )


def _stream_stats(t_ns: np.ndarray, count: int, cleaning: Cleaning) -> dict[str, Any]:
    steps = np.diff(t_ns)
    return {
        "count": count,
        "rate_hz": cleaning.rate_hz,
        "duplicates": cleaning.duplicates,
        "reordered": cleaning.reordered,
        "invalid": cleaning.invalid,
        "outliers": cleaning.outliers,
        "gap_s": cleaning.gap_ns * 1e-9,
        "gaps": int(np.count_nonzero(steps > cleaning.gap_ns)),
        "largest_step_s": float(steps.max()) * 1e-9 if steps.size else None,
        "first_s": int(t_ns[0]) * 1e-9 if t_ns.size else None,
        "last_s": int(t_ns[-1]) * 1e-9 if t_ns.size else None,
    }


def _pick_pose(streams: RecordingStreams, source: PoseSource) -> PoseStream:
    stream = streams.poses.get(source.key)
    if stream is None and streams.object_frame_wrench and len(streams.poses) == 1:
        stream = next(iter(streams.poses.values()))  # wide CSV: one pose, topic keys unused
    if stream is None:
        raise RecordingError(f"{streams.path}: pose source {source.key} was not read")
    return stream


def tare_wrench_stream(stream: WrenchStream, tare_s: float) -> tuple[WrenchStream, np.ndarray]:
    """``stream`` less its mean over the first ``tare_s`` seconds; and that mean ``(6,)``."""
    head = stream.t_ns <= stream.t_ns[0] + round(tare_s * 1e9)
    offset = np.concatenate([stream.force[head].mean(axis=0), stream.torque[head].mean(axis=0)])
    tared = WrenchStream(stream.topic, stream.t_ns, stream.force - offset[:3],
                         stream.torque - offset[3:], stream.frame_id)
    return tared, offset


def _nice_up(x: float) -> float:
    """``x`` rounded up to two significant digits (0.6, 0.04, 1.2)."""
    if not (np.isfinite(x) and x > 0):
        return x
    unit = 10.0 ** (np.floor(np.log10(x)) - 1)
    return float(np.round(np.ceil(x / unit - 1e-9) * unit, 12))


def _exclusions(
    obj: PoseStream, obj_cleaning: Cleaning, velocity_valid: np.ndarray,
    wrench_valid: np.ndarray, opts: SyncOptions,
) -> tuple[dict[str, int], dict[str, str]]:
    """Counts of the excluded samples per rule and, per rule, a clause naming a remedy."""
    t = obj.t_ns
    n = t.size
    gap = obj_cleaning.gap_ns
    step_ok = steps_within(t, gap)
    starts, stops = run_bounds(step_ok) if n else (np.zeros(0, np.intp), np.zeros(0, np.intp))
    ids = run_ids(step_ok) if n else np.zeros(0, np.intp)
    short = ~velocity_valid
    cut = short & ((starts[ids] > 0) | (stops[ids] < n)) if n else short
    reasons = {
        "gap": int(np.count_nonzero(cut)),
        "short_run": int(np.count_nonzero(short & ~cut)),
        "no_wrench": int(np.count_nonzero(velocity_valid & ~wrench_valid)),
        "outlier": obj_cleaning.outliers,
        "invalid": obj_cleaning.invalid,
    }
    rate = median_rate_hz(t)
    window = savgol_window(t, opts.velocity_window_s, opts.velocity_polyorder)
    win_text = (f"the {window}-sample ({window / rate:.3g} s) velocity window" if rate
                else f"the {window}-sample velocity window")
    hints: dict[str, str] = {}

    def shorter_window(run_length: int) -> str:
        """A velocity_window_s that a run of ``run_length`` samples would fit, or ''."""
        odd = run_length - 1 + run_length % 2
        if rate is None or odd < min_savgol_window(opts.velocity_polyorder):
            return ""
        return f"a sync.velocity_window_s of {(odd - 1) / rate:.3g} s"

    if reasons["gap"]:
        lengths = stops - starts
        cut_runs = np.flatnonzero((lengths < window) & ((starts > 0) | (stops < n)))
        left = cut_runs[starts[cut_runs] > 0]
        right = cut_runs[stops[cut_runs] < n]
        splits = np.concatenate([t[starts[left]] - t[starts[left] - 1],
                                 t[stops[right]] - t[stops[right] - 1]]) * 1e-9
        typical = float(np.median(splits))
        suggest = _nice_up(1.2 * typical)
        remedy = f"set sync.max_gap_s to {suggest:g} to keep runs split by {typical:.2g} s steps"
        alternative = shorter_window(int(lengths[cut_runs].max()))
        if alternative:
            remedy += f", or {alternative}"
        rule = ("the gap threshold" if opts.max_gap_s is not None else
                f"the gap threshold (max({MIN_GAP_S:g} s, {GAP_FACTOR:g} x the median step))")
        hints["gap"] = (f"{reasons['gap']} fell in runs shorter than {win_text} because steps "
                        f"over {rule} of {gap * 1e-9:.3g} s split them ({remedy})")
    if reasons["short_run"]:
        alternative = shorter_window(n)
        hints["short_run"] = (f"{reasons['short_run']} are in a stream shorter than {win_text}"
                              + (f" ({alternative} would fit)" if alternative else
                                 " (too few samples to differentiate)"))
    if reasons["no_wrench"]:
        hints["no_wrench"] = (f"{reasons['no_wrench']} have no wrench from every sensor (the "
                              "wrench streams do not cover them or have gaps there; see the "
                              "sensor warnings)")
    if reasons["outlier"]:
        hints["outlier"] = (f"{reasons['outlier']} object-pose samples were dropped as pose "
                            "outliers before (set sync.pose_outliers: false to keep them)")
    if reasons["invalid"]:
        hints["invalid"] = (f"{reasons['invalid']} object-pose messages were invalid (non-finite "
                            "or zero-length quaternion, non-finite position) and dropped before")
    return reasons, hints


@dataclass(frozen=True)
class CleanStreams:
    """Every stream a config needs, cleaned once (the first stage of the flow).

    ``object``: the object's pose track, whose stamps are the time base, and
    ``object_cleaning`` what cleaning did to it; per sensor (config order) its carrying
    body's track (None: on the object) in ``bodies`` and its wrench track in ``wrenches``
    (a stream shared by sensors is one track); ``object_wrench``: the wide CSV's object
    wrench, if any. ``topics``: the summary row of each stream (first seen first) and
    ``warnings`` what cleaning reported, in the same order.
    """

    object: PoseTrack
    object_cleaning: Cleaning
    bodies: tuple[PoseTrack | None, ...]
    wrenches: tuple[WrenchTrack, ...]
    object_wrench: WrenchTrack | None
    topics: dict[str, dict[str, Any]]
    warnings: list[str]


def clean_streams(streams: RecordingStreams, config: ToolConfig) -> CleanStreams:
    """Clean each stream the config needs once: invalid messages dropped, stamps repaired
    (or rejected), quaternions normalised and sign-continuous, pose outliers dropped
    (:mod:`cgi_infer.io.sync`), wrenches tared (``sync.tare_s``).

    Raises :class:`RecordingError` (naming the file and topic) for a stream that was not
    read or has no valid message.
    """
    file, opts = streams.path, config.sync
    topics: dict[str, dict[str, Any]] = {}
    warnings = list(streams.warnings)
    poses: dict[str, tuple[PoseTrack, Cleaning]] = {}
    wrenches: dict[str, WrenchTrack] = {}

    def pose(source: PoseSource, role: str) -> PoseTrack:
        if source.key not in poses:
            raw = _pick_pose(streams, source)
            stream, cleaning = clean_pose_stream(raw, opts.stamps, file, opts)
            if len(stream) == 0:
                raise RecordingError(f"{file}: {source.key}: no pose messages")
            info = streams.topics.get(source.topic)
            topics[source.key] = {"role": role, "type": info.msgtype if info else "",
                                  **_stream_stats(stream.t_ns, len(raw), cleaning)}
            warnings.extend(cleaning.warnings(source.key))
            poses[source.key] = (PoseTrack(stream, cleaning.gap_ns), cleaning)
        return poses[source.key][0]

    def wrench(raw: WrenchStream, role: str, msgtype: str) -> tuple[WrenchTrack, Cleaning]:
        stream, cleaning = clean_wrench_stream(raw, opts.stamps, file, opts)
        topics[raw.topic] = {"role": role, "type": msgtype,
                             **_stream_stats(stream.t_ns, len(raw), cleaning)}
        return WrenchTrack(stream, cleaning.gap_ns, cleaning.rate_hz), cleaning

    obj = pose(config.object_pose, "object_pose")
    object_wrench = None
    bodies: list[PoseTrack | None] = []
    if streams.object_frame_wrench:
        if streams.wrenches:
            if len(streams.wrenches) > 1:
                raise RecordingError(f"{file}: expected one object wrench stream, got "
                                     f"{len(streams.wrenches)}")
            raw_w = next(iter(streams.wrenches.values()))
            object_wrench, cleaning_w = wrench(raw_w, "object_wrench", "")
            warnings.extend(cleaning_w.warnings(raw_w.topic))
    else:
        for sensor in config.sensors:
            topic = sensor.wrench_topic
            if topic not in wrenches:
                if topic not in streams.wrenches:
                    raise RecordingError(f"{file}: wrench topic {topic} was not read")
                info = streams.topics.get(topic)
                track, cleaning_w = wrench(streams.wrenches[topic], "wrench",
                                           info.msgtype if info else "")
                if len(track.stream) == 0:
                    raise RecordingError(f"{file}: wrench topic {topic} (sensor {sensor.name}) "
                                         "has no messages")
                if opts.tare_s > 0:
                    tared, offset = tare_wrench_stream(track.stream, opts.tare_s)
                    track = WrenchTrack(tared, track.gap_ns, track.rate_hz)
                    topics[topic]["tare"] = offset.tolist()
                wrenches[topic] = track
                warnings.extend(cleaning_w.warnings(topic))
            bodies.append(None if sensor.body_pose is None else pose(sensor.body_pose, "body_pose"))
    return CleanStreams(
        object=obj, object_cleaning=poses[config.object_pose.key][1], bodies=tuple(bodies),
        wrenches=() if streams.object_frame_wrench else tuple(
            wrenches[s.wrench_topic] for s in config.sensors),
        object_wrench=object_wrench, topics=topics, warnings=warnings,
    )


def wrench_cutoff_hz(options: SyncOptions, mocap_rate_hz: float | None) -> float:
    """The wrench low-pass cutoff: ``sync.wrench_lowpass_hz``, else 0.4 x the mocap rate
    (inf: none, for a time base of fewer than two stamps)."""
    if options.wrench_lowpass_hz is not None:
        return float(options.wrench_lowpass_hz)
    return _DEFAULT_CUTOFF_FRACTION * mocap_rate_hz if mocap_rate_hz else float(np.inf)


def samples_from_streams(
    streams: RecordingStreams, config: ToolConfig, threads: int = 1, *,
    block_samples: int = SYNC_BLOCK_SAMPLES, release: bool = False,
) -> tuple[Samples, StreamSummary]:
    """Synchronise decoded streams into valid :class:`Samples` and a summary.

    The flow, each stage over whole arrays: :func:`clean_streams` (each stream once);
    velocities on the object's stamps (:func:`~cgi_infer.io.sync.track_velocities`); the
    sensors' wrenches moved to the object, low-passed and resampled onto those stamps
    (:func:`~cgi_infer.io.frames.sensors_on_mocap`); the valid samples kept.

    For ``streams.object_frame_wrench`` (the wide CSV) the one wrench stream, if any, is
    already the object wrench at the pose stamps and is taken as is (no transform, no
    filter); otherwise every sensor of ``config`` is transformed, filtered and summed.
    ``config.sensors == ()`` (or a wrench-less CSV) gives kinematics-only samples.
    ``threads`` > 1 moves the sensors' samples to the object block by block and filters
    their rows in that many threads (numpy and scipy release the GIL).
    ``block_samples``: the sensors are synchronised in time blocks of about this many
    wrench samples (:func:`~cgi_infer.io.frames.sync_blocks`; a recording whose streams
    are no longer is one block). ``release``: the caller gives ``streams`` up: their
    arrays are dropped from it once cleaned (the wrenches' once synchronised), so that
    peak memory does not hold the raw and the cleaned streams at once.
    Raises :class:`RecordingError` on bad data (naming the file and topic).
    """
    opts = config.sync
    clean = clean_streams(streams, config)
    if release:  # the cleaned pose streams are copies; the wrench tracks may share arrays
        streams.poses.clear()
        streams.wrenches.clear()
    obj = clean.object
    t = obj.stream.t_ns
    n = t.size
    window = savgol_window(t, opts.velocity_window_s, opts.velocity_polyorder)
    velocity, omega, velocity_valid = track_velocities(obj, window, opts.velocity_polyorder)
    topics, warnings = clean.topics, clean.warnings
    wrench_valid = np.ones(n, dtype=bool)
    force: np.ndarray | None = None
    moment: np.ndarray | None = None
    readings: SensorReadings | None = None

    if clean.object_wrench is not None:
        w = clean.object_wrench
        br = bracket(w.stream.t_ns, t, w.step_ok)
        force, moment = br.linear(w.stream.force), br.linear(w.stream.torque)
        wrench_valid &= br.valid
    elif config.sensors:
        cutoff = wrench_cutoff_hz(opts, clean.object_cleaning.rate_hz)
        on_mocap = sensors_on_mocap(config.sensors, clean.wrenches, clean.bodies, obj, t,
                                    cutoff, threads, block_samples)
        if release:  # the 1 kHz arrays are done with
            clean = replace(clean, wrenches=())
            return_freed_memory()
        for i, sensor in enumerate(config.sensors):
            topic = sensor.wrench_topic
            topics[topic]["lowpass_hz"] = cutoff if on_mocap.filtered[i] else None
            topics[topic]["usable"] = on_mocap.usable[i]
            wrench_valid &= on_mocap.valid[i]
            missing = int(np.count_nonzero(~on_mocap.valid[i]))
            if missing:
                warnings.append(f"sensor {sensor.name}: {missing} of {n} mocap samples "
                                f"have no wrench from {topic}")
        force, moment = on_mocap.force, on_mocap.moment
        separate = [s.body_pose not in (None, config.object_pose) for s in config.sensors]
        readings = sensor_readings(config.sensors, clean.bodies, obj, separate, on_mocap)

    valid = velocity_valid & wrench_valid
    n_valid = int(np.count_nonzero(valid))
    reasons, hints = _exclusions(obj.stream, clean.object_cleaning, velocity_valid,
                                 wrench_valid, opts)
    if n_valid < n:
        parts_text = "; ".join(hints[r] for r in ("gap", "short_run", "no_wrench")
                               if reasons[r])
        warnings.append(f"{n - n_valid} of {n} samples excluded: {parts_text}")
    samples = Samples(
        t_ns=t[valid],
        position=obj.stream.position[valid],
        quat_xyzw=obj.stream.quat_xyzw[valid],
        velocity=velocity[valid],
        angular_velocity=omega[valid],
        force=None if force is None else force[valid],
        moment=None if moment is None else moment[valid],
        sensors=None if readings is None else readings.select(valid),
    )
    summary = StreamSummary(topics=topics, n_samples=n, n_valid=n_valid,
                            n_excluded=n - n_valid, warnings=warnings,
                            excluded_reasons=reasons, hints=hints)
    return samples, summary


def load_recording(
    path: Path, config: ToolConfig, format: str | None = None, threads: int = 1
) -> LoadedRecording:
    """Read a recording with its tool config into valid samples.

    Only the config's topics are read (object pose, each sensor's wrench and body pose);
    each must exist with a suitable type (else :class:`RecordingError` naming the file,
    the topic and the topics that exist). ``format`` overrides the reader's detection.
    """
    from cgi_infer.io.readers import open_recording  # brief B's readers

    path = Path(path)
    reader = open_recording(path, format=format)
    reader_format = str(getattr(reader, "format", format or ""))
    if reader_format != "csv":  # the wide CSV has no topics: its config topics are unused
        validate_topics(reader.topics(), config, str(path))
    poses, wrenches = requested_sources(config)
    streams = reader.read(poses, wrenches)
    del reader  # the file's bytes and index are not needed past this point
    try:
        samples, summary = samples_from_streams(streams, config, threads, release=True)
    except CoreError as err:  # the core's checks do not know the file
        raise RecordingError(f"{show(path)}: {err}{VALUES_TOO_LARGE}") from err
    fmt = streams.format
    del streams
    return_freed_memory()
    return LoadedRecording(path=path, format=fmt, config=config, samples=samples,
                           summary=summary)
