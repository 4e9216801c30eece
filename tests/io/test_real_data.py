"""Recordings written by real ROS tools (evo's test data), read-only, skipped if absent.

Found at ``../shared/real_data`` beside the repository, or where ``CGI_REAL_DATA`` says.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from cgi_infer.cli.main import main
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.readers import open_recording
from cgi_infer.io.streams import PoseSource

ROOT = Path(os.environ.get("CGI_REAL_DATA", Path(__file__).resolve().parents[3] / "shared"
                           / "real_data"))
EVO = ROOT / "evo"
pytestmark = pytest.mark.skipif(not EVO.is_dir(), reason=f"no real data at {ROOT}")


def _unit(q: np.ndarray) -> None:
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)


def test_ros1_bag_pose_topics() -> None:
    reader = open_recording(EVO / "ROS_example.bag")
    topics = reader.topics()
    assert {t: i.count for t, i in topics.items()} == {
        "groundtruth": 12765, "ORB-SLAM": 8362, "S-PTAM": 5439}
    assert all(i.msgtype.endswith("PoseStamped") for i in topics.values())
    got = reader.read([PoseSource(t) for t in topics], [])
    for topic, n in (("groundtruth", 12765), ("ORB-SLAM", 8362), ("S-PTAM", 5439)):
        s = got.poses[topic]
        assert len(s) == n and s.position.shape == (n, 3)
        _unit(s.quat_xyzw)
        assert np.all(np.isfinite(s.position))
        assert 1.5e18 < s.t_ns[0] < 1.6e18  # epoch stamps of 2017
        assert np.all(np.diff(s.t_ns) > 0)
        # a handheld / vehicle trajectory: metres, not kilometres
        assert float(np.abs(s.position).max()) < 1000.0


def test_ros1_bag_tf() -> None:
    reader = open_recording(EVO / "tf_example.bag")
    assert {t: i.count for t, i in reader.topics().items()} == {"/tf": 517, "/tf_static": 1}
    got = reader.read([PoseSource("/tf", "odom", "base_footprint"),
                       PoseSource("/tf", "odom", "base_link"),
                       PoseSource("/tf", "base_link", "odom")], [])
    direct = got.poses["/tf:odom->base_footprint"]
    chain = got.poses["/tf:odom->base_link"]  # + the static base_footprint -> base_link
    inv = got.poses["/tf:base_link->odom"]
    assert len(direct) == 517 and len(chain) == 517
    _unit(chain.quat_xyzw)
    # a ground robot: planar motion, rotation about z only
    np.testing.assert_allclose(direct.quat_xyzw[:, :2], 0.0, atol=1e-6)
    # composing with the inverse gives the identity
    from cgi_infer.core.rotations import matrices_from_quats_xyzw

    a = matrices_from_quats_xyzw(chain.quat_xyzw)
    b = matrices_from_quats_xyzw(inv.quat_xyzw)
    np.testing.assert_allclose(a @ b, np.broadcast_to(np.eye(3), a.shape), atol=1e-9)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", a, inv.position) + chain.position, 0.0,
                               atol=1e-9)


def test_ros2_sqlite_bag_tf_matches_ros1_bag() -> None:
    r2 = open_recording(EVO / "tf_example")
    assert r2.format == "ros2bag"
    assert {t: i.count for t, i in r2.topics().items()} == {"/tf": 517, "/tf_static": 1}
    src = [PoseSource("/tf", "odom", "base_link")]
    a = r2.read(src, []).poses["/tf:odom->base_link"]
    b = open_recording(EVO / "tf_example.bag").read(src, []).poses["/tf:odom->base_link"]
    np.testing.assert_array_equal(a.t_ns, b.t_ns)
    np.testing.assert_allclose(a.position, b.position, atol=1e-12)


def test_ros2_mcap_odometry_amcl_tf() -> None:
    reader = open_recording(EVO / "nav2_turtlebot.mcap")
    topics = reader.topics()
    assert topics["/odom"].count == 2639 and topics["/tf"].count == 5422
    assert topics["/amcl_pose"].count == 135 and "/tf_static" in topics
    got = reader.read([PoseSource("/odom"), PoseSource("/amcl_pose"),
                       PoseSource("/tf", "odom", "base_link"),
                       PoseSource("/tf", "map", "base_link")], [])
    odom, amcl = got.poses["/odom"], got.poses["/amcl_pose"]
    assert len(odom) == 2639 and len(amcl) == 135
    assert (odom.frame_id, odom.child_frame_id) == ("odom", "base_link")
    assert amcl.frame_id == "map"
    _unit(odom.quat_xyzw)
    # TF odom -> base_link is the same transform the /odom topic publishes
    tf = got.poses["/tf:odom->base_link"]
    common, i, j = np.intersect1d(tf.t_ns, odom.t_ns, return_indices=True)
    assert common.shape[0] > 2000
    np.testing.assert_allclose(tf.position[i], odom.position[j], atol=1e-9)
    # map -> base_link (map -> odom -> base_link) lies near the AMCL estimates
    mb = got.poses["/tf:map->base_link"]
    k = np.clip(np.searchsorted(mb.t_ns, amcl.t_ns), 0, len(mb) - 1)
    inside = (amcl.t_ns >= mb.t_ns[0]) & (amcl.t_ns <= mb.t_ns[-1])
    assert inside.sum() > 100
    err = np.linalg.norm(mb.position[k[inside], :2] - amcl.position[inside, :2], axis=1)
    assert float(np.median(err)) < 0.5


def test_real_data_errors() -> None:
    reader = open_recording(EVO / "ROS_example.bag")
    with pytest.raises(RecordingError, match=r"topic /nope not in .*groundtruth"):
        reader.read([PoseSource("/nope")], [])
    with pytest.raises(RecordingError, match=r"groundtruth .*not usable as a wrench"):
        reader.read([], ["groundtruth"])
    mc = open_recording(EVO / "nav2_turtlebot.mcap")
    with pytest.raises(RecordingError, match=r"/tf .*TFMessage.*pose"):
        mc.read([PoseSource("/tf")], [])
    with pytest.raises(RecordingError, match=r"/odom .*Odometry.*tf"):
        mc.read([PoseSource("/odom", "map", "base_link")], [])


@pytest.mark.parametrize("name", ["ROS_example.bag", "tf_example.bag", "nav2_turtlebot.mcap",
                                  "tf_example"])
def test_cgi_inspect_describes(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(EVO / name), "--json"]) == 0
    desc = json.loads(capsys.readouterr().out)
    counts = {r["topic"]: r["count"] for r in desc["topics"]}
    want = {"ROS_example.bag": {"groundtruth": 12765, "ORB-SLAM": 8362, "S-PTAM": 5439},
            "tf_example.bag": {"/tf": 517, "/tf_static": 1},
            "tf_example": {"/tf": 517, "/tf_static": 1},
            "nav2_turtlebot.mcap": {"/odom": 2639, "/tf": 5422, "/amcl_pose": 135}}[name]
    assert want.items() <= counts.items()
    assert desc["duration"] > 10.0
    assert all(r["rate_hz"] is None or r["rate_hz"] > 0 for r in desc["topics"])
