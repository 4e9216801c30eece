"""Writing simulated demonstrations as recordings, with their config and truth entry."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from cgi_infer.core.sim.demonstration import SimulatedDemonstration
from cgi_infer.io import writers
from cgi_infer.io.atomic import write_text_atomic
from cgi_infer.io.config import config_from_mapping
from cgi_infer.io.errors import OutputError
from cgi_infer.io.formats import RECORDING_FORMATS
from cgi_infer.io.loading import LoadedRecording, samples_from_streams
from cgi_infer.io.streams import PoseStream, RecordingStreams, WrenchStream


def demonstration_streams(
    demo: SimulatedDemonstration,
) -> tuple[list[PoseStream], list[WrenchStream]]:
    """The demonstration's mocap and F/T topics as columnar streams.

    Mocap frames lost to dropouts (``demo.pose_keep`` False) are left out of every pose
    stream; the F/T streams are complete.
    """
    keep = demo.pose_keep
    poses = [
        PoseStream(
            demo.object_pose_topic,
            *_kept(keep, demo.t_ns, demo.object_position, demo.object_quat_xyzw),
            frame_id="world",
        )
    ]
    for topic, t_ns, position, quat in demo.bodies.values():
        poses.append(PoseStream(topic, *_kept(keep, t_ns, position, quat), frame_id="world"))
    wrenches = [
        WrenchStream(s.wrench_topic, s.t_ns, s.force, s.torque, frame_id=s.name)
        for s in demo.sensors
    ]
    return poses, wrenches


def loaded_demonstration(demo: SimulatedDemonstration, name: str = "simulated.mcap"
                         ) -> LoadedRecording:
    """``demo`` as the loader gives it from a recording of it (its streams through the
    cleaning and synchronisation, with its own config), without writing a file."""
    poses, wrenches = demonstration_streams(demo)
    config = config_from_mapping(demo.config_dict(), name)
    streams = RecordingStreams(path=name, format="mcap", topics={},
                               poses={p.topic: p for p in poses},
                               wrenches={w.topic: w for w in wrenches})
    samples, summary = samples_from_streams(streams, config)
    return LoadedRecording(Path(name), "mcap", config, samples, summary)


def _kept(
    keep: NDArray[np.bool_], t_ns: NDArray[np.int64], position: NDArray[np.float64],
    quat_xyzw: NDArray[np.float64],
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """A pose stream's ``(n,)`` stamps, ``(n, 3)`` positions, ``(n, 4)`` quaternions without
    the dropped frames (the arrays themselves when nothing is dropped)."""
    if keep.all():
        return t_ns, position, quat_xyzw
    if keep.shape != t_ns.shape:
        raise OutputError(
            f"pose_keep has {keep.shape[0]} frames but a pose stream has {t_ns.shape[0]}"
        )
    return t_ns[keep], position[keep], quat_xyzw[keep]


def recording_path(folder: Path, stem: str, fmt: str) -> Path:
    """Where a recording of format ``fmt`` named ``stem`` goes in ``folder``."""
    if fmt not in RECORDING_FORMATS:
        raise OutputError(
            f"unknown recording format {fmt!r} (choose from {', '.join(RECORDING_FORMATS)})"
        )
    return folder / f"{stem}{RECORDING_FORMATS[fmt]}"


def write_demonstration(
    demo: SimulatedDemonstration,
    folder: Path,
    stem: str,
    fmt: str = "mcap",
    config: dict[str, Any] | None = None,
) -> Path:
    """Write ``demo`` as ``folder/<stem>.<fmt>`` plus its tool config beside it
    (``<recording stem>.yaml``, found automatically by ``cgi infer``); returns the path.

    The wide CSV holds the object samples with the total object wrench (the wide
    CSV of ``docs/format.md``), the other formats the raw mocap and F/T topics. Mocap dropouts
    (``demo.pose_keep``) are left out of the pose streams, and their rows out of the CSV.
    """
    path = recording_path(folder, stem, fmt)
    if fmt == "csv":
        truth = demo.truth
        keep = demo.pose_keep
        t_ns, position, quat = _kept(keep, demo.t_ns, demo.object_position, demo.object_quat_xyzw)
        force, moment = truth.force, truth.moment
        if force is not None and moment is not None and not keep.all():
            force, moment = force[keep], moment[keep]
        # The CSV carries measured (noisy) poses and the applied object wrench.
        writers.write_wide_csv(path, t_ns, position, quat, force, moment)
    else:
        poses, wrenches = demonstration_streams(demo)
        if fmt == "mcap":
            writers.write_mcap_ros2(path, poses, wrenches, encoder="numpy")
        elif fmt == "mcap-ros1":
            writers.write_mcap_ros1(path, poses, wrenches)
        elif fmt == "ros1bag":
            writers.write_ros1_bag(path, poses, wrenches)
        elif fmt == "ros2bag":
            writers.write_ros2_bag(path, poses, wrenches)
        else:
            writers.write_topics_csv(path, poses, wrenches)
    cfg = demo.config_dict() if config is None else config
    sidecar = path.parent / f"{path.stem if path.suffix else path.name}.yaml"
    write_text_atomic(sidecar, yaml.safe_dump(cfg, sort_keys=False))
    return path
