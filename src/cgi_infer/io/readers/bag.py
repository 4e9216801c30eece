"""ROS 1 ``.bag`` files and ROS 2 bag directories (sqlite3 or mcap storage).

Both go through :class:`rosbags.highlevel.AnyReader`, which yields raw payload bytes
(ROS 1 serialisation for ``.bag``, CDR for ROS 2 bags); only the connections of the
requested topics are iterated, message by message, and the payloads go in batches to the
structured views of :mod:`._decode` (library deserialisation for the other types), so
that no more than a batch of raw payloads is held at once.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from cgi_infer.errors import describe
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.files import check_regular
from cgi_infer.io.readers._base import BATCH_MESSAGES, Batch, MessageReader, check_path
from cgi_infer.io.readers._decode import raw_from_payloads
from cgi_infer.io.streams import TopicInfo


class _AnyBagReader(MessageReader):
    """Common code of the two bag readers."""

    _encoding: Any = "cdr"

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        check_path(self.path)
        self._topics: dict[str, TopicInfo] | None = None

    def _bag_path(self) -> Path:
        return self.path

    def _open(self) -> Any:
        from rosbags.highlevel import AnyReader

        try:
            reader = AnyReader([self._bag_path()])
            reader.open()
        except Exception as err:
            raise RecordingError(
                f"{self.path}: not a readable {self.format}: {describe(err)}"
            ) from err
        return reader

    def topics(self) -> dict[str, TopicInfo]:
        """Topics, types and counts from the bag's index / metadata."""
        if self._topics is None:
            reader = self._open()
            try:
                out: dict[str, TopicInfo] = {}
                for c in reader.connections:
                    prev = out.get(c.topic)
                    n = int(c.msgcount) + (prev.count if prev else 0)
                    out[c.topic] = TopicInfo(c.topic, c.msgtype, n)
                self._topics = out
            finally:
                reader.close()
        return self._topics

    def raw_batches(self, topics: Sequence[str], warnings: list[str]) -> Iterator[Batch]:
        """Payloads of ``topics`` (only their connections are read), message by message
        into batches of at most :data:`BATCH_MESSAGES` messages per topic."""
        reader = self._open()
        payloads: dict[str, list[bytes]] = {t: [] for t in topics}
        logs: dict[str, list[int]] = {t: [] for t in topics}
        types: dict[str, str] = {}
        store = reader.typestore

        def batch(t: str) -> Batch:
            raw = raw_from_payloads(t, types.get(t, ""), self._encoding, payloads[t], logs[t],
                                    store=store)
            payloads[t], logs[t] = [], []
            return t, 0, raw

        try:
            try:
                conns = [c for c in reader.connections if c.topic in payloads]
                for c in conns:
                    types[c.topic] = c.msgtype
                for conn, t, data in reader.messages(connections=conns):
                    topic = conn.topic
                    payloads[topic].append(bytes(data))
                    logs[topic].append(t)
                    if len(logs[topic]) >= BATCH_MESSAGES:
                        yield batch(topic)
            except Exception as err:
                raise RecordingError(
                    f"{self.path}: damaged {self.format}: {describe(err)}") from err
        finally:
            reader.close()
        for t in topics:
            yield batch(t)


class Ros1BagReader(_AnyBagReader):
    """A ROS 1 ``.bag`` file."""

    format = "ros1bag"
    _encoding = "ros1"

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        if self.path.is_dir():
            raise RecordingError(f"{self.path}: is a directory, not a ROS 1 bag")
        check_regular(self.path, "ROS 1 bag")


class Ros2BagReader(_AnyBagReader):
    """A ROS 2 bag directory (``metadata.yaml`` + ``.db3`` or ``.mcap`` files).

    A path to the ``metadata.yaml`` or to a storage file inside the directory means the
    directory.
    """

    format = "ros2bag"
    _encoding = "cdr"

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        bag = self._bag_path()
        try:
            entries = sorted(bag.iterdir())
        except OSError as err:
            raise RecordingError(f"{bag}: cannot list the bag directory: "
                                 f"{err.strerror or err}") from err
        for entry in entries:  # a FIFO or a device in the bag would block or flood the read
            if not entry.is_dir():
                check_regular(entry, "bag")

    def _bag_path(self) -> Path:
        p = self.path
        return p if p.is_dir() else p.parent
