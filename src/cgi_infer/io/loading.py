"""A recording and its tool config -> the core's :class:`~cgi_infer.core.samples.Samples`.

Pipeline (``docs/format.md``: conventions, inputs, tool configuration): ask the reader for
the config's topics only; clean every stream (invalid messages dropped, stamps, quaternion
norm and sign, pose outliers dropped, see :mod:`cgi_infer.io.sync`);
the mocap stamps of the object pose are the time base; each sensor's wrench is moved to
the object at the wrench stamps, low-passed, resampled onto the time base and summed
(:mod:`cgi_infer.io.frames`); velocities come from Savitzky-Golay differentiation per
contiguous run. A time-base sample is kept when it has velocities (its run is at least one
window long) and, with sensors, a wrench from every sensor.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cgi_infer.core.errors import CoreError
from cgi_infer.core.rotations import matrices_from_quats_xyzw
from cgi_infer.core.samples import Samples, SensorReadings
from cgi_infer.errors import show
from cgi_infer.io.config import ToolConfig
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.frames import SensorOnMocap, sensor_object_wrench_on_mocap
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
    SyncOptions,
    bracket,
    clean_pose_stream,
    clean_wrench_stream,
    gap_ns,
    interpolate_poses,
    median_rate_hz,
    min_savgol_window,
    pose_velocities,
    run_bounds,
    run_ids,
    savgol_window,
    steps_within,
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
        "rate_hz": median_rate_hz(t_ns),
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


def sensor_readings(
    config: ToolConfig,
    parts: list[SensorOnMocap],
    bodies: list[PoseStream | None],
    obj: PoseStream,
    t_ns: np.ndarray,
) -> SensorReadings:
    """Each sensor's own reading and its frame in the world on the mocap stamps ``t_ns``."""
    rotations, origins = [], []
    for sensor, body in zip(config.sensors, bodies, strict=True):
        if body is None:
            pos, quat = obj.position, obj.quat_xyzw
        else:
            pos, quat, _ok = interpolate_poses(body, t_ns, gap_ns(body.t_ns, config.sync))
        a_body = matrices_from_quats_xyzw(quat)
        rotations.append(a_body @ matrices_from_quats_xyzw(sensor.mount_quat_xyzw))
        origins.append(pos + a_body @ np.asarray(sensor.mount_translation, dtype=np.float64))
    return SensorReadings(
        names=tuple(s.name for s in config.sensors),
        wrench=np.stack([part.reading for part in parts]),
        separate=tuple(s.body_pose not in (None, config.object_pose) for s in config.sensors),
        rotation=np.stack(rotations),
        origin=np.stack(origins),
        sign=tuple(int(s.wrench_sign) for s in config.sensors),
    )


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


def samples_from_streams(
    streams: RecordingStreams, config: ToolConfig, threads: int = 1
) -> tuple[Samples, StreamSummary]:
    """Synchronise decoded streams into valid :class:`Samples` and a summary.

    For ``streams.object_frame_wrench`` (the wide CSV) the one wrench stream, if any, is
    already the object wrench at the pose stamps and is taken as is (no transform, no
    filter); otherwise every sensor of ``config`` is transformed, filtered and summed.
    ``config.sensors == ()`` (or a wrench-less CSV) gives kinematics-only samples.
    ``threads`` > 1 processes the sensors in that many threads (numpy releases the GIL).
    Raises :class:`RecordingError` on bad data (naming the file and topic).
    """
    file = streams.path
    opts = config.sync
    warnings = list(streams.warnings)
    topics: dict[str, dict[str, Any]] = {}
    cleaned: dict[str, tuple[PoseStream, Cleaning]] = {}

    def pose(source: PoseSource, role: str) -> PoseStream:
        if source.key not in cleaned:
            raw = _pick_pose(streams, source)
            stream, cleaning = clean_pose_stream(raw, opts.stamps, file, opts)
            if len(stream) == 0:
                raise RecordingError(f"{file}: {source.key}: no pose messages")
            info = streams.topics.get(source.topic)
            topics[source.key] = {"role": role, "type": info.msgtype if info else "",
                                  **_stream_stats(stream.t_ns, len(raw), cleaning)}
            warnings.extend(cleaning.warnings(source.key))
            cleaned[source.key] = (stream, cleaning)
        return cleaned[source.key][0]

    obj = pose(config.object_pose, "object_pose")
    t = obj.t_ns
    n = t.size
    velocity, omega, velocity_valid = pose_velocities(obj, opts)
    wrench_valid = np.ones(n, dtype=bool)
    force: np.ndarray | None = None
    moment: np.ndarray | None = None
    readings: SensorReadings | None = None

    if streams.object_frame_wrench:
        if streams.wrenches:
            if len(streams.wrenches) > 1:
                raise RecordingError(f"{file}: expected one object wrench stream, got "
                                     f"{len(streams.wrenches)}")
            raw_w = next(iter(streams.wrenches.values()))
            wrench, cleaning_w = clean_wrench_stream(raw_w, opts.stamps, file, opts)
            topics[raw_w.topic] = {"role": "object_wrench", "type": "",
                                   **_stream_stats(wrench.t_ns, len(raw_w), cleaning_w)}
            warnings.extend(cleaning_w.warnings(raw_w.topic))
            br = bracket(wrench.t_ns, t, steps_within(wrench.t_ns, cleaning_w.gap_ns))
            force, moment = br.linear(wrench.force), br.linear(wrench.torque)
            wrench_valid &= br.valid
    elif config.sensors:
        rate = median_rate_hz(t)
        cutoff = opts.wrench_lowpass_hz
        if cutoff is None:
            cutoff = _DEFAULT_CUTOFF_FRACTION * rate if rate else np.inf
        force = np.zeros((n, 3))
        moment = np.zeros((n, 3))
        wrench_cache: dict[str, WrenchStream] = {}
        bodies: list[PoseStream | None] = []
        for sensor in config.sensors:
            topic = sensor.wrench_topic
            if topic not in wrench_cache:
                if topic not in streams.wrenches:
                    raise RecordingError(f"{file}: wrench topic {topic} was not read")
                raw_w = streams.wrenches[topic]
                cleaned_w, cleaning_w = clean_wrench_stream(raw_w, opts.stamps, file, opts)
                if len(cleaned_w) == 0:
                    raise RecordingError(f"{file}: wrench topic {topic} (sensor {sensor.name}) "
                                         "has no messages")
                info = streams.topics.get(topic)
                topics[topic] = {"role": "wrench", "type": info.msgtype if info else "",
                                 **_stream_stats(cleaned_w.t_ns, len(raw_w), cleaning_w)}
                if opts.tare_s > 0:
                    cleaned_w, offset = tare_wrench_stream(cleaned_w, opts.tare_s)
                    topics[topic]["tare"] = offset.tolist()
                wrench_cache[topic] = cleaned_w
                warnings.extend(cleaning_w.warnings(topic))
            bodies.append(None if sensor.body_pose is None else pose(sensor.body_pose, "body_pose"))

        def transform(i: int) -> SensorOnMocap:
            sensor = config.sensors[i]
            return sensor_object_wrench_on_mocap(sensor, wrench_cache[sensor.wrench_topic],
                                                 bodies[i], obj, t, opts, float(cutoff))

        # The sensors are independent and numpy releases the GIL on these large arrays.
        indices = range(len(config.sensors))
        if threads > 1 and len(config.sensors) > 1:
            with ThreadPoolExecutor(max_workers=min(len(config.sensors), threads)) as pool:
                parts = list(pool.map(transform, indices))
        else:
            parts = [transform(i) for i in indices]
        for sensor, part in zip(config.sensors, parts, strict=True):
            topic = sensor.wrench_topic
            topics[topic]["lowpass_hz"] = float(cutoff) if part.filtered else None
            topics[topic]["usable"] = part.wrench_valid
            force += part.force
            moment += part.moment
            wrench_valid &= part.valid
            missing = int(np.count_nonzero(~part.valid))
            if missing:
                warnings.append(f"sensor {sensor.name}: {missing} of {n} mocap samples "
                                f"have no wrench from {topic}")
        readings = sensor_readings(config, parts, bodies, obj, t)

    valid = velocity_valid & wrench_valid
    n_valid = int(np.count_nonzero(valid))
    reasons, hints = _exclusions(obj, cleaned[config.object_pose.key][1], velocity_valid,
                                 wrench_valid, opts)
    if n_valid < n:
        parts_text = "; ".join(hints[r] for r in ("gap", "short_run", "no_wrench")
                               if reasons[r])
        warnings.append(f"{n - n_valid} of {n} samples excluded: {parts_text}")
    samples = Samples(
        t_ns=t[valid],
        position=obj.position[valid],
        quat_xyzw=obj.quat_xyzw[valid],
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
        samples, summary = samples_from_streams(streams, config, threads)
    except CoreError as err:  # the core's checks do not know the file
        raise RecordingError(f"{show(path)}: {err}{VALUES_TOO_LARGE}") from err
    return LoadedRecording(path=path, format=streams.format, config=config, samples=samples,
                           summary=summary)
