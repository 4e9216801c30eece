"""Reader throughput: cgi's MCAP fast path vs ``mcap_ros2.reader.read_ros2_messages``.

Writes an MCAP of PoseStamped + WrenchStamped messages (half each, zstd chunks) in a
temporary directory, then, in this one run, times

* cgi: ``McapReader(path).read(...)`` from disk to columnar arrays (open, read,
  decompress, record walk, structured-view decode), best of ``--repeat`` runs;
* the library: iterating ``read_ros2_messages`` over the same file, decoding every
  message (and touching one field of each so nothing is lazily skipped);

checks both give the same values, and prints both rates and their ratio. Issue 3 asks
for >= 1,000,000 msg/s and >= 10x.

Unless ``--no-bag``, the same for a ROS 1 bag of ``--bag-messages`` messages (rosbags'
writer, uncompressed 1 MiB chunks, as ``rosbag record`` writes by default): cgi's own
reader (``Ros1BagReader``, best of ``--repeat``) against the rosbags path it replaced
(``RosbagsRos1BagReader``: ``rosbags.highlevel.AnyReader`` message by message, the same
decoder after it), both from disk to the same columnar arrays.

    python benchmarks/bench_readers.py [--messages 500000] [--repeat 3]
        [--bag-messages 500000] [--no-bag]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from cgi_infer.io.readers import McapReader
from cgi_infer.io.streams import PoseSource, PoseStream, WrenchStream
from cgi_infer.io.writers import write_mcap_ros2, write_ros1_bag


def make_streams(n: int) -> tuple[PoseStream, WrenchStream]:
    """Pose and wrench streams of ``n`` messages each (random values, 1 kHz stamps)."""
    rng = np.random.default_rng(7)
    t = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    pose = PoseStream("/mocap/object/pose", t, rng.normal(size=(n, 3)), q, frame_id="world")
    wrench = WrenchStream("/ft/wrench", t + 250_000, rng.normal(size=(n, 3)),
                          rng.normal(size=(n, 3)), frame_id="ft_sensor")
    return pose, wrench


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=500_000, help="total messages")
    ap.add_argument("--repeat", type=int, default=3, help="runs of the cgi reader (best)")
    ap.add_argument("--bag-messages", type=int, default=500_000,
                    help="total messages of the ROS 1 bag")
    ap.add_argument("--no-bag", action="store_true", help="skip the ROS 1 bag figure")
    args = ap.parse_args()
    n = args.messages // 2
    pose, wrench = make_streams(n)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        t0 = time.perf_counter()
        write_mcap_ros2(path, [pose], [wrench], encoder="numpy")
        print(f"wrote {2 * n} messages, {path.stat().st_size / 1e6:.1f} MB "
              f"in {time.perf_counter() - t0:.1f} s")

        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            streams = McapReader(path).read([PoseSource(pose.topic)], [wrench.topic])
            best = min(best, time.perf_counter() - t0)
        got_p = streams.poses[pose.topic]
        got_w = streams.wrenches[wrench.topic]
        assert np.array_equal(got_p.t_ns, pose.t_ns) and np.array_equal(got_w.t_ns, wrench.t_ns)
        assert np.array_equal(got_p.position, pose.position)
        assert np.array_equal(got_w.torque, wrench.torque)

        from mcap_ros2.reader import read_ros2_messages

        t0 = time.perf_counter()
        count = 0
        checksum = 0.0
        lib_px = np.empty(n)
        k = 0
        for m in read_ros2_messages(str(path)):
            msg = m.ros_msg
            count += 1
            if m.channel.topic == pose.topic:
                lib_px[k] = msg.pose.position.x
                k += 1
            else:
                checksum += msg.wrench.force.x
        lib = time.perf_counter() - t0
        assert count == 2 * n and k == n
        assert np.array_equal(lib_px, pose.position[:, 0])
        assert np.isclose(checksum, float(np.sum(wrench.force[:, 0])))

    fast_rate = 2 * n / best
    lib_rate = count / lib
    print(f"cgi fast path : {fast_rate:12,.0f} msg/s  ({best:.3f} s)")
    print(f"mcap_ros2     : {lib_rate:12,.0f} msg/s  ({lib:.3f} s)")
    print(f"ratio         : {fast_rate / lib_rate:12.1f} x")
    ok = fast_rate >= 1e6 and fast_rate >= 10 * lib_rate
    print("targets (>= 1e6 msg/s, >= 10x):", "met" if ok else "NOT met")
    if not args.no_bag:
        bag_figure(args.bag_messages // 2, args.repeat)


def bag_figure(n: int, repeat: int) -> None:
    """cgi's ROS 1 bag reader against the rosbags path on one bag of ``2 n`` messages."""
    from cgi_infer.io.readers import Ros1BagReader
    from cgi_infer.io.readers.bag import RosbagsRos1BagReader

    pose, wrench = make_streams(n)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.bag"
        t0 = time.perf_counter()
        write_ros1_bag(path, [pose], [wrench])
        print(f"wrote a ROS 1 bag of {2 * n} messages, {path.stat().st_size / 1e6:.1f} MB "
              f"in {time.perf_counter() - t0:.1f} s")
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            ours = Ros1BagReader(path).read([PoseSource(pose.topic)], [wrench.topic])
            best = min(best, time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref = RosbagsRos1BagReader(path).read([PoseSource(pose.topic)], [wrench.topic])
        lib = time.perf_counter() - t0
    for a, b in ((ours.poses[pose.topic], ref.poses[pose.topic]),
                 (ours.wrenches[wrench.topic], ref.wrenches[wrench.topic])):
        assert np.array_equal(a.t_ns, b.t_ns)
    assert np.array_equal(ours.poses[pose.topic].position, pose.position)
    assert np.array_equal(ours.wrenches[wrench.topic].torque, wrench.torque)
    print(f"cgi ROS 1 bag : {2 * n / best:12,.0f} msg/s  ({best:.3f} s)")
    print(f"rosbags path  : {2 * n / lib:12,.0f} msg/s  ({lib:.3f} s)")
    print(f"ratio         : {lib / best:12.1f} x")


if __name__ == "__main__":
    main()
