"""Synchronisation in time blocks (io.frames.sync_blocks, sensors_on_mocap's blocks).

A long recording's sensors are brought onto the mocap stamps block by block, each block
with an overlap of :func:`edge_margin` wrench samples either side for the zero-phase
filter's edge transient to die out. The blocked result must be the whole-array one to
rounding, whatever falls on a block edge (gaps, dropouts), and a recording of one block
must be the whole-array computation itself.
"""

from __future__ import annotations

from dataclasses import replace
from itertools import pairwise

import numpy as np
import pytest
from scipy import signal

from cgi_infer.core.samples import Samples
from cgi_infer.io import frames
from cgi_infer.io.config import ToolConfig
from cgi_infer.io.frames import EDGE_DECAY, edge_margin, sync_blocks
from cgi_infer.io.loading import StreamSummary, samples_from_streams
from cgi_infer.io.streams import PoseStream, RecordingStreams, WrenchStream
from cgi_infer.io.sync import PoseTrack, bracket, bracket_valid, lowpass_sos, steps_within
from tests.io.test_frames import tongs_demo
from tests.io.test_sync import NS, T0, uniform_stamps

FIELDS = ("t_ns", "position", "quat_xyzw", "velocity", "angular_velocity", "force", "moment")


def _arrays(samples: Samples) -> dict[str, np.ndarray]:
    out = {name: getattr(samples, name) for name in FIELDS}
    assert samples.sensors is not None
    out |= {f"sensors.{name}": getattr(samples.sensors, name)
            for name in ("wrench", "rotation", "origin")}
    return out


def _worst_relative(a: Samples, b: Samples) -> float:
    """The largest difference of any array of ``a`` and ``b``, relative to the largest
    magnitude of that array; the valid samples must be the same ones."""
    x, y = _arrays(a), _arrays(b)
    np.testing.assert_array_equal(x["t_ns"], y["t_ns"])
    worst = 0.0
    for name, value in x.items():
        assert value.shape == y[name].shape, name
        scale = float(np.max(np.abs(value))) or 1.0
        worst = max(worst, float(np.max(np.abs(value - y[name]))) / scale)
    return worst


def _outside(t_ns: np.ndarray, lo_s: float, hi_s: float) -> np.ndarray:
    """The stamps not in ``[lo_s, hi_s]`` s after ``T0``."""
    s = (t_ns - T0) / NS
    keep: np.ndarray = (s < lo_s) | (s > hi_s)
    return keep


def _cut_poses(stream: PoseStream, lo_s: float, hi_s: float) -> PoseStream:
    keep = _outside(stream.t_ns, lo_s, hi_s)
    return PoseStream(stream.topic, stream.t_ns[keep], stream.position[keep],
                      stream.quat_xyzw[keep])


def _cut_wrenches(stream: WrenchStream, lo_s: float, hi_s: float) -> WrenchStream:
    keep = _outside(stream.t_ns, lo_s, hi_s)
    return WrenchStream(stream.topic, stream.t_ns[keep], stream.force[keep],
                        stream.torque[keep])


def _holed_tongs() -> tuple[ToolConfig, RecordingStreams]:
    """The 3-s tongs demonstration (1 kHz sensors, 120 Hz mocap) with: the left sensor
    silent over 0.9-1.1 s, the left arm untracked over 1.4-1.5 s and the object untracked
    over 1.95-2.2 s (gaps: no sample there has a value); the right sensor is whole, 3001
    samples, so 1001-sample blocks are cut at 1.0 s and 2.0 s, inside the first and the
    last hole."""
    config, streams = tongs_demo(pinch_n=20.0)
    left = config.sensors[0]
    assert left.body_pose is not None
    w = left.wrench_topic
    streams.wrenches[w] = _cut_wrenches(streams.wrenches[w], 0.9, 1.1)
    streams.poses[left.body_pose.topic] = _cut_poses(streams.poses[left.body_pose.topic], 1.4, 1.5)
    topic = config.object_pose.topic
    streams.poses[topic] = _cut_poses(streams.poses[topic], 1.95, 2.2)
    return config, streams


def _copy(streams: RecordingStreams) -> RecordingStreams:
    return replace(streams, poses=dict(streams.poses), wrenches=dict(streams.wrenches))


def test_one_block_unless_a_stream_is_longer_than_a_block() -> None:
    t_mocap = uniform_stamps(120, 10.0)
    t_w = uniform_stamps(1000, 10.0)
    assert sync_blocks(t_mocap, [t_w], t_w.size) == [(0, t_mocap.size)]
    assert sync_blocks(t_mocap, [t_w[:5], t_w], 10**9) == [(0, t_mocap.size)]
    assert sync_blocks(t_mocap[:1], [t_w], 10) == [(0, 1)]


@pytest.mark.parametrize("block", [1000, 1234, 4999])
def test_blocks_partition_the_mocap_stamps_and_split_the_longest_stream_evenly(
        block: int) -> None:
    t_mocap = uniform_stamps(120, 10.0, 2_000_000)
    t_short, t_long = uniform_stamps(500, 10.0), uniform_stamps(1000, 10.0)
    blocks = sync_blocks(t_mocap, [t_short, t_long], block)
    count = -(-t_long.size // block)
    assert len(blocks) == count
    assert blocks[0][0] == 0 and blocks[-1][1] == t_mocap.size
    assert all(a[1] == b[0] and a[0] < a[1] for a, b in pairwise(blocks))
    # From each block's first stamp to the next block's, about 1/count of the longest
    # stream (within a mocap step's worth); the first block also has the samples before.
    starts = [t_mocap[m0] for m0, _ in blocks[1:]]
    per_block = np.diff(np.searchsorted(t_long, [t_long[0], *starts, t_long[-1] + 1]))
    assert np.all(np.abs(per_block - t_long.size / count) <= 1000 / 120 + 1)


@pytest.mark.parametrize("cutoff_hz", [48.0, 10.0, 2.0])
def test_edge_margin_outlasts_the_filter_transient(cutoff_hz: float) -> None:
    # The impulse response of the low-pass (one pass; the other pass is its mirror) has
    # decayed below EDGE_DECAY of its peak after the margin, and not long before it.
    sos = lowpass_sos(1000.0, cutoff_hz)
    assert sos is not None
    margin = edge_margin(sos)
    impulse = np.zeros(margin + 50)
    impulse[0] = 1.0
    h = np.abs(signal.sosfilt(sos, impulse))
    assert h[margin:].max() < EDGE_DECAY * h.max()
    assert h[margin // 2:margin].max() > 1e3 * EDGE_DECAY * h.max()  # not far too long
    assert edge_margin(None) == 0


def test_blocks_equal_the_whole_array_result() -> None:
    config, streams = tongs_demo(pinch_n=20.0)  # 3001 wrench samples per sensor
    whole, whole_summary = samples_from_streams(_copy(streams), config)
    t_w = streams.wrenches["/ft/left/wrench"].t_ns
    for block, count in ((1001, 3), (500, 7)):  # blocks longer and shorter than the margin
        assert len(sync_blocks(whole.t_ns, [t_w], block)) == count
        blocked, blocked_summary = samples_from_streams(_copy(streams), config,
                                                        block_samples=block)
        assert _worst_relative(whole, blocked) < 1e-12
        assert blocked_summary == whole_summary
    # One block (the default size) is the whole-array computation: the same bits.
    again, _ = samples_from_streams(_copy(streams), config, block_samples=3001)
    assert _worst_relative(whole, again) == 0.0


def test_without_the_overlap_the_block_edges_show(monkeypatch: pytest.MonkeyPatch) -> None:
    # The test above can fail: cut at the edges with no margin (EDGE_DECAY = 1: the filter
    # order only), the filter's edge transients reach the blocks' own samples.
    config, streams = tongs_demo(pinch_n=20.0)
    whole, _ = samples_from_streams(_copy(streams), config)
    monkeypatch.setattr(frames, "EDGE_DECAY", 1.0)
    cut, _ = samples_from_streams(_copy(streams), config, block_samples=500)
    assert _worst_relative(whole, cut) > 1e-6


@pytest.mark.parametrize("block", [1001, 700, 333])
@pytest.mark.parametrize("threads", [1, 2])
def test_gaps_and_dropouts_across_block_edges(block: int, threads: int) -> None:
    config, streams = _holed_tongs()
    whole, whole_summary = samples_from_streams(_copy(streams), config)
    blocked, blocked_summary = samples_from_streams(_copy(streams), config, threads,
                                                    block_samples=block)
    left, right = (streams.wrenches[s.wrench_topic] for s in config.sensors)
    assert len(right) == 3001 and len(left) < len(right)  # two clocks: two groups
    t_obj = streams.poses[config.object_pose.topic].t_ns
    edges = [(t_obj[m0] - T0) / NS for m0, _ in sync_blocks(t_obj, [left.t_ns, right.t_ns],
                                                            block)[1:]]
    if block == 1001:  # the edges fall in the left sensor's dropout and the mocap gap
        assert len(edges) == 2 and 0.9 < edges[0] < 1.1 and edges[1] == pytest.approx(
            (t_obj[np.searchsorted(t_obj, T0 + 2.2 * NS)] - T0) / NS)
    assert whole_summary.n_excluded > 0 and whole_summary.excluded_reasons["no_wrench"] > 0
    assert _worst_relative(whole, blocked) < 1e-12
    assert blocked_summary == whole_summary


def test_release_gives_up_the_streams_and_changes_nothing() -> None:
    config, streams = _holed_tongs()
    kept, summary = samples_from_streams(_copy(streams), config, block_samples=700)
    given = _copy(streams)
    released, released_summary = samples_from_streams(given, config, block_samples=700,
                                                      release=True)
    assert not given.poses and not given.wrenches
    assert _worst_relative(kept, released) == 0.0
    assert isinstance(released_summary, StreamSummary) and released_summary == summary


@pytest.mark.parametrize(("lo_s", "hi_s"), [(0.4, 0.9), (0.0, 0.3), (1.7, 2.0), (-0.5, 0.01)])
def test_a_pose_window_brackets_and_interpolates_as_the_whole_track(lo_s: float,
                                                                    hi_s: float) -> None:
    # A 120 Hz track with a gap (0.6-0.8 s): queries at 1 kHz between lo_s and hi_s.
    config, streams = tongs_demo(duration_s=2.0)
    raw = streams.poses[config.object_pose.topic]
    track = PoseTrack(_cut_poses(raw, 0.6, 0.8), 50_000_000)
    t = uniform_stamps(1000, 2.6, -300_000_000)
    t = t[(t >= T0 + lo_s * NS) & (t <= T0 + hi_s * NS)]
    part = track.window(int(t[0]), int(t[-1]))
    assert len(part.stream) < len(track.stream)
    start = int(np.searchsorted(track.stream.t_ns, part.stream.t_ns[0]))
    whole, local = track.bracket(t), part.bracket(t)
    np.testing.assert_array_equal(local.valid, whole.valid)
    assert whole.valid.any()
    if lo_s < 0.0 or lo_s < 0.6 < hi_s:  # queries before the track or in its gap
        assert not whole.valid.all()
    ok = whole.valid
    np.testing.assert_array_equal(local.lower[ok] + start, whole.lower[ok])
    np.testing.assert_array_equal(local.fraction[ok], whole.fraction[ok])
    np.testing.assert_array_equal(part.position_at(local), track.position_at(whole))
    np.testing.assert_array_equal(part.quat_rows_at(local)[:, ok],
                                  track.quat_rows_at(whole)[:, ok])


def test_bracket_valid_is_the_brackets_valid() -> None:
    # Jittered source stamps with gaps, queries with exact hits on either side of a gap,
    # before and after the source: the same mask as locating every query.
    rng = np.random.default_rng(5)
    t_src = np.cumsum(rng.integers(5, 15, 400)) * 1_000_000
    step_ok = steps_within(t_src, 12_000_000)
    assert 5 < np.count_nonzero(~step_ok) < 200
    t_query = np.unique(np.concatenate([
        rng.integers(t_src[0] - 50_000_000, t_src[-1] + 50_000_000, 3000), t_src[::3]]))
    want = bracket(t_src, t_query, step_ok).valid
    assert want.any() and not want.all()
    np.testing.assert_array_equal(bracket_valid(t_src, t_query, step_ok), want)
    for t_one in (t_src[:1], t_src[:0]):
        np.testing.assert_array_equal(bracket_valid(t_one, t_query, step_ok[:0]),
                                      bracket(t_one, t_query, step_ok[:0]).valid)
