"""A recording and its tool config -> the core's :class:`~cgi_infer.core.samples.Samples`.

Pipeline (CONTRACT sections 1-3): ask the reader for the config's topics only; clean
every stream (stamps, finiteness, quaternion norm and sign, see :mod:`cgi_infer.io.sync`);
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

from cgi_infer.core.rotations import matrices_from_quats_xyzw
from cgi_infer.core.samples import Samples, SensorReadings
from cgi_infer.io.config import ToolConfig
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.frames import SensorOnMocap, sensor_object_wrench_on_mocap
from cgi_infer.io.streams import (
    PoseSource,
    PoseStream,
    RecordingStreams,
    TopicInfo,
    WrenchStream,
)
from cgi_infer.io.sync import (
    StampRepair,
    bracket,
    clean_pose_stream,
    clean_wrench_stream,
    interpolate_poses,
    median_rate_hz,
    pose_velocities,
    steps_within,
)

_POSE_TYPES = frozenset({
    "geometry_msgs/PoseStamped", "geometry_msgs/PoseWithCovarianceStamped",
    "geometry_msgs/TransformStamped", "nav_msgs/Odometry",
})
_TF_TYPES = frozenset({"tf2_msgs/TFMessage"})
_WRENCH_TYPES = frozenset({"geometry_msgs/WrenchStamped"})
_DEFAULT_CUTOFF_FRACTION = 0.4  # wrench low-pass cutoff / mocap rate when not configured


@dataclass(frozen=True)
class StreamSummary:
    """What the loader saw and kept; JSON-able via :meth:`to_dict` (goes into the report).

    ``topics``: per topic (or pose-source key) its ``role``, ``type``, ``count``,
    ``rate_hz``, ``duplicates``, ``reordered``, ``gaps``, ``largest_step_s``,
    ``first_s``/``last_s``; wrench topics also ``lowpass_hz`` (None = not filtered)
    and ``usable`` (samples with both poses available).
    ``n_samples``: mocap samples on the time base; ``n_valid``: samples kept;
    ``n_excluded`` = ``n_samples - n_valid`` (in gaps, without wrench, too-short runs).
    """

    topics: dict[str, dict[str, Any]]
    n_samples: int
    n_valid: int
    n_excluded: int
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able mapping."""
        return {
            "topics": {k: dict(v) for k, v in self.topics.items()},
            "n_samples": self.n_samples,
            "n_valid": self.n_valid,
            "n_excluded": self.n_excluded,
            "warnings": list(self.warnings),
        }


@dataclass(frozen=True)
class LoadedRecording:
    """A recording read, synchronised and checked: valid samples on the mocap time base."""

    path: Path
    format: str
    config: ToolConfig
    samples: Samples
    summary: StreamSummary


def normalize_msgtype(msgtype: str) -> str:
    """``pkg/msg/Type`` (ROS 2) -> ``pkg/Type`` (ROS 1 spelling)."""
    return msgtype.replace("/msg/", "/")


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
            have = ", ".join(sorted(topics)) or "none"
            raise RecordingError(
                f"{file}: topic {topic} (from config {config.source}) not in the recording "
                f"(topics: {have})"
            )
        if normalize_msgtype(info.msgtype) not in allowed:
            raise RecordingError(
                f"{file}: topic {topic} has type {info.msgtype}, not usable as a {role} "
                f"source (expected {', '.join(sorted(allowed))})"
            )


def _stream_stats(t_ns: np.ndarray, count: int, rep: StampRepair, max_gap_ns: int
                  ) -> dict[str, Any]:
    steps = np.diff(t_ns)
    return {
        "count": count,
        "rate_hz": median_rate_hz(t_ns),
        "duplicates": rep.duplicates,
        "reordered": rep.reordered,
        "gaps": int(np.count_nonzero(steps > max_gap_ns)),
        "largest_step_s": float(steps.max()) * 1e-9 if steps.size else None,
        "first_s": int(t_ns[0]) * 1e-9 if t_ns.size else None,
        "last_s": int(t_ns[-1]) * 1e-9 if t_ns.size else None,
    }


def _repair_warning(name: str, rep: StampRepair) -> list[str]:
    if not (rep.reordered or rep.duplicates):
        return []
    return [f"{name}: {rep.reordered} backwards stamps sorted, "
            f"{rep.duplicates} duplicate stamps dropped"]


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
            pos, quat, _ok = interpolate_poses(body, t_ns, config.sync.max_gap_ns)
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
    max_gap = opts.max_gap_ns
    warnings = list(streams.warnings)
    topics: dict[str, dict[str, Any]] = {}
    cleaned: dict[str, PoseStream] = {}

    def pose(source: PoseSource, role: str) -> PoseStream:
        if source.key not in cleaned:
            raw = _pick_pose(streams, source)
            stream, rep = clean_pose_stream(raw, opts.stamps, file)
            if len(stream) == 0:
                raise RecordingError(f"{file}: {source.key}: no pose messages")
            info = streams.topics.get(source.topic)
            topics[source.key] = {"role": role, "type": info.msgtype if info else "",
                                  **_stream_stats(stream.t_ns, len(raw), rep, max_gap)}
            warnings.extend(_repair_warning(source.key, rep))
            cleaned[source.key] = stream
        return cleaned[source.key]

    obj = pose(config.object_pose, "object_pose")
    t = obj.t_ns
    n = t.size
    velocity, omega, valid = pose_velocities(obj, opts)
    force: np.ndarray | None = None
    moment: np.ndarray | None = None
    readings: SensorReadings | None = None

    if streams.object_frame_wrench:
        if streams.wrenches:
            if len(streams.wrenches) > 1:
                raise RecordingError(f"{file}: expected one object wrench stream, got "
                                     f"{len(streams.wrenches)}")
            raw_w = next(iter(streams.wrenches.values()))
            wrench, rep = clean_wrench_stream(raw_w, opts.stamps, file)
            topics[raw_w.topic] = {"role": "object_wrench", "type": "",
                                   **_stream_stats(wrench.t_ns, len(raw_w), rep, max_gap)}
            warnings.extend(_repair_warning(raw_w.topic, rep))
            br = bracket(wrench.t_ns, t, steps_within(wrench.t_ns, max_gap))
            force, moment = br.linear(wrench.force), br.linear(wrench.torque)
            valid &= br.valid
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
                cleaned_w, rep = clean_wrench_stream(raw_w, opts.stamps, file)
                info = streams.topics.get(topic)
                topics[topic] = {"role": "wrench", "type": info.msgtype if info else "",
                                 **_stream_stats(cleaned_w.t_ns, len(raw_w), rep, max_gap)}
                if opts.tare_s > 0:
                    cleaned_w, offset = tare_wrench_stream(cleaned_w, opts.tare_s)
                    topics[topic]["tare"] = offset.tolist()
                wrench_cache[topic] = cleaned_w
                warnings.extend(_repair_warning(topic, rep))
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
            valid &= part.valid
            missing = int(np.count_nonzero(~part.valid))
            if missing:
                warnings.append(f"sensor {sensor.name}: {missing} of {n} mocap samples "
                                f"have no wrench from {topic}")
        readings = sensor_readings(config, parts, bodies, obj, t)

    n_valid = int(np.count_nonzero(valid))
    if n_valid < n:
        warnings.append(f"{n - n_valid} of {n} samples excluded (gaps over "
                        f"{opts.max_gap_s:g} s, runs shorter than the "
                        f"{opts.velocity_window_s:g} s velocity window, or no wrench)")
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
                            n_excluded=n - n_valid, warnings=warnings)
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
    samples, summary = samples_from_streams(streams, config, threads)
    return LoadedRecording(path=path, format=streams.format, config=config, samples=samples,
                           summary=summary)
