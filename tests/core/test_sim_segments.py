"""Tests of the single-segment constraint simulator, checked from first principles.

Rotations are recomputed here with scipy (independent of ``cgi_infer.core.rotations``);
constraint geometry and reaction spaces are written out directly from the physics.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cgi_infer.core.constraint_types import PAPER_CONSTRAINT_TYPES
from cgi_infer.core.errors import CoreError
from cgi_infer.core.sim import (
    CONSTRAINT_TYPES,
    DOF,
    NoiseModel,
    SimulatedSegment,
    SimulationOptions,
    random_direction,
    simulate_segment,
)
from tests.contract import CONTRACT_PARAMETERS

SEEDS = (0, 1, 7, 2024)
QUIET = SimulationOptions(noise=NoiseModel.none())
DEG = np.pi / 180.0


def _sim(constraint: str, seed: int, options: SimulationOptions = QUIET) -> SimulatedSegment:
    return simulate_segment(constraint, np.random.default_rng(seed), options)


def _matrices(quat_xyzw: np.ndarray) -> np.ndarray:
    return np.asarray(Rotation.from_quat(quat_xyzw).as_matrix(), dtype=np.float64)


def _vec(seg: SimulatedSegment, key: str) -> np.ndarray:
    value = seg.params[key]
    assert isinstance(value, list)
    return np.array(value)


def _scalar(seg: SimulatedSegment, key: str) -> float:
    value = seg.params[key]
    assert isinstance(value, float)
    return value


def _distance_to_line(x: np.ndarray, point: np.ndarray, axis: np.ndarray) -> np.ndarray:
    d = x - point
    return np.asarray(np.linalg.norm(d - np.outer(d @ axis, axis), axis=1), dtype=np.float64)


def _relative_rotvecs(a: np.ndarray) -> np.ndarray:
    """World-frame rotation vectors of ``A_i A_0^T``, ``(n, 3)``."""
    rel = np.einsum("nij,kj->nik", a, a[0])
    return np.asarray(Rotation.from_matrix(rel).as_rotvec(), dtype=np.float64)


def _assert_rotation_about(a: np.ndarray, axis: np.ndarray) -> None:
    rv = _relative_rotvecs(a)
    np.testing.assert_allclose(np.cross(rv, axis), 0.0, atol=1e-9)


EXPECTED_KEYS = CONTRACT_PARAMETERS


def _check_geometry(seg: SimulatedSegment) -> None:
    """The constraint holds for the noise-free truth, with the documented parameters."""
    tr = seg.truth
    r = tr.position
    a = _matrices(tr.quat_xyzw)
    c = seg.constraint
    assert set(seg.params) == EXPECTED_KEYS[c]
    tol = 1e-9
    if c == "free":  # nothing constrains it: it moves and turns in every direction
        spread = np.linalg.svd(r - r.mean(axis=0), compute_uv=False) / np.sqrt(len(r))
        turns = np.linalg.svd(_relative_rotvecs(a), compute_uv=False) / np.sqrt(len(r))
        assert spread[2] > 5e-3 and turns[2] > 2.0 * DEG
    elif c == "rigid":  # held at its place: the pose never changes
        np.testing.assert_allclose(r, np.tile(_vec(seg, "position_world"), (len(r), 1)),
                                   atol=1e-12)
        held = Rotation.from_rotvec(_vec(seg, "rotation_vector_world")).as_matrix()
        np.testing.assert_allclose(a, np.tile(held, (len(r), 1, 1)), atol=1e-12)
    elif c == "fixed_point":
        p, s = _vec(seg, "point_world"), _vec(seg, "point_body")
        assert np.max(np.linalg.norm(r + a @ s - p, axis=1)) < tol
    elif c == "point_on_plane":
        n, d = _vec(seg, "plane_normal_world"), _scalar(seg, "plane_offset")
        s = _vec(seg, "point_body")
        assert abs(np.linalg.norm(n) - 1.0) < 1e-12
        assert np.max(np.abs((r + a @ s) @ n - d)) < tol
    elif c == "planar":
        n, d = _vec(seg, "plane_normal_world"), _scalar(seg, "plane_offset")
        tb = _vec(seg, "normal_body")
        assert abs(np.linalg.norm(n) - 1.0) < 1e-12
        assert np.max(np.abs(r @ n - d)) < tol
        np.testing.assert_allclose(np.einsum("nji,j->ni", a, n), np.tile(tb, (len(r), 1)),
                                   atol=1e-12)
        _assert_rotation_about(a, n)
    elif c == "point_on_line":
        d, p = _vec(seg, "line_direction_world"), _vec(seg, "line_point_world")
        s = _vec(seg, "point_body")
        assert abs(np.linalg.norm(d) - 1.0) < 1e-12
        assert abs(p @ d) < 1e-12  # the foot of the perpendicular from the world origin
        assert np.max(_distance_to_line(r + a @ s, p, d)) < tol
    else:
        axis, p = _vec(seg, "axis_direction_world"), _vec(seg, "axis_point_world")
        assert abs(np.linalg.norm(axis) - 1.0) < 1e-12
        assert abs(p @ axis) < 1e-12  # the foot of the perpendicular from the world origin
        if c == "prismatic":
            assert np.max(_distance_to_line(r, p, axis)) < tol
            assert np.max(np.abs(a - a[0])) < 1e-12
        elif c == "screw":
            pitch = _scalar(seg, "pitch_m_per_rad")
            _assert_rotation_about(a, axis)
            # the body origin stays at its distance from the axis ...
            dist = _distance_to_line(r, p, axis)
            assert np.max(np.abs(dist - dist[0])) < tol
            # ... and advances along it by the pitch times the turn about it
            turn = np.unwrap(_relative_rotvecs(a) @ axis)  # continuous over the turns
            rel = np.einsum("nij,kj->nik", a, a[0])
            along = np.einsum("nij,j->ni", rel, r[0] - p) + np.outer(pitch * turn, axis)
            np.testing.assert_allclose(r - p, along, atol=1e-9)
            assert 3e-3 <= abs(2 * np.pi * pitch) <= 10e-3  # the lead, m per turn
        elif c == "concentric_cylinder":
            s = _vec(seg, "point_body")
            s_world = a @ s
            assert np.max(_distance_to_line(r + s_world, p, axis)) < tol
            assert np.max(np.abs(s_world @ axis)) < tol
            _assert_rotation_about(a, axis)
        else:  # axial_rotation
            radius = _scalar(seg, "radius")
            assert np.max(np.abs(_distance_to_line(r, p, axis) - radius)) < tol
            _assert_rotation_about(a, axis)
            # r_i - p = (A_i A_0^T)(r_0 - p): rotation about the axis through p
            rel = np.einsum("nij,kj->nik", a, a[0])
            np.testing.assert_allclose(r - p, np.einsum("nij,j->ni", rel, r[0] - p), atol=tol)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
def test_truth_satisfies_constraint_geometry(constraint: str, seed: int) -> None:
    seg = _sim(constraint, seed)
    assert seg.constraint == constraint
    _check_geometry(seg)


@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
def test_start_pose_is_honoured(constraint: str) -> None:
    rng = np.random.default_rng(99)
    r0 = rng.normal(size=3)
    q0 = rng.normal(size=4)
    q0 /= np.linalg.norm(q0)
    seg = simulate_segment(constraint, np.random.default_rng(5), QUIET, start_pose=(r0, q0))
    np.testing.assert_allclose(seg.truth.position[0], r0, atol=1e-12)
    np.testing.assert_allclose(seg.truth.quat_xyzw[0], q0, atol=1e-12)
    _check_geometry(seg)


@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
def test_velocities_match_finite_differences(constraint: str) -> None:
    dense = replace(QUIET, rate_hz=2000.0)  # 0.5 ms steps: central differences err ~1e-6
    seg = _sim(constraint, 3, dense)
    tr = seg.truth
    if constraint == "rigid":  # held still: no velocity at all
        assert np.all(tr.velocity == 0.0) and np.all(tr.angular_velocity == 0.0)
        return
    t = (tr.t_ns - tr.t_ns[0]) * 1e-9
    dt = t[2:] - t[:-2]
    v_fd = (tr.position[2:] - tr.position[:-2]) / dt[:, None]
    a = _matrices(tr.quat_xyzw)
    step = Rotation.from_matrix(np.einsum("nij,nkj->nik", a[2:], a[:-2])).as_rotvec()
    w_fd = step / dt[:, None]
    v, w = tr.velocity[1:-1], tr.angular_velocity[1:-1]
    assert np.max(np.abs(v)) > 0.02  # the object does move
    assert np.max(np.abs(v_fd - v)) < 2e-6
    assert np.max(np.abs(w_fd - w)) < 1e-5
    # at rest at both ends
    assert np.max(np.abs(tr.velocity[[0, -1]])) < 1e-12
    assert np.max(np.abs(tr.angular_velocity[[0, -1]])) < 1e-12


def _check_reaction_space(seg: SimulatedSegment) -> None:
    """The carried wrench lies in the constraint's reaction space (written from physics)."""
    f, m = seg.carried_force, seg.carried_moment
    r = seg.truth.position
    a = _matrices(seg.truth.quat_xyzw)
    c = seg.constraint
    tol = 1e-12
    if c == "free":  # nothing touches it: nothing carried
        assert np.all(f == 0.0) and np.all(m == 0.0)
        return
    if c == "rigid":  # the fixture carries any wrench: pushes in every direction
        assert np.linalg.matrix_rank(f - f.mean(axis=0)) == 3
        assert np.linalg.matrix_rank(m - m.mean(axis=0)) == 3
    elif c == "fixed_point":
        p = _vec(seg, "point_world")
        np.testing.assert_allclose(m, np.cross(p - r, f), atol=tol)  # any force through P
    elif c == "point_on_plane":
        n, s = _vec(seg, "plane_normal_world"), _vec(seg, "point_body")
        np.testing.assert_allclose(np.cross(f, n), 0.0, atol=tol)  # normal force ...
        np.testing.assert_allclose(m, np.cross(a @ s, f), atol=tol)  # ... at the contact
        assert np.all(f @ n < 0.0)  # pressing into the surface
    elif c == "planar":
        n = _vec(seg, "plane_normal_world")
        np.testing.assert_allclose(np.cross(f, n), 0.0, atol=tol)  # force along n
        np.testing.assert_allclose(m @ n, 0.0, atol=tol)  # moments perpendicular to n
        assert np.all(f @ n < 0.0)
    elif c == "point_on_line":
        d, s = _vec(seg, "line_direction_world"), _vec(seg, "point_body")
        np.testing.assert_allclose(f @ d, 0.0, atol=tol)  # forces normal to the line ...
        np.testing.assert_allclose(m, np.cross(a @ s, f), atol=tol)  # ... at the point
    else:
        axis, p = _vec(seg, "axis_direction_world"), _vec(seg, "axis_point_world")
        if c == "prismatic":
            np.testing.assert_allclose(f @ axis, 0.0, atol=tol)
            assert np.min(np.linalg.norm(m, axis=1)) > 0.0
        elif c == "concentric_cylinder":
            s_world = a @ _vec(seg, "point_body")
            np.testing.assert_allclose(f @ axis, 0.0, atol=tol)
            np.testing.assert_allclose((m - np.cross(s_world, f)) @ axis, 0.0, atol=tol)
        elif c == "screw":
            # the axial moment about the axis is -pitch times the axial force
            pitch = _scalar(seg, "pitch_m_per_rad")
            np.testing.assert_allclose((m - np.cross(p - r, f)) @ axis, -pitch * (f @ axis),
                                       atol=tol)
            assert np.min(np.abs(f @ axis)) >= 0.0 and np.max(np.abs(f @ axis)) > 0.1
        else:
            np.testing.assert_allclose((m - np.cross(p - r, f)) @ axis, 0.0, atol=tol)
    # a real, non-trivial load
    assert np.mean(np.linalg.norm(f, axis=1)) > 0.2 * QUIET.reaction_force_n


@pytest.mark.parametrize("seed", SEEDS[:3])
@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
def test_carried_wrench_does_no_work_and_is_a_reaction(constraint: str, seed: int) -> None:
    seg = _sim(constraint, seed)
    tr = seg.truth
    power = np.einsum("ni,ni->n", tr.velocity, seg.carried_force) + np.einsum(
        "ni,ni->n", tr.angular_velocity, seg.carried_moment)
    scale = np.max(np.abs(tr.velocity)) * 3.0 + np.max(np.abs(tr.angular_velocity)) * 1.0
    assert np.max(np.abs(power)) < 1e-13 * max(scale, 1.0) * 10
    _check_reaction_space(seg)


@pytest.mark.parametrize("gravity", [True, False])
@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
def test_applied_wrench_balances_gravity_and_friction(constraint: str, gravity: bool) -> None:
    opts = replace(QUIET, gravity=gravity, gravity_vector=(0.3, -0.2, -9.7))
    seg = _sim(constraint, 11, opts)
    tr = seg.truth
    assert tr.force is not None and tr.moment is not None
    assert seg.friction_force is not None and seg.friction_moment is not None
    lo, hi = opts.mass_range_kg
    assert lo <= seg.mass_kg <= hi
    weight = seg.mass_kg * np.array(opts.gravity_vector) if gravity else np.zeros(3)
    com_world = _matrices(tr.quat_xyzw) @ seg.com_body
    np.testing.assert_allclose(tr.force - seg.carried_force - seg.friction_force,
                               -np.tile(weight, (len(tr), 1)), atol=1e-12)
    np.testing.assert_allclose(tr.moment - seg.carried_moment - seg.friction_moment,
                               -np.cross(com_world, weight), atol=1e-12)
    if constraint == "free":  # no contact, no friction: the tool holds the weight only
        assert np.all(seg.friction_force == 0.0) and np.all(seg.friction_moment == 0.0)
        return

    # friction balance: along +v / +omega, bounded, full while moving, zero at rest
    for fr, vel, mag, ramp in (
        (seg.friction_force, tr.velocity, opts.friction_force_n, opts.friction_ramp_speed_mps),
        (seg.friction_moment, tr.angular_velocity, opts.friction_moment_nm,
         opts.friction_ramp_angular_speed_radps),
    ):
        speed = np.linalg.norm(vel, axis=1)
        size = np.linalg.norm(fr, axis=1)
        assert np.all(size <= mag * (1 + 1e-12))
        assert np.all(np.einsum("ni,ni->n", fr, vel) >= 0.0)
        np.testing.assert_allclose(np.cross(fr, vel), 0.0, atol=1e-12)
        fast = speed > 10.0 * ramp
        assert np.all(size[fast] > 0.99 * mag)
        assert np.all(size[speed == 0.0] == 0.0)
        assert size[0] < 1e-12 * mag and size[-1] < 1e-12 * mag  # starts and ends at rest


@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
def test_reproducible_and_seed_dependent(constraint: str) -> None:
    a = simulate_segment(constraint, np.random.default_rng(42))
    b = simulate_segment(constraint, np.random.default_rng(42))
    c = simulate_segment(constraint, np.random.default_rng(43))
    assert a.params == b.params
    for name in ("t_ns", "position", "quat_xyzw", "velocity", "angular_velocity", "force",
                 "moment"):
        assert np.array_equal(getattr(a.truth, name), getattr(b.truth, name))
        assert np.array_equal(getattr(a.samples, name), getattr(b.samples, name))
    assert a.params != c.params or constraint == "free"  # the free model has none
    assert not np.allclose(a.truth.position, c.truth.position)
    # the noise is drawn after the geometry: the same seed gives the same truth without noise
    quiet = simulate_segment(constraint, np.random.default_rng(42), QUIET)
    assert np.array_equal(quiet.truth.position, a.truth.position)
    assert quiet.params == a.params


def test_time_base() -> None:
    opts = replace(QUIET, rate_hz=120.0, duration_s=6.0, start_ns=1_700_000_000_123_456_789)
    seg = _sim("planar", 0, opts)
    t = seg.truth.t_ns
    assert t.dtype == np.int64 and t.shape == (720,)
    assert t[0] == opts.start_ns
    steps = np.diff(t)
    assert np.all(np.abs(steps - 1e9 / 120.0) <= 1.0)
    assert np.array_equal(seg.samples.t_ns, t)


@pytest.mark.parametrize("constraint", CONSTRAINT_TYPES)
def test_noise_statistics(constraint: str) -> None:
    noise = NoiseModel()
    opts = SimulationOptions(noise=noise, rate_hz=500.0)  # 3000 samples
    seg = _sim(constraint, 8, opts)
    tr, sm = seg.truth, seg.samples
    assert tr.force is not None and sm.force is not None
    assert tr.moment is not None and sm.moment is not None
    pairs = (
        (sm.position - tr.position, noise.position_m),
        (sm.velocity - tr.velocity, noise.velocity_mps),
        (sm.angular_velocity - tr.angular_velocity, noise.angular_velocity_radps),
        (sm.force - tr.force, noise.force_n),
        (sm.moment - tr.moment, noise.moment_nm),
        ((Rotation.from_quat(sm.quat_xyzw) * Rotation.from_quat(tr.quat_xyzw).inv()).as_rotvec(),
         noise.orientation_rad),
    )
    for err, sigma in pairs:
        std = err.std(axis=0)
        assert np.all(np.abs(std / sigma - 1.0) < 0.1), (std, sigma)
        assert np.all(np.abs(err.mean(axis=0)) < 4.0 * sigma / np.sqrt(len(err)))
    np.testing.assert_allclose(np.linalg.norm(sm.quat_xyzw, axis=1), 1.0, atol=1e-12)
    assert np.all(np.einsum("ni,ni->n", sm.quat_xyzw[1:], sm.quat_xyzw[:-1]) > 0.0)


def test_no_noise_means_samples_equal_truth() -> None:
    seg = _sim("point_on_plane", 4)
    for name in ("position", "velocity", "angular_velocity", "force", "moment"):
        assert np.array_equal(getattr(seg.samples, name), getattr(seg.truth, name))
    np.testing.assert_allclose(seg.samples.quat_xyzw, seg.truth.quat_xyzw, atol=1e-15)


def _signed_angles(a: np.ndarray, axis: np.ndarray) -> np.ndarray:
    return np.unwrap(_relative_rotvecs(a) @ axis)


@pytest.mark.parametrize("seed", SEEDS)
def test_motion_excites_the_geometry(seed: int) -> None:
    """The amplitudes the brief asks for, measured on the truth."""
    def span(x: np.ndarray) -> float:
        return float(np.ptp(x))

    seg = _sim("axial_rotation", seed)
    ang = _signed_angles(_matrices(seg.truth.quat_xyzw), _vec(seg, "axis_direction_world"))
    assert 30 * DEG - 1e-9 <= span(ang) <= 90 * DEG + 1e-9

    seg = _sim("prismatic", seed)
    travel = (seg.truth.position - seg.truth.position[0]) @ _vec(seg, "axis_direction_world")
    assert 0.08 - 1e-9 <= span(travel) <= 0.25 + 1e-9

    seg = _sim("screw", seed)
    ang = _signed_angles(_matrices(seg.truth.quat_xyzw), _vec(seg, "axis_direction_world"))
    assert 150 * DEG <= span(ang) <= 750 * DEG  # the steady turn, give or take the wobble
    advance = (seg.truth.position - seg.truth.position[0]) @ _vec(seg, "axis_direction_world")
    assert span(advance) >= 0.5 * 3e-3 - 1e-12  # at least half a turn of a 3 mm lead

    seg = _sim("concentric_cylinder", seed)
    axis = _vec(seg, "axis_direction_world")
    a = _matrices(seg.truth.quat_xyzw)
    assert 40 * DEG - 1e-9 <= span(_signed_angles(a, axis)) <= 120 * DEG + 1e-9
    s_star = seg.truth.position + a @ _vec(seg, "point_body")
    assert 0.05 - 1e-9 <= span(s_star @ axis) <= 0.15 + 1e-9

    seg = _sim("planar", seed)
    n = _vec(seg, "plane_normal_world")
    a = _matrices(seg.truth.quat_xyzw)
    assert 30 * DEG - 1e-9 <= span(_signed_angles(a, n)) <= 90 * DEG + 1e-9
    d = seg.truth.position - seg.truth.position.mean(axis=0)
    sv = np.linalg.svd(d, compute_uv=False)
    assert sv[2] < 1e-9 * sv[0]  # in the plane
    assert sv[1] / np.sqrt(len(d)) > 0.01  # both in-plane directions move (rms > 1 cm)
    diameter = np.max(np.linalg.norm(d[:, None, :] - d[None, :, :], axis=2))
    assert 0.10 - 1e-9 <= diameter <= 0.25 * np.sqrt(2.0) + 1e-9

    for constraint, lo, hi in (("fixed_point", 25, 40), ("point_on_plane", 20, 35)):
        seg = _sim(constraint, seed)
        tilt = np.max(np.abs(_relative_rotvecs(_matrices(seg.truth.quat_xyzw))), axis=0)
        assert np.all(tilt >= lo * DEG - 1e-9) and np.all(tilt <= hi * DEG + 1e-9), tilt
    contact = seg.truth.position + _matrices(seg.truth.quat_xyzw) @ _vec(seg, "point_body")
    assert np.max(np.linalg.norm(contact - contact[0], axis=1)) > 0.05 / 2


def test_directions_cover_generic_vertical_and_horizontal() -> None:
    rng = np.random.default_rng(0)
    d = np.array([random_direction(rng) for _ in range(400)])
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    vertical = np.abs(d[:, 2]) > np.cos(5 * DEG)
    horizontal = np.abs(d[:, 2]) < np.sin(5 * DEG)
    generic = np.max(np.abs(d), axis=1) < np.cos(15 * DEG)
    assert vertical.mean() > 0.1 and horizontal.mean() > 0.1 and generic.mean() > 0.4
    assert np.any(d[vertical, 2] > 0) and np.any(d[vertical, 2] < 0)


def test_workspace_and_offsets() -> None:
    for seed in range(20):
        seg = _sim("fixed_point", seed)
        dist = np.linalg.norm(_vec(seg, "point_world"))
        assert 0.15 < dist < 1.05
        assert 0.02 - 1e-12 <= np.linalg.norm(_vec(seg, "point_body")) <= 0.15 + 1e-12
        assert np.linalg.norm(seg.com_body) <= 0.05 + 1e-12


def test_point_on_plane_object_starts_on_the_outward_side() -> None:
    for seed in range(10):
        seg = _sim("point_on_plane", seed)
        n, d = _vec(seg, "plane_normal_world"), _scalar(seg, "plane_offset")
        assert seg.truth.position[0] @ n - d > 0.0


def test_constants_and_errors() -> None:
    assert set(DOF) == set(CONSTRAINT_TYPES) and CONSTRAINT_TYPES[:6] == PAPER_CONSTRAINT_TYPES
    assert DOF["fixed_point"] == 3 and DOF["point_on_plane"] == 5
    assert DOF["concentric_cylinder"] == 2 and DOF["planar"] == 3
    assert DOF["prismatic"] == 1 and DOF["axial_rotation"] == 1
    assert DOF["point_on_line"] == 4 and DOF["screw"] == 1
    with pytest.raises(CoreError, match="hinge"):
        _sim("hinge", 0)
    with pytest.raises(CoreError, match="rate_hz"):
        _sim("planar", 0, replace(QUIET, rate_hz=0.0))
    with pytest.raises(CoreError, match="start_pose"):
        simulate_segment("planar", np.random.default_rng(0), QUIET,
                         start_pose=(np.zeros(2), np.array([0.0, 0.0, 0.0, 1.0])))
