"""Rotations, batched over samples.

Conventions (docs/format.md, Conventions):

* Quaternions are stored **x, y, z, w** (scalar last) in every array whose name
  says ``quat_xyzw``. The paper writes them scalar first, ``q = [e0, e]``;
  functions that mirror a paper formula say how they reorder.
* ``A(q)`` maps body vectors to world vectors: ``x_world = A @ x_body``.
* Angular velocity ``omega`` and the virtual rotation ``delta_pi`` are world-frame
  vectors: ``dA/dt = skew(omega) @ A``.

All functions take arrays with any number of leading batch dimensions
(``(..., 4)`` quaternions, ``(..., 3)`` vectors, ``(..., 3, 3)`` matrices) unless a
docstring says ``(n, ...)``.
"""

from __future__ import annotations

import numpy as np

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.errors import CoreError, NonFiniteInputError

# Below this angle (rad) Rodrigues coefficients use their Taylor series.
_SMALL_ANGLE = 1e-4
# (t - sin t) / t^3 loses ~eps / t^3 to cancellation: its series is used below this.
_SERIES_ANGLE = 1e-2


def skew(v: FloatArray) -> FloatArray:
    """Cross-product matrices: ``skew(a) @ b == cross(a, b)``. ``(..., 3) -> (..., 3, 3)``."""
    v = np.asarray(v, dtype=np.float64)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def normalize_quats_xyzw(quat_xyzw: FloatArray) -> FloatArray:
    """Unit quaternions ``(..., 4)``; raises :class:`CoreError` on zero or non-finite input."""
    q = np.asarray(quat_xyzw, dtype=np.float64)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(norm)):
        raise CoreError("quaternion holds NaN or infinite values")
    if np.any(norm < 1e-12):
        raise CoreError("quaternion of zero length")
    out: FloatArray = q / norm
    return out


def continuous_quats_xyzw(quat_xyzw: FloatArray) -> FloatArray:
    """Flip signs along axis 0 of ``(n, 4)`` quaternions so neighbours have a positive dot."""
    q = np.array(quat_xyzw, dtype=np.float64)
    if q.shape[0] < 2:
        return q
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    flips = np.concatenate(([1.0], np.where(dots < 0.0, -1.0, 1.0)))
    return q * np.cumprod(flips)[:, None]


def matrices_from_quats_xyzw(quat_xyzw: FloatArray) -> FloatArray:
    """Rotation matrices A(q) of unit quaternions: ``(..., 4) -> (..., 3, 3)``.

    This is the paper's appendix formula ``A = (e0^2 - e.e) I + 2 e e^T + 2 e0 skew(e)``,
    a quadratic polynomial in q (so it is also defined, and differentiable, for non-unit
    q), written out element by element.
    """
    q = np.asarray(quat_xyzw, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    diag = w * w - (x * x + y * y + z * z)
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = diag + 2.0 * x * x
    out[..., 1, 1] = diag + 2.0 * y * y
    out[..., 2, 2] = diag + 2.0 * z * z
    xy, xz, yz = 2.0 * x * y, 2.0 * x * z, 2.0 * y * z
    wx, wy, wz = 2.0 * w * x, 2.0 * w * y, 2.0 * w * z
    out[..., 0, 1] = xy - wz
    out[..., 1, 0] = xy + wz
    out[..., 0, 2] = xz + wy
    out[..., 2, 0] = xz - wy
    out[..., 1, 2] = yz - wx
    out[..., 2, 1] = yz + wx
    return out


def matrices_from_quat_rows_xyzw(quat_rows_xyzw: FloatArray) -> FloatArray:
    """:func:`matrices_from_quats_xyzw` of quaternions stored as component rows.

    ``(4, ...)`` rows x, y, z, w -> ``(3, 3, ...)``: entry ``[i, j]`` is the row of
    ``A(q)[i, j]`` over the samples, so products with vectors stored as ``(3, ...)`` rows
    run over contiguous arrays.
    """
    x, y, z, w = np.asarray(quat_rows_xyzw, dtype=np.float64)
    diag = w * w - (x * x + y * y + z * z)
    out = np.empty((3, 3, *x.shape))
    out[0, 0] = diag + 2.0 * x * x
    out[1, 1] = diag + 2.0 * y * y
    out[2, 2] = diag + 2.0 * z * z
    xy, xz, yz = 2.0 * x * y, 2.0 * x * z, 2.0 * y * z
    wx, wy, wz = 2.0 * w * x, 2.0 * w * y, 2.0 * w * z
    out[0, 1] = xy - wz
    out[1, 0] = xy + wz
    out[0, 2] = xz + wy
    out[2, 0] = xz - wy
    out[1, 2] = yz - wx
    out[2, 1] = yz + wx
    return out


def quats_xyzw_from_matrices(matrices: FloatArray) -> FloatArray:
    """Unit quaternions (w >= 0) of rotation matrices: ``(..., 3, 3) -> (..., 4)``.

    Shepperd's method: each quaternion is built from the largest of its four
    squared components, so no branch divides by a small number.
    """
    m = np.asarray(matrices, dtype=np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    cand = np.stack(
        [
            np.stack(
                [
                    1 + m00 - m11 - m22,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 2, 1] - m[..., 1, 2],
                ],
                axis=-1,
            ),
            np.stack(
                [
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m00 + m11 - m22,
                    m[..., 1, 2] + m[..., 2, 1],
                    m[..., 0, 2] - m[..., 2, 0],
                ],
                axis=-1,
            ),
            np.stack(
                [
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m00 - m11 + m22,
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                axis=-1,
            ),
            np.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                    1 + trace,
                ],
                axis=-1,
            ),
        ],
        axis=-2,
    )  # (..., 4, 4): row i is 4 q_i q
    diag = np.stack(
        [1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22, 1 + trace], axis=-1
    )
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    out: FloatArray = np.where(q[..., 3:4] < 0.0, -q, q)
    return out


def multiply_quats_xyzw(q1: FloatArray, q2: FloatArray) -> FloatArray:
    """Hamilton products ``q1 * q2`` (so ``A(q1 q2) = A(q1) A(q2)``), ``(..., 4)``."""
    a = np.asarray(q1, dtype=np.float64)
    b = np.asarray(q2, dtype=np.float64)
    av, aw = a[..., :3], a[..., 3:4]
    bv, bw = b[..., :3], b[..., 3:4]
    vec = aw * bv + bw * av + cross3(av, bv)
    w = aw * bw - np.sum(av * bv, axis=-1, keepdims=True)
    return np.concatenate([vec, w], axis=-1)


def conjugate_quats_xyzw(quat_xyzw: FloatArray) -> FloatArray:
    """Conjugates (inverses of unit quaternions), ``(..., 4)``."""
    q = np.array(quat_xyzw, dtype=np.float64)
    q[..., :3] *= -1.0
    return q


def _sinc_terms(theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``sin t / t``, ``(1 - cos t) / t^2`` and ``(t - sin t) / t^3``, free of cancellation.

    The second is evaluated as ``2 sin^2(t/2) / t^2``; below 1e-4 rad the first two, and
    below 1e-2 rad the third (whose closed form cancels badly), use Taylor series.
    """
    small = theta < _SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(t) / t)
    half_sin = np.sin(0.5 * t)
    b = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, 2.0 * half_sin * half_sin / (t * t))
    smallish = theta < _SERIES_ANGLE
    tc = np.where(smallish, 1.0, theta)
    c = np.where(
        smallish,
        1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0 - t2 * t2 * t2 / 362880.0,
        (tc - np.sin(tc)) / (tc * tc * tc),
    )
    return a, b, c


def matrices_from_rotvecs(rotvecs: FloatArray) -> FloatArray:
    """Rodrigues' formula ``exp(skew(w))``: ``(..., 3) -> (..., 3, 3)``, series near 0."""
    w = np.asarray(rotvecs, dtype=np.float64)
    theta = np.linalg.norm(w, axis=-1)
    a, b, _ = _sinc_terms(theta)
    k = skew(w)
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def right_jacobians_so3(rotvecs: FloatArray) -> FloatArray:
    """Right Jacobians of SO(3), ``(..., 3) -> (..., 3, 3)``.

    ``exp(skew(w + dw)) = exp(skew(w)) exp(skew(J_r(w) dw)) + O(dw^2)``, hence
    ``d(exp(skew(w)) u)/dw = -exp(skew(w)) skew(u) J_r(w)``.
    """
    w = np.asarray(rotvecs, dtype=np.float64)
    theta = np.linalg.norm(w, axis=-1)
    _, b, c = _sinc_terms(theta)
    k = skew(w)
    return np.eye(3) - b[..., None, None] * k + c[..., None, None] * (k @ k)


def rotvecs_from_matrices(matrices: FloatArray) -> FloatArray:
    """Rotation vectors (log map, angle in [0, pi]) of matrices: ``(..., 3, 3) -> (..., 3)``."""
    q = quats_xyzw_from_matrices(matrices)
    return rotvecs_from_quats_xyzw(q)


def rotvecs_from_quats_xyzw(quat_xyzw: FloatArray) -> FloatArray:
    """Rotation vectors of unit quaternions (the shorter rotation): ``(..., 4) -> (..., 3)``."""
    q = np.asarray(quat_xyzw, dtype=np.float64)
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    vnorm = np.linalg.norm(q[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(vnorm, q[..., 3])
    small = vnorm < 1e-12
    scale = np.where(
        small, 2.0 / np.maximum(q[..., 3], 1e-300), angle / np.where(small, 1.0, vnorm)
    )
    return q[..., :3] * scale[..., None]


def quats_xyzw_from_rotvecs(rotvecs: FloatArray) -> FloatArray:
    """Unit quaternions of rotation vectors: ``(..., 3) -> (..., 4)``, series near 0."""
    w = np.asarray(rotvecs, dtype=np.float64)
    theta = np.linalg.norm(w, axis=-1)
    half = 0.5 * theta
    small = theta < _SMALL_ANGLE
    h = np.where(small, 1.0, half)
    s = np.where(small, 0.5 - theta * theta / 48.0, np.sin(h) / np.where(small, 1.0, theta))
    return np.concatenate([w * s[..., None], np.cos(half)[..., None]], axis=-1)


def slerp_quats_xyzw(q0: FloatArray, q1: FloatArray, fraction: FloatArray) -> FloatArray:
    """Spherical linear interpolation between unit quaternions, elementwise.

    ``q0``, ``q1``: ``(n, 4)``; ``fraction``: ``(n,)`` in [0, 1]. Takes the shorter arc:
    ``(sin((1 - f) W) q0 + sin(f W) q1) / sin W`` with ``cos W = |q0 . q1|``; below
    ``W = 1e-4`` the weights use their Taylor series (no division by a small sine).
    """
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64)
    f = np.asarray(fraction, dtype=np.float64)
    dot = np.einsum("...i,...i->...", a, b)
    b = np.where((dot < 0.0)[..., None], -b, b)
    dot = np.minimum(np.abs(dot), 1.0)
    # W from the chord, accurate also for nearly equal quaternions.
    half_chord = 0.5 * np.linalg.norm(a - b, axis=-1)
    omega = 2.0 * np.arcsin(np.minimum(half_chord, 1.0))
    small = omega < _SMALL_ANGLE
    w_safe = np.where(small, 1.0, omega)
    sin_w = np.sin(w_safe)
    g = 1.0 - f
    o2 = omega * omega
    wa = np.where(small, g * (1.0 + (1.0 - g * g) * o2 / 6.0), np.sin(g * w_safe) / sin_w)
    wb = np.where(small, f * (1.0 + (1.0 - f * f) * o2 / 6.0), np.sin(f * w_safe) / sin_w)
    out = wa[..., None] * a + wb[..., None] * b
    unit_out: FloatArray = out / np.linalg.norm(out, axis=-1, keepdims=True)
    return unit_out


def cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross products along the last axis of ``(..., 3)`` arrays (broadcast).

    Written out: ``np.cross`` costs several times more on these shapes.
    """
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(np.shape(a), np.shape(b)))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def g_matrices_xyzw(quat_xyzw: FloatArray) -> FloatArray:
    """The paper's ``G = [-e, -skew(e) + e0 I]`` with columns reordered for x, y, z, w.

    The paper's G is 3 x 4 acting on scalar-first quaternions; this returns
    ``(..., 3, 4)`` acting on ``quat_xyzw`` vectors, i.e. columns ``(x, y, z, w)`` are
    the paper's columns ``(1, 2, 3, 0)``. For unit q the body-frame virtual rotation
    is ``delta_pi_body = 2 G delta_q`` and ``Phi_pi = Phi_q (1/2) G^T A^T`` (appendix).
    """
    q = np.asarray(quat_xyzw, dtype=np.float64)
    e = q[..., :3]
    e0 = q[..., 3]
    out = np.empty((*q.shape[:-1], 3, 4))
    out[..., :, :3] = -skew(e) + e0[..., None, None] * np.eye(3)
    out[..., :, 3] = -e
    return out


def e_matrices_xyzw(quat_xyzw: FloatArray) -> FloatArray:
    """Haug's ``E = [-e, skew(e) + e0 I]`` for x, y, z, w (world ``omega = 2 E qdot``)."""
    q = np.asarray(quat_xyzw, dtype=np.float64)
    e = q[..., :3]
    e0 = q[..., 3]
    out = np.empty((*q.shape[:-1], 3, 4))
    out[..., :, :3] = skew(e) + e0[..., None, None] * np.eye(3)
    out[..., :, 3] = -e
    return out


def angular_velocities_from_quat_derivatives_xyzw(
    quat_xyzw: FloatArray, quat_dot_xyzw: FloatArray
) -> FloatArray:
    """World-frame angular velocities ``omega = 2 E(q) qdot``: ``(..., 4) x 2 -> (..., 3)``."""
    e = e_matrices_xyzw(quat_xyzw)
    omega: FloatArray = 2.0 * np.einsum(
        "...ij,...j->...i", e, np.asarray(quat_dot_xyzw, dtype=np.float64)
    )
    return omega


def exp_coords_from_axis(axis: FloatArray) -> FloatArray:
    """Exponential coordinates ``w = (wx, wy)`` with ``exp(skew([wx, wy, 0])) e_z = axis``.

    ``axis``: ``(3,)``, any non-zero length. Returns ``(2,)``. The rotation taking
    ``e_z`` onto the axis about the horizontal vector ``e_z x axis``; for ``axis = -e_z``
    the angle is pi about ``e_x``.
    """
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([-a[1], a[0], 0.0])  # e_z x a
    s = float(np.linalg.norm(k))
    angle = float(np.arctan2(s, a[2]))
    if s < 1e-15:
        return np.array([angle, 0.0])
    return (angle / s) * k[:2]


def check_finite(name: str, array: FloatArray) -> None:
    """Raise :class:`NonFiniteInputError` naming ``name`` when ``array`` holds NaN or inf."""
    if not np.all(np.isfinite(array)):
        raise NonFiniteInputError(f"{name} holds NaN or infinite values")
