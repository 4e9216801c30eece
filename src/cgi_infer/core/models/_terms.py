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

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cgi_infer.core.rotations import matrices_from_rotvecs, right_jacobians_so3, skew

FloatArray = NDArray[np.float64]

AXES = {"x": 0, "y": 1, "z": 2}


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


@dataclass(frozen=True)
class Frame:
    """``R = exp(skew([wx, wy, 0]))`` and the derivatives of its columns by (wx, wy)."""

    R: FloatArray  # (3, 3)
    dcols: FloatArray  # (3, 3, 2): dcols[:, j, :] = d(R e_j)/d(wx, wy)

    @staticmethod
    def from_w(w: FloatArray) -> Frame:
        w3 = np.array([w[0], w[1], 0.0])
        rot = matrices_from_rotvecs(w3)
        jr = right_jacobians_so3(w3)[:, :2]
        # d(R u)/dw = -R skew(u) J_r(w); for u = e_j.
        dcols = np.stack([-rot @ skew(np.eye(3)[j]) @ jr for j in range(3)], axis=1)
        return Frame(R=rot, dcols=dcols)

    def col(self, axis: str) -> FloatArray:
        return self.R[:, AXES[axis]]

    def dcol(self, axis: str) -> FloatArray:
        return self.dcols[:, AXES[axis], :]

    def d_times(self, vec: FloatArray) -> FloatArray:
        """``d(R vec)/dw`` for a fixed 3-vector ``vec``: ``(3, 2)``."""
        return np.einsum("ijw,j->iw", self.dcols, vec)


@dataclass
class TermStack:
    """Accumulates the rows of a model's pose constraint equations."""

    n: int
    p: int
    phi: list[FloatArray]
    phi_r: list[FloatArray]
    phi_pi: list[FloatArray]
    jac: list[FloatArray]
    djac: list[FloatArray]

    @staticmethod
    def empty(n: int, p: int) -> TermStack:
        return TermStack(n, p, [], [], [], [], [])

    def _rows(self, k: int) -> tuple[FloatArray, FloatArray]:
        return np.zeros((self.n, k, self.p)), np.zeros((self.n, k, self.p))

    def offset(
        self,
        batch: PoseBatch,
        alpha: FloatArray,
        frame: Frame,
        axis: str,
        c_index: int,
        w_slice: slice,
        b_slice: slice | None,
    ) -> None:
        """``phi = alpha[c] - g . (r + A b)`` with ``g = R e_axis``; ``b`` = 0 when ``b_slice`` is None."""
        g = frame.col(axis)
        dg = frame.dcol(axis)  # (3, 2)
        jac, djac = self._rows(1)
        if b_slice is None:
            ab = np.zeros((self.n, 3))
            wab = np.zeros((self.n, 3))
        else:
            ab = batch.A @ alpha[b_slice]
            wab = np.cross(batch.omega, ab)
            jac[:, 0, b_slice] = -np.einsum("nji,j->ni", batch.A, g)
            djac[:, 0, b_slice] = -np.einsum("nji,nj->ni", batch.A, np.cross(g, batch.omega))
        u = batch.r + ab
        vel = batch.v + wab
        jac[:, 0, c_index] = 1.0
        jac[:, 0, w_slice] = -u @ dg
        djac[:, 0, w_slice] = -vel @ dg
        self.phi.append((alpha[c_index] - u @ g)[:, None])
        self.phi_r.append(np.broadcast_to(-g, (self.n, 1, 3)))
        self.phi_pi.append(np.cross(g, ab)[:, None, :])
        self.jac.append(jac)
        self.djac.append(djac)

    def align(
        self, batch: PoseBatch, alpha: FloatArray, frame: Frame, axis: str, b_slice: slice,
        w_slice: slice,
    ) -> None:
        """``phi = (A b) . g`` with ``g = R e_axis``."""
        g = frame.col(axis)
        dg = frame.dcol(axis)
        ab = batch.A @ alpha[b_slice]
        jac, djac = self._rows(1)
        jac[:, 0, b_slice] = np.einsum("nji,j->ni", batch.A, g)
        jac[:, 0, w_slice] = ab @ dg
        djac[:, 0, b_slice] = np.einsum("nji,nj->ni", batch.A, np.cross(g, batch.omega))
        djac[:, 0, w_slice] = np.cross(batch.omega, ab) @ dg
        self.phi.append((ab @ g)[:, None])
        self.phi_r.append(np.zeros((self.n, 1, 3)))
        self.phi_pi.append(np.cross(ab, g)[:, None, :])
        self.jac.append(jac)
        self.djac.append(djac)

    def coincide(
        self,
        batch: PoseBatch,
        alpha: FloatArray,
        b_slice: slice,
        point_slice: slice,
        frame: Frame | None = None,
        w_slice: slice | None = None,
    ) -> None:
        """``phi = r + A b - P`` (3 rows); ``P = alpha[point]`` or, with a frame, ``R alpha[point]``."""
        ab = batch.A @ alpha[b_slice]
        jac, djac = self._rows(3)
        jac[:, :, b_slice] = batch.A
        djac[:, :, b_slice] = skew(batch.omega) @ batch.A
        d = alpha[point_slice]
        if frame is None:
            point = d
            jac[:, :, point_slice] = -np.eye(3)
        else:
            assert w_slice is not None
            point = frame.R @ d
            jac[:, :, point_slice] = -frame.R
            jac[:, :, w_slice] = -frame.d_times(d)
        self.phi.append(batch.r + ab - point)
        self.phi_r.append(np.broadcast_to(np.eye(3), (self.n, 3, 3)))
        self.phi_pi.append(-skew(ab))
        self.jac.append(jac)
        self.djac.append(djac)

    def finish(self, batch: PoseBatch) -> Evaluation:
        phi_r = np.concatenate(self.phi_r, axis=1)
        phi_pi = np.concatenate(self.phi_pi, axis=1)
        dphi = np.einsum("nki,ni->nk", phi_r, batch.v) + np.einsum(
            "nki,ni->nk", phi_pi, batch.omega
        )
        return Evaluation(
            phi=np.concatenate(self.phi, axis=1),
            phi_r=phi_r,
            phi_pi=phi_pi,
            delta_phi=dphi,
            jac_phi=np.concatenate(self.jac, axis=1),
            jac_delta_phi=np.concatenate(self.djac, axis=1),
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
