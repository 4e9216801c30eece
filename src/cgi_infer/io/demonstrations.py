"""Writing simulated demonstrations as recordings, with their config and truth entry."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from cgi_infer.core.sim.demonstration import SimulatedDemonstration
from cgi_infer.io import writers
from cgi_infer.io.atomic import write_text_atomic
from cgi_infer.io.errors import OutputError
from cgi_infer.io.streams import PoseStream, WrenchStream

#: ``cgi simulate --format`` name -> file suffix ("" = a directory).
RECORDING_FORMATS: dict[str, str] = {
    "mcap": ".mcap",
    "mcap-ros1": ".mcap",
    "ros1bag": ".bag",
    "ros2bag": "",
    "csv": ".csv",
    "csv-topics": "",
}


def demonstration_streams(
    demo: SimulatedDemonstration,
) -> tuple[list[PoseStream], list[WrenchStream]]:
    """The demonstration's mocap and F/T topics as columnar streams."""
    poses = [
        PoseStream(
            demo.object_pose_topic,
            demo.t_ns,
            demo.object_position,
            demo.object_quat_xyzw,
            frame_id="world",
        )
    ]
    for topic, t_ns, position, quat in demo.bodies.values():
        poses.append(PoseStream(topic, t_ns, position, quat, frame_id="world"))
    wrenches = [
        WrenchStream(s.wrench_topic, s.t_ns, s.force, s.torque, frame_id=s.name)
        for s in demo.sensors
    ]
    return poses, wrenches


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

    The wide CSV holds the object samples with the total object wrench (CONTRACT
    section 2), the other formats the raw mocap and F/T topics.
    """
    path = recording_path(folder, stem, fmt)
    if fmt == "csv":
        truth = demo.truth
        # The CSV carries measured (noisy) poses and the applied object wrench.
        writers.write_wide_csv(
            path, demo.t_ns, demo.object_position, demo.object_quat_xyzw, truth.force, truth.moment
        )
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
