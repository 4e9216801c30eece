"""``cgi_infer.io.annotate``: the bundled sample recordings and their golden reports
annotated for real, the output read back with the ``mcap`` reader and its protobuf
messages decoded through the schemas the file itself carries."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("foxglove_schemas_protobuf")
pytest.importorskip("mcap_protobuf")

from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import Writer
from mcap_protobuf.decoder import DecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from cgi_infer.errors import CgiError
from cgi_infer.io.annotate import (
    FRAME_TOPIC,
    OBJECT_FRAME,
    SCENE_TOPIC,
    SEGMENTS_TOPIC,
    AnnotateError,
    annotate_recording,
)
from cgi_infer.io.files import same_file
from cgi_infer.io.report import ReportFileError

SAMPLE_DATA = Path(__file__).resolve().parents[2] / "sample_data"
#: Between them the six constraint types.
STEMS = ("tongs_demo", "sabre_demo", "fixed_point")
NEW_TOPICS = {SCENE_TOPIC: "foxglove.SceneUpdate", FRAME_TOPIC: "foxglove.FrameTransform",
              SEGMENTS_TOPIC: "foxglove.Event"}


def sample(folder: Path, stem: str) -> tuple[Path, Path]:
    """A copy of sample ``stem`` (recording, config) and its golden report in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for suffix in (".mcap", ".yaml"):
        shutil.copy(SAMPLE_DATA / f"{stem}{suffix}", folder / f"{stem}{suffix}")
    report = folder / f"{stem}.json"
    shutil.copy(SAMPLE_DATA / "expected" / f"{stem}.json", report)
    return folder / f"{stem}.mcap", report


def pose_topic(recording: Path) -> str:
    """The object's pose topic, as the recording's config names it."""
    from cgi_infer.io.config import resolve_config

    return resolve_config(recording).object_pose.topic


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def messages(path: Path, topics: list[str] | None = None) -> dict[str, list[Any]]:
    """topic -> its messages (mcap records) in file order (a linear read, which needs no
    index)."""
    out: dict[str, list[Any]] = {}
    with path.open("rb") as f:
        for _schema, channel, message in NonSeekingReader(f).iter_messages(
                topics=topics, log_time_order=False):
            out.setdefault(channel.topic, []).append(message)
    return out


def decoded(path: Path, topic: str) -> list[tuple[Any, Any]]:
    """(mcap message, protobuf message decoded with the file's own schema) of a topic."""
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), Ros2DecoderFactory()])
        return [(m, d) for _s, _c, m, d in reader.iter_decoded_messages(topics=[topic])]


def report_segments(report: Path) -> list[dict[str, Any]]:
    segments: list[dict[str, Any]] = json.loads(report.read_text(encoding="utf-8"))["segments"]
    return segments


def ns(seconds: float) -> int:
    return round(seconds * 1e9)


def x_axis(q: Any) -> np.ndarray:
    """The first column of the rotation of a protobuf quaternion (an arrow's direction)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])


def z_axis(q: Any) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)])


def vec(p: Any) -> np.ndarray:
    return np.array([p.x, p.y, p.z])


def parallel(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = a / np.linalg.norm(a), np.asarray(b) / np.linalg.norm(b)
    return bool(abs(abs(float(a @ b)) - 1.0) < 1e-9)


@pytest.fixture(scope="module", params=STEMS)
def annotated(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
              ) -> tuple[Path, Path, Path]:
    """(recording, report, annotated MCAP) of one sample."""
    folder = tmp_path_factory.mktemp(f"annotate_{request.param}")
    recording, report = sample(folder, request.param)
    out = folder / "annotated.mcap"
    result = annotate_recording(recording, report, out)
    assert result.spliced and result.n_segments == len(report_segments(report))
    assert result.world_frame == "world"
    return recording, report, out


def test_channels_carry_the_foxglove_schemas(annotated: tuple[Path, Path, Path]) -> None:
    _, _, out = annotated
    with out.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    channels = {c.topic: c for c in summary.channels.values()}
    for topic, name in NEW_TOPICS.items():
        channel = channels[topic]
        schema = summary.schemas[channel.schema_id]
        assert (schema.name, schema.encoding, channel.message_encoding) == (
            name, "protobuf", "protobuf")
        from google.protobuf.descriptor_pb2 import FileDescriptorSet

        files = [f.name for f in FileDescriptorSet.FromString(schema.data).file]
        assert f"foxglove/{name.split('.')[1]}.proto" in files
    assert {m.name for m in make_reader(out.open("rb")).iter_metadata()} >= {"cgi.annotate"}


def test_one_scene_update_per_segment_over_its_span(annotated: tuple[Path, Path, Path]) -> None:
    _, report, out = annotated
    segments = report_segments(report)
    updates = decoded(out, SCENE_TOPIC)
    assert len(updates) == len(segments)
    for seg, (message, update) in zip(segments, updates, strict=True):
        start, end = ns(seg["start"]), ns(seg["end"])
        assert start - 1000 <= message.log_time <= end + 1000
        assert message.publish_time == message.log_time
        assert update.entities and not update.deletions
        for entity in update.entities:
            stamp = entity.timestamp.seconds * 10**9 + entity.timestamp.nanos
            lifetime = entity.lifetime.seconds * 10**9 + entity.lifetime.nanos
            assert stamp == message.log_time
            assert lifetime > 0 and stamp + lifetime <= end + 1000
            assert abs(stamp + lifetime - end) < 20_000_000  # shown to the segment's end
            meta = {kv.key: kv.value for kv in entity.metadata}
            assert meta["constraint"] == seg["constraint"]
    ids = [e.id for _, u in updates for e in u.entities]
    assert len(ids) == len(set(ids))


def test_geometry_is_the_reports_in_the_world_frame(annotated: tuple[Path, Path, Path]) -> None:
    _, report, out = annotated
    for seg, (_, update) in zip(report_segments(report), decoded(out, SCENE_TOPIC), strict=True):
        p = seg["parameters"]
        world = [e for e in update.entities if e.frame_id == "world"]
        assert len(world) == 1 and not world[0].frame_locked
        entity = world[0]
        assert seg["constraint"] in entity.texts[0].text
        kind = seg["constraint"]
        if kind in ("axial_rotation", "prismatic", "concentric_cylinder"):
            (arrow,) = entity.arrows
            d, a = np.array(p["axis_direction_world"]), np.array(p["axis_point_world"])
            tail = vec(arrow.pose.position)
            off = tail - a
            assert np.linalg.norm(off - (off @ d) * d) < 1e-9  # on the axis line
            assert parallel(x_axis(arrow.pose.orientation), d)
            assert arrow.shaft_length > 0.1
        elif kind in ("point_on_plane", "planar"):
            (disc,) = entity.cylinders
            n, offset = np.array(p["plane_normal_world"]), p["plane_offset"]
            assert abs(vec(disc.pose.position) @ n - offset) < 1e-9  # on the plane
            assert parallel(z_axis(disc.pose.orientation), n)
            assert 0 < disc.color.a < 1 and disc.size.z < 0.01 < disc.size.x
            (normal,) = entity.arrows
            assert parallel(x_axis(normal.pose.orientation), n)
        elif kind == "fixed_point":
            (sphere,) = entity.spheres
            assert np.allclose(vec(sphere.pose.position), p["point_world"], atol=1e-12)


def test_body_point_rides_on_the_object_frame(annotated: tuple[Path, Path, Path]) -> None:
    recording, report, out = annotated
    poses = decoded(recording, pose_topic(recording))
    transforms = decoded(out, FRAME_TOPIC)
    assert len(transforms) == len(poses)
    for (_pm, pose), (tm, tf) in zip(poses, transforms, strict=True):
        stamp = pose.header.stamp.sec * 10**9 + pose.header.stamp.nanosec
        assert tm.log_time == stamp == tf.timestamp.seconds * 10**9 + tf.timestamp.nanos
        assert (tf.parent_frame_id, tf.child_frame_id) == (pose.header.frame_id, OBJECT_FRAME)
        assert np.allclose(vec(tf.translation), vec(pose.pose.position), atol=1e-12)
        q = pose.pose.orientation
        qn = np.array([q.x, q.y, q.z, q.w]) / np.linalg.norm([q.x, q.y, q.z, q.w])
        assert np.allclose([tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w], qn,
                           atol=1e-12)
    pose_at = {tm.log_time: tf for tm, tf in transforms}
    for seg, (message, update) in zip(report_segments(report), decoded(out, SCENE_TOPIC),
                                      strict=True):
        body = seg["parameters"].get("point_body")
        on_object = [e for e in update.entities if e.frame_id == OBJECT_FRAME]
        if body is None or seg["constraint"] == "planar":
            assert not on_object
            continue
        (entity,) = on_object
        assert entity.frame_locked
        (sphere,) = entity.spheres
        assert np.allclose(vec(sphere.pose.position), body, atol=1e-12)
        # the body point's trace, world frame: its first point is r + A(q) point_body
        # at the segment's first pose
        (trace,) = next(e for e in update.entities if e.frame_id == "world").lines
        tf = pose_at[message.log_time]
        r, q = vec(tf.translation), np.array([tf.rotation.x, tf.rotation.y, tf.rotation.z,
                                              tf.rotation.w])
        assert np.allclose(vec(trace.points[0]), r + rotate(q, np.array(body)), atol=1e-9)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` rotated by the unit quaternion ``q`` (x, y, z, w)."""
    u, w = q[:3], q[3]
    out: np.ndarray = v + 2 * w * np.cross(u, v) + 2 * np.cross(u, np.cross(u, v))
    return out


def test_segment_events(annotated: tuple[Path, Path, Path]) -> None:
    _, report, out = annotated
    events = decoded(out, SEGMENTS_TOPIC)
    segments = report_segments(report)
    assert len(events) == len(segments)
    for i, (seg, (message, event)) in enumerate(zip(segments, events, strict=True)):
        start = event.start_time.seconds * 10**9 + event.start_time.nanos
        end = event.end_time.seconds * 10**9 + event.end_time.nanos
        assert abs(start - ns(seg["start"])) <= 1000 and abs(end - ns(seg["end"])) <= 1000
        assert message.log_time == start
        meta = {kv.key: kv.value for kv in event.metadata}
        assert meta["segment"] == str(i) and meta["constraint"] == seg["constraint"]
        assert float(meta["confidence"]) == pytest.approx(seg["confidence"]["probability"],
                                                          rel=1e-2)
        assert float(meta["fit_error_mean_m"]) == pytest.approx(seg["fit_error"]["mean"],
                                                                rel=1e-3)
        assert int(meta["n_samples"]) == seg["n_samples"]


def _same_channels(recording: Path, out: Path) -> None:
    """Every original channel's messages byte-identical, same times, same count."""
    before = messages(recording)
    after = messages(out)
    assert set(after) == set(before) | set(NEW_TOPICS)
    for topic, original in before.items():
        copied = after[topic]
        assert len(copied) == len(original)
        assert [(m.log_time, m.publish_time, m.sequence, m.data) for m in copied] == [
            (m.log_time, m.publish_time, m.sequence, m.data) for m in original]
    with recording.open("rb") as f, out.open("rb") as g:
        s0, s1 = make_reader(f).get_summary(), make_reader(g).get_summary()
    assert s0 is not None and s1 is not None
    for ch in s0.channels.values():
        (twin,) = [c for c in s1.channels.values() if c.topic == ch.topic]
        assert (twin.message_encoding, twin.metadata) == (ch.message_encoding, ch.metadata)
        a, b = s0.schemas[ch.schema_id], s1.schemas[twin.schema_id]
        assert (a.name, a.encoding, a.data) == (b.name, b.encoding, b.data)
    assert len(s1.channels) == len(s0.channels) + len(NEW_TOPICS)


def test_original_channels_are_byte_identical(annotated: tuple[Path, Path, Path]) -> None:
    recording, _, out = annotated
    _same_channels(recording, out)
    data = recording.read_bytes()
    # the data section (everything before DataEnd) is the input's, byte for byte
    footer_start = len(data) - 8 - 29
    summary_start = int.from_bytes(data[footer_start + 9:footer_start + 17], "little")
    assert out.read_bytes()[:summary_start - 13] == data[:summary_start - 13]
    with out.open("rb") as f:  # a linear read checks every chunk's and the summary's CRC
        n = sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages())
    assert n == sum(len(v) for v in messages(out).values())


def test_annotated_file_is_still_a_recording(annotated: tuple[Path, Path, Path],
                                             tmp_path: Path) -> None:
    from cgi_infer.io.config import resolve_config
    from cgi_infer.io.readers import open_recording

    recording, _, out = annotated
    cfg = resolve_config(recording)
    a = open_recording(recording).read([cfg.object_pose], [])
    b = open_recording(out).read([cfg.object_pose], [])
    key = cfg.object_pose.key
    assert np.array_equal(a.poses[key].t_ns, b.poses[key].t_ns)
    assert np.array_equal(a.poses[key].position, b.poses[key].position)


def _copy_through_writer(src: Path, dst: Path, **options: Any) -> None:
    """``src`` re-written by the mcap writer with ``options``, plus an attachment and a
    metadata record."""
    with src.open("rb") as f, dst.open("wb") as g:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        writer = Writer(g, **options)
        writer.start(profile="ros2", library="test")
        schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data)
                      for sid, s in summary.schemas.items()}
        channel_ids = {cid: writer.register_channel(c.topic, c.message_encoding,
                                                    schema_ids[c.schema_id], c.metadata)
                       for cid, c in summary.channels.items()}
        writer.add_attachment(create_time=1, log_time=2, name="calibration.txt",
                              media_type="text/plain", data=b"mount: [0, 0, 0]\n")
        writer.add_metadata("session", {"operator": "A", "site": "lab"})
        for _s, ch, m in reader.iter_messages(log_time_order=False):
            writer.add_message(channel_ids[ch.id], m.log_time, m.data, m.publish_time,
                               m.sequence)
        writer.finish()


@pytest.mark.parametrize("options, spliced", [
    ({"enable_data_crcs": True}, True),
    ({"use_chunking": False}, False),
    ({"use_summary_offsets": False, "use_statistics": False}, False),
])
def test_other_writers_files(tmp_path: Path, options: dict[str, Any], spliced: bool) -> None:
    """Attachments and metadata survive; a data-section CRC stays right; a file without
    chunk indexes or repeated channels is rewritten record by record."""
    src, report = sample(tmp_path / "in", "tongs_demo")
    recording = tmp_path / "tongs_demo.mcap"
    shutil.copy(src.with_suffix(".yaml"), tmp_path / "tongs_demo.yaml")
    _copy_through_writer(src, recording, **options)
    out = tmp_path / "out.mcap"
    before = digest(recording)
    result = annotate_recording(recording, report, out)
    assert result.spliced is spliced
    assert digest(recording) == before
    _same_channels(recording, out)
    with out.open("rb") as f:
        reader = make_reader(f)
        attachments = [(a.name, a.media_type, a.data, a.log_time, a.create_time)
                       for a in reader.iter_attachments()]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert attachments == [("calibration.txt", "text/plain", b"mount: [0, 0, 0]\n", 2, 1)]
    assert metadata["session"] == {"operator": "A", "site": "lab"}
    assert metadata["cgi.annotate"]["report"] == "tongs_demo.json"
    with out.open("rb") as f:
        assert sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages()) > 0
    assert len(decoded(out, SCENE_TOPIC)) == 3


def test_forced_rewrite_keeps_the_channels(tmp_path: Path) -> None:
    recording, report = sample(tmp_path, "tongs_demo")
    out = tmp_path / "rewritten.mcap"
    assert not annotate_recording(recording, report, out, rewrite=True).spliced
    _same_channels(recording, out)
    assert len(decoded(out, SCENE_TOPIC)) == 3


def _no_output(folder: Path, out: Path) -> None:
    assert not out.exists()
    assert not [p for p in folder.iterdir() if p.name.startswith(f".{out.name}.")]


def test_a_report_of_another_recording_is_refused(tmp_path: Path) -> None:
    recording, _ = sample(tmp_path, "tongs_demo")
    _, other = sample(tmp_path, "planar")
    out = tmp_path / "out.mcap"
    with pytest.raises(AnnotateError, match=r"planar\.json does not belong to .*tongs_demo"):
        annotate_recording(recording, other, out)
    # same name, times outside the recording
    data = json.loads((SAMPLE_DATA / "expected" / "tongs_demo.json").read_text())
    data["segments"][1]["start"] += 3600.0
    data["segments"][1]["end"] += 3600.0
    shifted = tmp_path / "shifted.json"
    shifted.write_text(json.dumps(data))
    with pytest.raises(AnnotateError, match=r"segment 1 .* outside"):
        annotate_recording(recording, shifted, out)
    _no_output(tmp_path, out)


@pytest.mark.parametrize("stem", ["hinge_ros1", "eraser_wide"])
def test_other_formats_are_refused(tmp_path: Path, stem: str) -> None:
    suffix = ".bag" if stem == "hinge_ros1" else ".csv"
    shutil.copy(SAMPLE_DATA / f"{stem}{suffix}", tmp_path / f"{stem}{suffix}")
    report = tmp_path / f"{stem}.json"
    shutil.copy(SAMPLE_DATA / "expected" / f"{stem}.json", report)
    out = tmp_path / "out.mcap"
    with pytest.raises(AnnotateError, match="annotate needs an MCAP recording"):
        annotate_recording(tmp_path / f"{stem}{suffix}", report, out)
    _no_output(tmp_path, out)


def test_inputs_are_never_the_output(tmp_path: Path) -> None:
    recording, report = sample(tmp_path, "tongs_demo")
    before = digest(recording), digest(report)
    for target in (recording, report, recording.with_suffix(".yaml")):
        with pytest.raises(CgiError, match="refusing to overwrite an input"):
            annotate_recording(recording, report, target)
    link = tmp_path / "link.mcap"
    link.symlink_to(recording)
    assert same_file(link, recording)
    with pytest.raises(CgiError, match="refusing to overwrite"):
        annotate_recording(recording, report, link)
    assert (digest(recording), digest(report)) == before


def test_damaged_inputs(tmp_path: Path) -> None:
    recording, report = sample(tmp_path, "tongs_demo")
    out = tmp_path / "out.mcap"
    data = recording.read_bytes()
    cut = tmp_path / "cut" / "tongs_demo.mcap"
    cut.parent.mkdir()
    cut.write_bytes(data[: len(data) * 2 // 3])
    shutil.copy(recording.with_suffix(".yaml"), cut.with_suffix(".yaml"))
    with pytest.raises(CgiError, match=r"tongs_demo\.mcap"):
        annotate_recording(cut, report, out)
    _no_output(tmp_path, out)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ReportFileError, match=r"bad\.json: not a valid report"):
        annotate_recording(recording, bad, out)
    bad.write_text("[1, 2]")
    with pytest.raises(ReportFileError, match=r"bad\.json: not a cgi report"):
        annotate_recording(recording, bad, out)
    data = json.loads(report.read_text())
    data["segments"][0]["parameters"]["axis_direction_world"] = [0, 0]
    bad.write_text(json.dumps(data | {"recording": "tongs_demo.mcap"}))
    with pytest.raises(ReportFileError,
                       match=r"bad\.json: not a cgi report .*segments\[0\]: .*axis_direction"):
        annotate_recording(recording, bad, out)
    _no_output(tmp_path, out)


def test_an_annotated_file_is_not_annotated_again(tmp_path: Path) -> None:
    recording, report = sample(tmp_path, "tongs_demo")
    first = tmp_path / "a" / "tongs_demo.mcap"
    first.parent.mkdir()
    annotate_recording(recording, report, first)
    with pytest.raises(AnnotateError, match="already has /cgi/"):
        annotate_recording(first, report, tmp_path / "again.mcap")


def test_segments_without_geometry_get_a_label(tmp_path: Path) -> None:
    """``unknown`` and ``static`` segments: a text label only, and their Event."""
    recording, report = sample(tmp_path, "tongs_demo")
    data = json.loads(report.read_text())
    for seg, kind in zip(data["segments"][:2], ("unknown", "static"), strict=True):
        seg.update(constraint=kind, parameters={}, fit_error=None, dof=None)
        seg.pop("confidence", None)
    report.write_text(json.dumps(data))
    out = tmp_path / "out.mcap"
    annotate_recording(recording, report, out)
    updates = decoded(out, SCENE_TOPIC)
    for i, kind in enumerate(("unknown", "static")):
        (entity,) = updates[i][1].entities
        assert not (entity.arrows or entity.cylinders or entity.spheres or entity.lines)
        assert entity.texts[0].text == f"#{i} {kind}"
    meta = {kv.key: kv.value for kv in decoded(out, SEGMENTS_TOPIC)[0][1].metadata}
    assert (meta["constraint"], meta["confidence"], meta["fit_error_mean_m"]) == (
        "unknown", "null", "null")


def test_point_on_line_draws_its_line_and_body_point() -> None:
    """The line is drawn through the report's line point along its direction, spanning the
    body point's slide; the body point rides on the object."""
    from types import SimpleNamespace

    from cgi_infer.core.models.point_on_line import PointOnLineParameters
    from cgi_infer.io.annotate import segment_shapes

    d = np.array([1.0, 2.0, 2.0]) / 3.0
    foot = np.array([0.2, 0.2, -0.3])  # foot @ d == 0
    body = (0.0, 0.0, 0.1)
    slide = np.linspace(-0.1, 0.3, 40)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (40, 1))
    r = foot + slide[:, None] * d - np.array(body)  # identity orientation: r + body on line
    params = PointOnLineParameters(line_direction_world=(d[0], d[1], d[2]),
                                   line_point_world=(foot[0], foot[1], foot[2]),
                                   point_body=body)
    seg = SimpleNamespace(constraint="point_on_line", parameters=params)
    shapes, centre = segment_shapes(seg, "segment 0", r, q)  # type: ignore[arg-type]
    spheres = [s for s in shapes if s.kind == "sphere"]
    assert len(spheres) == 1 and spheres[0].in_object and spheres[0].position == body
    line = [s for s in shapes if s.kind == "line" and len(s.points) == 2]
    assert len(line) == 1
    ends = np.array(line[0].points)
    for end in ends:
        off = end - foot
        assert np.linalg.norm(off - (off @ d) * d) < 1e-12  # on the line
    along = np.sort((ends - foot) @ d)
    assert along[0] < -0.1 and along[1] > 0.3  # covers the slide
    assert abs((centre - foot) @ d - slide.mean()) < 1e-9


def test_screw_draws_an_arrow_on_its_axis() -> None:
    from types import SimpleNamespace

    from cgi_infer.core.models.screw import ScrewParameters
    from cgi_infer.io.annotate import segment_shapes

    d = np.array([2.0, -1.0, 2.0]) / 3.0
    foot = np.array([0.1, 0.2, 0.0])  # foot @ d == 0
    r = foot + np.linspace(0.0, 0.01, 30)[:, None] * d + np.array([0.1, 0.2, 0.0])
    q = np.tile([0.0, 0.0, 0.0, 1.0], (30, 1))
    params = ScrewParameters(axis_direction_world=(d[0], d[1], d[2]),
                             axis_point_world=(foot[0], foot[1], foot[2]),
                             pitch_m_per_rad=0.001)
    seg = SimpleNamespace(constraint="screw", parameters=params)
    shapes, _ = segment_shapes(seg, "segment 0", r, q)  # type: ignore[arg-type]
    (arrow,) = [s for s in shapes if s.kind == "arrow"]
    off = np.array(arrow.position) - foot
    assert np.linalg.norm(off - (off @ d) * d) < 1e-12  # the tail on the axis
    x, y, z, w = arrow.orientation
    x_axis = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])
    assert parallel(x_axis, d) and arrow.size >= 0.2


def test_rigid_draws_its_place_and_free_only_a_label() -> None:
    from types import SimpleNamespace

    from cgi_infer.core.models.free import FreeParameters
    from cgi_infer.core.models.rigid import RigidParameters
    from cgi_infer.io.annotate import segment_shapes

    place = (0.3, -0.2, 0.5)
    r = np.tile(place, (20, 1))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (20, 1))
    seg = SimpleNamespace(constraint="rigid", parameters=RigidParameters(
        position_world=place, rotation_vector_world=(0.0, 0.0, 0.1)))
    shapes, centre = segment_shapes(seg, "segment 0", r, q)  # type: ignore[arg-type]
    (sphere,) = shapes
    assert sphere.kind == "sphere" and not sphere.in_object and sphere.position == place
    path = np.linspace([0.0, 0.0, 0.0], [0.4, 0.2, 0.1], 20)
    seg = SimpleNamespace(constraint="free", parameters=FreeParameters())
    shapes, centre = segment_shapes(seg, "segment 0", path, q)  # type: ignore[arg-type]
    assert shapes == [] and np.allclose(centre, path.mean(axis=0))
