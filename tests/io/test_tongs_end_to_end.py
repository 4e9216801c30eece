"""A simulated tongs recording (two sensors on separately tracked arms, mounted at
different poses, a large pinch) written as MCAP and read back through the public loader
reproduces the simulator's object wrench: the pinch cancels in the sum."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cgi_infer.core.sim.demonstration import simulate_demonstration
from cgi_infer.io.config import config_from_mapping
from cgi_infer.io.demonstrations import write_demonstration
from cgi_infer.io.loading import load_recording


def test_tongs_mcap_reproduces_the_object_wrench(tmp_path: Path) -> None:
    demo = simulate_demonstration(["axial_rotation", "planar"], np.random.default_rng(8))
    assert demo.pinch.max() > 5.0  # a pinch far above the reaction forces
    path = write_demonstration(demo, tmp_path, "tongs", "mcap")
    loaded = load_recording(path, config_from_mapping(demo.config_dict(), str(path)))
    idx = np.searchsorted(demo.truth.t_ns, loaded.samples.t_ns)
    assert np.array_equal(demo.truth.t_ns[idx], loaded.samples.t_ns)
    inner = slice(30, -30)  # away from the ends of the zero-phase filter
    f_err = np.linalg.norm(loaded.samples.force - demo.truth.force[idx], axis=1)[inner]
    n_err = np.linalg.norm(loaded.samples.moment - demo.truth.moment[idx], axis=1)[inner]
    # F/T noise after the low-pass is ~0.005 N / 2e-4 N m per axis; the 5-20 N pinch turns
    # the arms' mocap orientation noise (5e-4 rad) into ~mN / mN m errors that do not
    # cancel; grasp and release steps are smoothed by the low-pass (the 1 % tail).
    assert np.median(f_err) < 0.02 and np.percentile(f_err, 99) < 0.1
    assert np.median(n_err) < 0.005 and np.percentile(n_err, 99) < 0.01


def test_parallel_sensor_threads_give_identical_samples(tmp_path: Path) -> None:
    demo = simulate_demonstration(["prismatic"], np.random.default_rng(9))
    path = write_demonstration(demo, tmp_path, "tongs", "mcap")
    cfg = config_from_mapping(demo.config_dict(), str(path))
    one, two = load_recording(path, cfg, threads=1), load_recording(path, cfg, threads=2)
    assert one.summary == two.summary
    for name in ("t_ns", "position", "quat_xyzw", "velocity", "angular_velocity", "force",
                 "moment"):
        np.testing.assert_array_equal(getattr(one.samples, name), getattr(two.samples, name))
