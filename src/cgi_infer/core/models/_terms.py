"""Building blocks shared by the constraint models.

Every constraint equation of the paper is one of three kinds of term, evaluated on
a batch of n poses with a parameter vector ``alpha``:

* ``offset``: ``phi = c - g . (r + A b)`` — a body point (``b`` = 0: the origin) at
  signed offset ``c`` along a world direction ``g`` (point on plane, point on line);
* ``align``:  ``phi = (A b) . g`` — a body vector perpendicular to a world direction;
* ``coincide``: ``phi = r + A b - P`` (3 rows) — a body point at a world point.

The world directions ``g`` are the columns ``e_x, e_y, e_z`` of ``R = exp(skew(w))``
with ``w = (wx, wy, 0)`` (the paper's plane and axis representation). For each term
this module computes, for all n samples at once:

* ``phi`` ``(n, rows)``; ``phi_r`` and ``phi_pi`` ``(n, rows, 3)`` with ``delta_pi``
  the WORLD-frame virtual rotation (``delta(A b) = delta_pi x A b``), so that
  ``delta_phi = phi_r v + phi_pi omega``;
* the analytic Jacobians of ``phi`` and of ``delta_phi`` with respect to ``alpha``,
  ``(n, rows, p)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.rotations import cross3 as cross
from cgi_infer.core.rotations import skew

AXES = {"x": 0, "y": 1, "z": 2}


def _transpose_times(mats: FloatArray, vecs: FloatArray) -> FloatArray:
    """``A_i^T x_i`` for ``(n, 3, 3)`` matrices and ``(n, 3)`` (or ``(3,)``) vectors."""
    if vecs.ndim == 1:
        return vecs @ mats
    return (vecs[:, None, :] @ mats)[:, 0, :]


@dataclass(frozen=True)
class PoseBatch:
    """n poses with velocities: ``r`` (n, 3), ``A`` (n, 3, 3), ``v`` (n, 3), ``omega`` (n, 3)."""

    r: FloatArray
    A: FloatArray
    v: FloatArray
    omega: FloatArray

    def __len__(self) -> int:
        return int(self.r.shape[0])

    def take(self, index: NDArray[np.intp]) -> PoseBatch:
        """The poses at ``index``."""
        return PoseBatch(self.r[index], self.A[index], self.v[index], self.omega[index])


_UNIT_SKEWS = skew(np.eye(3))  # (3, 3, 3): skew(e_j)
_EYE3 = np.eye(3)
_SMALL_ANGLE = 1e-4


@dataclass(frozen=True)
class Frame:
    """``R = exp(skew([wx, wy, 0]))`` and the derivatives of its columns by (wx, wy)."""

    R: FloatArray  # (3, 3)
    dcols: FloatArray  # (3, 3, 2): dcols[:, j, :] = d(R e_j)/d(wx, wy)

    @staticmethod
    def from_w(w: FloatArray) -> Frame:
        # One 3-vector: Rodrigues' coefficients with math on floats (the batched
        # functions cost more than the work here, and this runs at every evaluation).
        wx, wy = float(w[0]), float(w[1])
        theta = math.hypot(wx, wy)
        if theta < _SMALL_ANGLE:
            t2 = theta * theta
            a, b, c = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
        else:
            half = math.sin(0.5 * theta)
            a = math.sin(theta) / theta
            b = 2.0 * half * half / (theta * theta)
            c = (
                (1.0 / 6.0 - theta * theta / 120.0)
                if theta < 1e-2
                else ((theta - math.sin(theta)) / theta**3)
            )
        k = np.array([[0.0, 0.0, wy], [0.0, 0.0, -wx], [-wy, wx, 0.0]])
        k2 = k @ k
        rot = _EYE3 + a * k + b * k2
        jr = (_EYE3 - b * k + c * k2)[:, :2]
        # d(R u)/dw = -R skew(u) J_r(w); for u = e_j: dcols[:, j, :].
        dcols = -np.swapaxes(rot @ _UNIT_SKEWS @ jr, 0, 1)
        return Frame(R=rot, dcols=dcols)

    def col(self, axis: str) -> FloatArray:
        return self.R[:, AXES[axis]]

    def dcol(self, axis: str) -> FloatArray:
        return self.dcols[:, AXES[axis], :]

    def d_times(self, vec: FloatArray) -> FloatArray:
        """``d(R vec)/dw`` for a fixed 3-vector ``vec``: ``(3, 2)``."""
        out: FloatArray = np.einsum("ijw,j->iw", self.dcols, vec)
        return out


class TermStack:
    """Fills the rows of a model's k pose constraint equations, in order.

    Arrays are allocated once for all k rows; each term writes its rows in place.
    """

    def __init__(self, batch: PoseBatch, p: int, k: int) -> None:
        n = len(batch)
        self.batch = batch
        self.row = 0
        self.phi = np.empty((n, k))
        self.phi_r = np.zeros((n, k, 3))
        self.phi_pi = np.zeros((n, k, 3))
        self.jac = np.zeros((n, k, p))
        self.djac = np.zeros((n, k, p))

    def offset(
        self,
        alpha: FloatArray,
        frame: Frame,
        axis: str,
        c_index: int,
        w_slice: slice,
        b_slice: slice | None,
    ) -> None:
        """``phi = alpha[c] - g . (r + A b)``, ``g = R e_axis``; no ``b_slice``: ``b = 0``."""
        batch, i = self.batch, self.row
        g = frame.col(axis)
        dg = frame.dcol(axis)  # (3, 2)
        if b_slice is None:
            u, vel = batch.r, batch.v
        else:
            ab = batch.A @ alpha[b_slice]
            u = batch.r + ab
            vel = batch.v + cross(batch.omega, ab)
            self.jac[:, i, b_slice] = -(g @ batch.A)
            self.djac[:, i, b_slice] = -_transpose_times(batch.A, cross(g, batch.omega))
            self.phi_pi[:, i, :] = cross(g, ab)
        self.jac[:, i, c_index] = 1.0
        self.jac[:, i, w_slice] = -u @ dg
        self.djac[:, i, w_slice] = -vel @ dg
        self.phi[:, i] = alpha[c_index] - u @ g
        self.phi_r[:, i, :] = -g
        self.row += 1

    def align(
        self, alpha: FloatArray, frame: Frame, axis: str, b_slice: slice, w_slice: slice
    ) -> None:
        """``phi = (A b) . g`` with ``g = R e_axis``."""
        batch, i = self.batch, self.row
        g = frame.col(axis)
        dg = frame.dcol(axis)
        ab = batch.A @ alpha[b_slice]
        self.jac[:, i, b_slice] = g @ batch.A
        self.jac[:, i, w_slice] = ab @ dg
        self.djac[:, i, b_slice] = _transpose_times(batch.A, cross(g, batch.omega))
        self.djac[:, i, w_slice] = cross(batch.omega, ab) @ dg
        self.phi[:, i] = ab @ g
        self.phi_pi[:, i, :] = cross(ab, g)
        self.row += 1

    def coincide(
        self,
        alpha: FloatArray,
        b_slice: slice,
        point_slice: slice,
        frame: Frame | None = None,
        w_slice: slice | None = None,
    ) -> None:
        """``phi = r + A b - P`` (3 rows), ``P = alpha[point]`` or ``R alpha[point]``."""
        batch, i = self.batch, self.row
        rows = slice(i, i + 3)
        ab = batch.A @ alpha[b_slice]
        self.jac[:, rows, b_slice] = batch.A
        self.djac[:, rows, b_slice] = skew(batch.omega) @ batch.A
        d = alpha[point_slice]
        if frame is None:
            point = d
            self.jac[:, rows, point_slice] = -np.eye(3)
        else:
            assert w_slice is not None
            point = frame.R @ d
            self.jac[:, rows, point_slice] = -frame.R
            self.jac[:, rows, w_slice] = -frame.d_times(d)
        self.phi[:, rows] = batch.r + ab - point
        self.phi_r[:, rows, :] = np.eye(3)
        self.phi_pi[:, rows, :] = -skew(ab)
        self.row += 3

    def finish(self) -> Evaluation:
        assert self.row == self.phi.shape[1], "constraint rows left unfilled"
        batch = self.batch
        dphi = (self.phi_r @ batch.v[:, :, None])[:, :, 0] + (
            self.phi_pi @ batch.omega[:, :, None]
        )[:, :, 0]
        return Evaluation(
            phi=self.phi,
            phi_r=self.phi_r,
            phi_pi=self.phi_pi,
            delta_phi=dphi,
            jac_phi=self.jac,
            jac_delta_phi=self.djac,
        )


@dataclass(frozen=True)
class Evaluation:
    """A model's pose constraint equations on n samples (k rows, p parameters).

    ``phi`` (n, k); ``phi_r``, ``phi_pi`` (n, k, 3); ``delta_phi`` (n, k);
    ``jac_phi``, ``jac_delta_phi`` (n, k, p) = d/d(alpha).
    """

    phi: FloatArray
    phi_r: FloatArray
    phi_pi: FloatArray
    delta_phi: FloatArray
    jac_phi: FloatArray
    jac_delta_phi: FloatArray


def unit_residual(alpha: FloatArray, s: slice, p: int) -> tuple[float, FloatArray]:
    """Parameter equation ``b . b - 1`` and its gradient ``(p,)``."""
    b = alpha[s]
    grad = np.zeros(p)
    grad[s] = 2.0 * b
    return float(b @ b - 1.0), grad


def dot_residual(alpha: FloatArray, s1: slice, s2: slice, p: int) -> tuple[float, FloatArray]:
    """Parameter equation ``b1 . b2`` and its gradient ``(p,)``."""
    b1, b2 = alpha[s1], alpha[s2]
    grad = np.zeros(p)
    grad[s1] = b2
    grad[s2] = b1
    return float(b1 @ b2), grad


def unit(v: FloatArray) -> FloatArray:
    """``v / |v|`` (``v`` itself when it is zero)."""
    norm = float(np.linalg.norm(v))
    return v / norm if norm > 0.0 else v


def perpendicular_unit(v: FloatArray) -> FloatArray:
    """A unit vector perpendicular to the 3-vector ``v``."""
    trial = np.eye(3)[int(np.argmin(np.abs(v)))]
    return unit(np.cross(v, trial))


def unit_normal_to(axis: FloatArray, vec: FloatArray) -> FloatArray:
    """A unit vector perpendicular to both 3-vectors (``axis x vec`` normalised), or to
    ``axis`` alone when ``vec`` is (nearly) zero or parallel to it."""
    normal = np.cross(axis, vec)
    if float(np.linalg.norm(normal)) > 1e-9 * max(float(np.linalg.norm(axis)), 1.0):
        return unit(normal)
    return perpendicular_unit(axis)
