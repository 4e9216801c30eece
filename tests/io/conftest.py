"""Shared fixtures of the reader / writer tests: small random pose and wrench streams."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cgi_infer.io.streams import PoseStream, WrenchStream

T0_NS = 1_700_000_000_123_456_789  # epoch stamps with all nine digits in use


def make_pose(n: int = 120, topic: str = "/mocap/object/pose", seed: int = 1,
              frame_id: str = "world", period_ns: int = 10_000_000) -> PoseStream:
    rng = np.random.default_rng(seed)
    t = T0_NS + np.arange(n, dtype=np.int64) * period_ns + rng.integers(0, 1000, n)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return PoseStream(topic, t, rng.normal(size=(n, 3)), q, frame_id=frame_id)


def make_wrench(n: int = 150, topic: str = "/ft/wrench", seed: int = 2,
                frame_id: str = "ft_sensor") -> WrenchStream:
    rng = np.random.default_rng(seed)
    t = T0_NS + 3_333 + np.arange(n, dtype=np.int64) * 7_000_000
    return WrenchStream(topic, t, 10 * rng.normal(size=(n, 3)), rng.normal(size=(n, 3)),
                        frame_id=frame_id)


@pytest.fixture
def pose() -> PoseStream:
    return make_pose()


@pytest.fixture
def wrench() -> WrenchStream:
    return make_wrench()


def msgdef(name: str, ros_version: int = 2) -> str:
    """The real message definition text of ``name`` (rosbags' copy of the ROS .msg files)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE if ros_version == 2 else Stores.ROS1_NOETIC)
    text: str = store.generate_msgdef(name, ros_version=ros_version)[0]
    return text


def write_ros2_dicts(path: Path, messages: list[tuple[str, str, int, dict[str, Any]]],
                     **kw: Any) -> None:
    """An MCAP written by ``mcap_ros2`` from (topic, type, log_time, dict message)."""
    from mcap_ros2.writer import Writer

    with path.open("wb") as f:
        w = Writer(f, **kw)
        schemas: dict[str, Any] = {}
        for topic, typ, log, msg in messages:
            if typ not in schemas:
                schemas[typ] = w.register_msgdef(typ, msgdef(typ))
            w.write_message(topic, schemas[typ], msg, log_time=log, publish_time=log)
        w.finish()


def stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}
