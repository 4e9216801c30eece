"""Columnar streams decoded from recordings (never lists of message objects).

Every stream holds int64 nanosecond stamps (the message header stamp; the log /
receive time only where the header stamp is zero) and float64 arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from cgi_infer.core.arrays import FloatArray, IntArray


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a recording as its index describes it."""

    topic: str
    msgtype: str  # as stored, e.g. "geometry_msgs/msg/PoseStamped" or "geometry_msgs/PoseStamped"
    count: int
    first_ns: int | None = None  # log times, for `cgi inspect`
    last_ns: int | None = None


@dataclass(frozen=True)
class PoseSource:
    """Where a tracked body's poses come from.

    ``topic`` alone: a topic of PoseStamped, PoseWithCovarianceStamped, TransformStamped
    or Odometry messages (the type is read from the file). With ``parent`` and ``child``:
    a ``tf2_msgs/TFMessage`` topic (e.g. ``/tf``), the transform parent -> child, with
    ``/tf_static`` honoured. Config syntax: ``object_pose_topic: /mocap/object/pose`` or
    ``object_pose_topic: {topic: /tf, parent: world, child: object}``.
    """

    topic: str
    parent: str | None = None
    child: str | None = None

    @property
    def key(self) -> str:
        """The key of this source in :attr:`RecordingStreams.poses`."""
        if self.child is None:
            return self.topic
        return f"{self.topic}:{self.parent}->{self.child}"


@dataclass(frozen=True)
class PoseStream:
    """Poses of one tracked body: ``t_ns`` (n,), ``position`` (n, 3), ``quat_xyzw`` (n, 4).

    ``frame_id`` is the parent (world) frame of the poses; ``child_frame_id`` the
    tracked body's frame where the message says it (TF, Odometry).
    """

    topic: str
    t_ns: IntArray
    position: FloatArray
    quat_xyzw: FloatArray
    frame_id: str = ""
    child_frame_id: str = ""

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass(frozen=True)
class WrenchStream:
    """Wrenches of one sensor: ``t_ns`` (n,), ``force`` (n, 3) N, ``torque`` (n, 3) N m.

    As stored in the message: sensor axes, moment about the sensor origin.
    """

    topic: str
    t_ns: IntArray
    force: FloatArray
    torque: FloatArray
    frame_id: str = ""

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass
class RecordingStreams:
    """What a reader returns: the topics the file has and the streams asked for."""

    path: str
    format: str
    topics: dict[str, TopicInfo]
    poses: dict[str, PoseStream] = field(default_factory=dict)
    wrenches: dict[str, WrenchStream] = field(default_factory=dict)
    # Wrenches already expressed as the object wrench (world axes, about the
    # object origin): the wide CSV of docs/format.md.
    object_frame_wrench: bool = False
    warnings: list[str] = field(default_factory=list)
