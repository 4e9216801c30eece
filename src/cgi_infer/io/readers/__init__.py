"""Readers of recordings into columnar streams (:mod:`cgi_infer.io.streams`).

Formats (keys of :data:`READERS`):

* ``mcap``: ``.mcap`` files, ROS 2 (``cdr``) and ROS 1 (``ros1``) profiles;
* ``ros1bag``: ROS 1 ``.bag`` files;
* ``ros2bag``: ROS 2 bag directories (``metadata.yaml``; sqlite3 or mcap storage);
* ``csv``: the wide CSV of ``docs/format.md``;
* ``csv-topics``: per-topic CSV exports (bagpy / ``rostopic echo -p``), see
  :mod:`cgi_infer.io.readers.csv_topics`.

Every reader opens its input read-only and decodes only the topics asked for.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol

from cgi_infer.io.errors import RecordingError
from cgi_infer.io.readers._base import check_path
from cgi_infer.io.readers.bag import Ros1BagReader, Ros2BagReader
from cgi_infer.io.readers.csv_topics import TopicsCsvReader
from cgi_infer.io.readers.csv_wide import POSE_COLUMNS, WideCsvReader
from cgi_infer.io.readers.mcap import McapReader
from cgi_infer.io.streams import PoseSource, RecordingStreams, TopicInfo

__all__ = [
    "READERS",
    "McapReader",
    "Reader",
    "Ros1BagReader",
    "Ros2BagReader",
    "TopicsCsvReader",
    "WideCsvReader",
    "detect_format",
    "open_recording",
]


class Reader(Protocol):
    """What every recording reader offers."""

    format: str

    def __init__(self, path: Path) -> None: ...

    def topics(self) -> dict[str, TopicInfo]:
        """Topic name -> its type and message count."""
        ...

    def read(self, poses: Sequence[PoseSource], wrenches: Sequence[str]) -> RecordingStreams:
        """Decode the pose sources (keyed by ``PoseSource.key``) and wrench topics."""
        ...


READERS: Mapping[str, type[Reader]] = {
    "mcap": McapReader,
    "ros1bag": Ros1BagReader,
    "ros2bag": Ros2BagReader,
    "csv": WideCsvReader,
    "csv-topics": TopicsCsvReader,
}

_MCAP_MAGIC = b"\x89MCAP"
_BAG_MAGIC = b"#ROSBAG V2.0"
_SQLITE_MAGIC = b"SQLite format 3\x00"


def _csv_format(path: Path) -> str:
    try:
        with path.open(encoding="utf-8", errors="replace") as f:
            first = f.readline()
    except OSError as err:
        raise RecordingError(f"{path}: cannot read: {err.strerror}") from err
    cols = {c.strip() for c in first.split(",")}
    return "csv" if {"t", *POSE_COLUMNS} <= cols else "csv-topics"


def detect_format(path: Path) -> str:
    """The format of ``path`` by directory content, suffix, then magic bytes."""
    path = Path(path)
    check_path(path)
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "ros2bag"
        if any(path.glob("*.csv")):
            return "csv-topics"
        raise RecordingError(f"{path}: directory is neither a ROS 2 bag (no metadata.yaml) "
                             "nor a folder of CSV files")
    suffix = path.suffix.lower()
    if suffix == ".mcap":
        return "mcap"
    if suffix == ".bag":
        return "ros1bag"
    if suffix == ".csv":
        return _csv_format(path)
    if suffix == ".db3" or path.name == "metadata.yaml":
        return "ros2bag"
    try:
        with path.open("rb") as f:
            head = f.read(16)
    except OSError as err:
        raise RecordingError(f"{path}: cannot read: {err.strerror}") from err
    if head.startswith(_MCAP_MAGIC):
        return "mcap"
    if head.startswith(_BAG_MAGIC):
        return "ros1bag"
    if head.startswith(_SQLITE_MAGIC):
        return "ros2bag"
    raise RecordingError(f"{path}: not a recording (unknown suffix and magic bytes)")


def open_recording(path: Path, format: str | None = None) -> Reader:
    """A reader for ``path``; ``format`` (a key of :data:`READERS`) overrides detection."""
    path = Path(path)
    fmt = format or detect_format(path)
    cls = READERS.get(fmt)
    if cls is None:
        raise RecordingError(f"{path}: unknown format {fmt!r} (known: {', '.join(READERS)})")
    return cls(path)
