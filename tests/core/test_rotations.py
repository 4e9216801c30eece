"""Batched rotations (core/rotations.py) against independent computations.

References used here never go through the function under test: rotation matrices of a
known axis and angle come from the half-angle quaternion (no cancellation at small
angles), derivatives from central finite differences, and the small-angle coefficients
from Taylor series with more terms than the implementation uses.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cgi_infer.core.errors import CoreError, NonFiniteInputError
from cgi_infer.core.rotations import (
    angular_velocities_from_quat_derivatives_xyzw,
    check_finite,
    conjugate_quats_xyzw,
    continuous_quats_xyzw,
    e_matrices_xyzw,
    exp_coords_from_axis,
    g_matrices_xyzw,
    matrices_from_quats_xyzw,
    matrices_from_rotvecs,
    multiply_quats_xyzw,
    normalize_quats_xyzw,
    quats_xyzw_from_matrices,
    quats_xyzw_from_rotvecs,
    right_jacobians_so3,
    rotvecs_from_matrices,
    rotvecs_from_quats_xyzw,
    skew,
    slerp_quats_xyzw,
)

SWITCH = 1e-4  # the documented small-angle switch of the Rodrigues coefficients


def unit_rows(x: np.ndarray) -> np.ndarray:
    out: np.ndarray = x / np.linalg.norm(x, axis=-1, keepdims=True)
    return out


def reference_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about unit ``axis`` (right-handed), from the explicit
    half-angle quaternion formula written out here (no cancellation near 0)."""
    s = math.sin(0.5 * angle)
    x, y, z = s * axis
    w = math.cos(0.5 * angle)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def vee(m: np.ndarray) -> np.ndarray:
    """Inverse of skew for the antisymmetric part of ``(..., 3, 3)``."""
    a = 0.5 * (m - np.swapaxes(m, -1, -2))
    return np.stack([a[..., 2, 1], a[..., 0, 2], a[..., 1, 0]], axis=-1)


def same_rotation_quats(q1: np.ndarray, q2: np.ndarray, atol: float) -> None:
    """q and -q are the same rotation."""
    dots = np.abs(np.sum(q1 * q2, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=atol)


# -- basic algebra -------------------------------------------------------------------


def test_skew_is_cross_product() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 50, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", skew(a), b), np.cross(a, b), atol=1e-14)


def test_matrix_of_quaternion_is_right_handed_body_to_world() -> None:
    # 90 deg about +z: body x axis maps to world y.
    q = np.array([0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    a = matrices_from_quats_xyzw(q)
    np.testing.assert_allclose(a @ np.array([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)
    rng = np.random.default_rng(1)
    for _ in range(20):
        axis = unit_rows(rng.normal(size=3))
        angle = rng.uniform(-math.pi, math.pi)
        q = np.concatenate([math.sin(angle / 2) * axis, [math.cos(angle / 2)]])
        np.testing.assert_allclose(matrices_from_quats_xyzw(q), reference_matrix(axis, angle),
                                   atol=1e-14)


def test_matrices_are_rotations_and_products_compose() -> None:
    rng = np.random.default_rng(2)
    q1 = normalize_quats_xyzw(rng.normal(size=(100, 4)))
    q2 = normalize_quats_xyzw(rng.normal(size=(100, 4)))
    a1, a2 = matrices_from_quats_xyzw(q1), matrices_from_quats_xyzw(q2)
    np.testing.assert_allclose(a1 @ np.swapaxes(a1, 1, 2), np.broadcast_to(np.eye(3), a1.shape),
                               atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(a1), 1.0, atol=1e-14)
    np.testing.assert_allclose(matrices_from_quats_xyzw(multiply_quats_xyzw(q1, q2)), a1 @ a2,
                               atol=1e-14)
    np.testing.assert_allclose(matrices_from_quats_xyzw(conjugate_quats_xyzw(q1)),
                               np.swapaxes(a1, 1, 2), atol=1e-14)


def test_normalize_rejects_zero_and_non_finite() -> None:
    with pytest.raises(CoreError):
        normalize_quats_xyzw(np.zeros((2, 4)))
    with pytest.raises(CoreError):
        normalize_quats_xyzw(np.array([0.0, np.nan, 0.0, 1.0]))
    with pytest.raises(NonFiniteInputError, match="velocity"):
        check_finite("velocity", np.array([[0.0, np.inf, 0.0]]))


# -- round trips ---------------------------------------------------------------------


def _test_angles() -> np.ndarray:
    return np.array([0.0, 1e-12, 1e-9, 1e-7, 0.9e-4, 1.1e-4, 1e-3, 0.3, 1.0, 2.0, 3.0,
                     math.pi - 1e-4, math.pi - 1e-7, math.pi - 1e-10, math.pi])


def test_quat_matrix_round_trip_including_near_zero_and_pi() -> None:
    rng = np.random.default_rng(3)
    angles = np.tile(_test_angles(), 8)
    axes = unit_rows(rng.normal(size=(angles.size, 3)))
    q = np.concatenate([np.sin(angles / 2)[:, None] * axes, np.cos(angles / 2)[:, None]], axis=1)
    q = q * np.where(rng.uniform(size=(angles.size, 1)) < 0.5, -1.0, 1.0)  # random sign
    m = matrices_from_quats_xyzw(q)
    back = quats_xyzw_from_matrices(m)
    assert np.all(back[:, 3] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), 1.0, atol=1e-15)
    same_rotation_quats(back, q, atol=1e-14)
    np.testing.assert_allclose(matrices_from_quats_xyzw(back), m, atol=1e-14)


def test_rotvec_round_trips_including_near_zero_and_pi() -> None:
    rng = np.random.default_rng(4)
    angles = np.tile(_test_angles(), 8)
    axes = unit_rows(rng.normal(size=(angles.size, 3)))
    rv = angles[:, None] * axes
    ref = np.stack([reference_matrix(a, t) for a, t in zip(axes, angles, strict=True)])
    m = matrices_from_rotvecs(rv)
    np.testing.assert_allclose(m, ref, atol=1e-15)
    q = quats_xyzw_from_rotvecs(rv)
    np.testing.assert_allclose(matrices_from_quats_xyzw(q), ref, atol=1e-15)
    # Log maps: angle in [0, pi]; away from pi the rotation vector itself comes back.
    for back in (rotvecs_from_matrices(m), rotvecs_from_quats_xyzw(q)):
        assert np.all(np.linalg.norm(back, axis=1) <= math.pi + 1e-12)
        np.testing.assert_allclose(matrices_from_rotvecs(back), ref, atol=2e-14)
        far = angles < math.pi - 1e-3
        np.testing.assert_allclose(back[far], rv[far], atol=1e-13)
        # Near pi the axis is recovered up to sign: rv and -rv are the same rotation there.
        near = ~far
        cos_axis = np.abs(np.sum(unit_rows(back[near]) * axes[near], axis=1))
        np.testing.assert_allclose(cos_axis, 1.0, atol=1e-9)


def test_rotvec_of_negated_quaternion_is_the_shorter_rotation() -> None:
    rng = np.random.default_rng(5)
    rv = 2.5 * unit_rows(rng.normal(size=(20, 3)))
    q = quats_xyzw_from_rotvecs(rv)
    np.testing.assert_allclose(rotvecs_from_quats_xyzw(-q), rv, atol=1e-13)


# -- small-angle series --------------------------------------------------------------


def _series_coefficients(t: float) -> tuple[float, float, float]:
    """sin t / t, (1 - cos t)/t^2, (t - sin t)/t^3 from 8-term Taylor series."""
    a = b = c = 0.0
    for k in range(8):
        sign = -1.0 if k % 2 else 1.0
        a += sign * t ** (2 * k) / math.factorial(2 * k + 1)
        b += sign * t ** (2 * k) / math.factorial(2 * k + 2)
        c += sign * t ** (2 * k) / math.factorial(2 * k + 3)
    return a, b, c


def _reference_right_jacobian(w: np.ndarray) -> np.ndarray:
    t = float(np.linalg.norm(w))
    _, b, c = _series_coefficients(t) if t < 0.5 else (
        math.sin(t) / t, (1 - math.cos(t)) / t**2, (t - math.sin(t)) / t**3)
    k = skew(w)
    out: np.ndarray = np.eye(3) - b * k + c * (k @ k)
    return out


@pytest.mark.parametrize(
    "func",
    [
        matrices_from_rotvecs,
        quats_xyzw_from_rotvecs,
        right_jacobians_so3,
    ],
)
def test_small_angle_branch_is_continuous_at_the_switch(func) -> None:  # type: ignore[no-untyped-def]
    """Just below the switch the series is used, at and above it the closed form: the two
    must agree to ~1e-15 (the function barely changes over one ulp of the angle)."""
    axis = unit_rows(np.random.default_rng(14).normal(size=(20, 3)))
    below = func(np.nextafter(SWITCH, 0.0) * axis)
    at = func(SWITCH * axis)
    above = func(np.nextafter(SWITCH, 1.0) * axis)
    np.testing.assert_allclose(below, at, rtol=0, atol=2e-15)
    np.testing.assert_allclose(above, at, rtol=0, atol=2e-15)


SMALL_ANGLES = [0.0, 1e-12, 1e-8, 1e-6, 3e-5, 0.99e-4, 1.01e-4, 3e-4, 1e-3, 1e-2, 0.1]


def _axis_for(angle: float) -> np.ndarray:
    """20 random unit axes ``(20, 3)``."""
    return unit_rows(np.random.default_rng(int(angle * 1e12) % 1000).normal(size=(20, 3)))


@pytest.mark.parametrize("angle", SMALL_ANGLES)
def test_small_angle_rotation_values_match_independent_references(angle: float) -> None:
    axes = _axis_for(angle)
    w = angle * axes
    ref = np.stack([reference_matrix(a, angle) for a in axes])
    np.testing.assert_allclose(matrices_from_rotvecs(w), ref, rtol=0, atol=1e-15)
    q_ref = np.concatenate([math.sin(angle / 2) * axes, np.full((20, 1), math.cos(angle / 2))],
                           axis=1)
    np.testing.assert_allclose(quats_xyzw_from_rotvecs(w), q_ref, rtol=0, atol=1e-16)


@pytest.mark.parametrize("angle", SMALL_ANGLES)
def test_small_angle_right_jacobian_matches_independent_reference(angle: float) -> None:
    w = angle * _axis_for(angle)
    ref = np.stack([_reference_right_jacobian(x) for x in w])
    np.testing.assert_allclose(right_jacobians_so3(w), ref, rtol=0, atol=2e-15)


# -- right Jacobian -------------------------------------------------------------------


@pytest.mark.parametrize("angle", [0.0, 1e-6, 0.5, 1.7, 3.0])
def test_right_jacobian_against_finite_differences(angle: float) -> None:
    """exp(w + h e_j) = exp(w) exp(J_r(w) h e_j) + O(h^2)."""
    rng = np.random.default_rng(6)
    w = angle * unit_rows(rng.normal(size=3))
    base = matrices_from_rotvecs(w)
    h = 1e-6
    fd = np.zeros((3, 3))
    for j in range(3):
        dw = np.zeros(3)
        dw[j] = h
        plus = rotvecs_from_matrices(base.T @ matrices_from_rotvecs(w + dw))
        minus = rotvecs_from_matrices(base.T @ matrices_from_rotvecs(w - dw))
        fd[:, j] = (plus - minus) / (2 * h)
    np.testing.assert_allclose(right_jacobians_so3(w), fd, atol=1e-8)


def test_right_jacobian_gives_derivative_of_rotated_vector() -> None:
    """d(exp(w) u)/dw = -exp(w) skew(u) J_r(w), the identity the models rely on."""
    rng = np.random.default_rng(7)
    w, u = rng.normal(size=(2, 3))
    h = 1e-6
    fd = np.stack([(matrices_from_rotvecs(w + h * e) @ u - matrices_from_rotvecs(w - h * e) @ u)
                   / (2 * h) for e in np.eye(3)], axis=1)
    analytic = -matrices_from_rotvecs(w) @ skew(u) @ right_jacobians_so3(w)
    np.testing.assert_allclose(analytic, fd, atol=1e-8)


# -- slerp and continuity ---------------------------------------------------------------


def test_slerp_endpoints_and_midpoint() -> None:
    rng = np.random.default_rng(8)
    q0 = normalize_quats_xyzw(rng.normal(size=(30, 4)))
    q1 = normalize_quats_xyzw(rng.normal(size=(30, 4)))
    zeros, ones, halves = np.zeros(30), np.ones(30), np.full(30, 0.5)
    same_rotation_quats(slerp_quats_xyzw(q0, q1, zeros), q0, atol=1e-14)
    same_rotation_quats(slerp_quats_xyzw(q0, q1, ones), q1, atol=1e-14)
    mid = slerp_quats_xyzw(q0, q1, halves)
    # Shorter arc: the midpoint of q0 and +-q1 (whichever is nearer) on the 4-sphere.
    q1_near = np.where(np.sum(q0 * q1, axis=1, keepdims=True) < 0.0, -q1, q1)
    same_rotation_quats(mid, unit_rows(q0 + q1_near), atol=1e-13)
    # Equal rotation angles from either end, half the full angle.
    def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        rel = matrices_from_quats_xyzw(a) @ np.swapaxes(matrices_from_quats_xyzw(b), 1, 2)
        out: np.ndarray = np.linalg.norm(rotvecs_from_matrices(rel), axis=1)
        return out
    np.testing.assert_allclose(angle(q0, mid), 0.5 * angle(q0, q1), atol=1e-12)
    np.testing.assert_allclose(angle(mid, q1), 0.5 * angle(q0, q1), atol=1e-12)
    # The sign of q1 does not matter.
    same_rotation_quats(slerp_quats_xyzw(q0, -q1, halves), mid, atol=1e-14)


def test_slerp_constant_angular_rate() -> None:
    rng = np.random.default_rng(9)
    q0, q1 = normalize_quats_xyzw(rng.normal(size=(2, 4)))
    f = np.linspace(0.0, 1.0, 11)
    path = slerp_quats_xyzw(np.broadcast_to(q0, (11, 4)), np.broadcast_to(q1, (11, 4)), f)
    steps = multiply_quats_xyzw(conjugate_quats_xyzw(path[:-1]), path[1:])
    rv = rotvecs_from_quats_xyzw(steps)
    # Every step is the same body-frame rotation.
    np.testing.assert_allclose(rv, np.broadcast_to(rv[0], rv.shape), atol=1e-12)


def test_continuous_quats_flip_signs_only() -> None:
    rng = np.random.default_rng(10)
    t = np.linspace(0.0, 6.0, 400)
    rv = np.stack([np.sin(t), 2.0 * t, 0.3 * np.cos(2 * t)], axis=1)
    q = quats_xyzw_from_rotvecs(rv)
    signs = np.where(rng.uniform(size=(400, 1)) < 0.5, -1.0, 1.0)
    out = continuous_quats_xyzw(q * signs)
    assert np.all(np.sum(out[1:] * out[:-1], axis=1) > 0.0)
    np.testing.assert_allclose(np.abs(np.sum(out * q, axis=1)), 1.0, atol=1e-15)
    np.testing.assert_array_equal(out[0], (q * signs)[0])  # the first sample is kept


# -- exponential coordinates of an axis ----------------------------------------------


def _axes_for_exp_coords() -> np.ndarray:
    rng = np.random.default_rng(11)
    special = np.array([[0, 0, 1.0], [0, 0, -1.0], [1e-13, 0, 1.0], [0, 1e-13, -1.0],
                        [1e-9, -2e-9, -1.0], [1.0, 0, 0], [0, -1.0, 0]])
    return np.vstack([rng.normal(size=(40, 3)) * rng.uniform(0.1, 5.0, size=(40, 1)), special])


@pytest.mark.parametrize("axis", list(_axes_for_exp_coords()))
def test_exp_coords_map_e_z_onto_the_axis(axis: np.ndarray) -> None:
    w = exp_coords_from_axis(axis)
    assert w.shape == (2,)
    image = matrices_from_rotvecs(np.array([w[0], w[1], 0.0])) @ np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(image, axis / np.linalg.norm(axis), atol=1e-12)


# -- angular velocity, G and E ---------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_angular_velocity_from_quat_derivative_matches_matrix_differences(seed: int) -> None:
    """omega = vee(dA/dt A^T) along q(t) = normalize(q0 + t b)."""
    rng = np.random.default_rng(seed)
    q0 = normalize_quats_xyzw(rng.normal(size=(5, 4)))
    b = rng.normal(size=(5, 4))
    qdot = b - np.sum(q0 * b, axis=1, keepdims=True) * q0  # d/dt normalize(q0 + t b) at 0
    h = 1e-6
    a_plus = matrices_from_quats_xyzw(normalize_quats_xyzw(q0 + h * b))
    a_minus = matrices_from_quats_xyzw(normalize_quats_xyzw(q0 - h * b))
    adot = (a_plus - a_minus) / (2 * h)
    omega_fd = vee(adot @ np.swapaxes(matrices_from_quats_xyzw(q0), 1, 2))
    omega = angular_velocities_from_quat_derivatives_xyzw(q0, qdot)
    np.testing.assert_allclose(omega, omega_fd, atol=1e-8)
    # A world-frame omega means dA/dt = skew(omega) A, exactly (not just its skew part).
    np.testing.assert_allclose(adot, skew(omega) @ matrices_from_quats_xyzw(q0), atol=1e-8)


def test_g_and_e_matrices_are_orthonormal_and_annihilate_q() -> None:
    rng = np.random.default_rng(12)
    q = normalize_quats_xyzw(rng.normal(size=(50, 4)))
    for mats in (g_matrices_xyzw(q), e_matrices_xyzw(q)):
        assert mats.shape == (50, 3, 4)
        np.testing.assert_allclose(np.einsum("nij,nj->ni", mats, q), 0.0, atol=1e-15)
        np.testing.assert_allclose(mats @ np.swapaxes(mats, 1, 2),
                                   np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-14)


def test_g_matrix_gives_body_frame_virtual_rotation() -> None:
    """A(q + dq) = A(q) exp(skew(2 G dq)) to first order, for dq tangent to the sphere."""
    rng = np.random.default_rng(13)
    q = normalize_quats_xyzw(rng.normal(size=4))
    dq = rng.normal(size=4)
    dq -= (dq @ q) * q
    h = 1e-6
    a = matrices_from_quats_xyzw(q)
    fd = (matrices_from_quats_xyzw(q + h * dq) - matrices_from_quats_xyzw(q - h * dq)) / (2 * h)
    body = 2.0 * g_matrices_xyzw(q) @ dq
    np.testing.assert_allclose(fd, a @ skew(body), atol=1e-8)
    world = 2.0 * e_matrices_xyzw(q) @ dq
    np.testing.assert_allclose(fd, skew(world) @ a, atol=1e-8)
