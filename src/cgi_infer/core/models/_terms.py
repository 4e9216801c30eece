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
from functools import cached_property, lru_cache

import numpy as np
from numpy.typing import NDArray

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.rotations import skew

AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class PoseBatch:
    """n poses with velocities: ``r`` (n, 3), ``A`` (n, 3, 3), ``v`` (n, 3), ``omega`` (n, 3).

    Per-sample products every model's terms use (``A`` and ``skew(omega) A`` flattened
    for matrix-vector products) are computed once per batch and shared (cached)."""

    r: FloatArray
    A: FloatArray
    v: FloatArray
    omega: FloatArray

    def __len__(self) -> int:
        return int(self.r.shape[0])

    def take(self, index: NDArray[np.intp]) -> PoseBatch:
        """The poses at ``index``."""
        return PoseBatch(self.r[index], self.A[index], self.v[index], self.omega[index])

    @cached_property
    def a_rows(self) -> FloatArray:
        """``A`` as ``(3n, 3)``: ``a_rows @ b`` is ``A_i b`` stacked."""
        out: FloatArray = np.ascontiguousarray(self.A).reshape(-1, 3)
        return out

    @cached_property
    def at_rows(self) -> FloatArray:
        """``A^T`` as ``(3n, 3)``: ``at_rows @ g`` is ``A_i^T g`` stacked."""
        out: FloatArray = np.ascontiguousarray(np.swapaxes(self.A, 1, 2)).reshape(-1, 3)
        return out

    @cached_property
    def wa(self) -> FloatArray:
        """``skew(omega_i) A_i`` ``(n, 3, 3)``: ``omega x (A b)`` is ``wa b``."""
        out: FloatArray = skew(self.omega) @ self.A
        return out

    @cached_property
    def wa_rows(self) -> FloatArray:
        """:attr:`wa` as ``(3n, 3)``."""
        out: FloatArray = self.wa.reshape(-1, 3)
        return out

    @cached_property
    def wat_rows(self) -> FloatArray:
        """``(skew(omega_i) A_i)^T`` as ``(3n, 3)``."""
        out: FloatArray = np.ascontiguousarray(np.swapaxes(self.wa, 1, 2)).reshape(-1, 3)
        return out

    @cached_property
    def memo(self) -> dict[object, FloatArray]:
        """Other per-batch quantities, computed once by their users (read-only)."""
        return {}

    def body_to_world(self, b: FloatArray) -> FloatArray:
        """``A_i b`` ``(n, 3)``."""
        out: FloatArray = (self.a_rows @ b).reshape(-1, 3)
        return out

    def world_to_body(self, g: FloatArray) -> FloatArray:
        """``A_i^T g`` ``(n, 3)``."""
        out: FloatArray = (self.at_rows @ g).reshape(-1, 3)
        return out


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
        # functions cost more than the work here, and this runs at every evaluation);
        # the same alpha is evaluated several times (the fit, its criteria, its report),
        # so recent frames are kept (they are never modified).
        return _frame(float(w[0]), float(w[1]))

    @staticmethod
    def _build(wx: float, wy: float) -> Frame:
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


@lru_cache(maxsize=256)
def _frame(wx: float, wy: float) -> Frame:
    frame = Frame._build(wx, wy)
    frame.R.flags.writeable = False
    frame.dcols.flags.writeable = False
    return frame


class TermStack:
    """Fills the rows of a model's k pose constraint equations, in order.

    Arrays are allocated once for all k rows; each term writes its rows in place:
    ``rows`` (2, n, k) = (Phi, delta Phi), the Jacobians ``jac`` (2, n, k, p) of both
    (``jacobians``), and the wrench basis ``phi_r``, ``phi_pi`` (``basis``). The fit
    needs no basis, a residual check no Jacobian; a fit of the pose equations alone no
    velocity rows (``velocity=False``: ``delta Phi`` and its Jacobian are left 0).
    Within one evaluation the per-sample products of a body vector (``A b``,
    ``omega x A b``) and of a world direction (``A^T g``, ``(skew(omega) A)^T g``) are
    computed once, whichever terms share them.
    """

    def __init__(self, batch: PoseBatch, p: int, k: int, *, jacobians: bool = True,
                 basis: bool = True, velocity: bool = True) -> None:
        n = len(batch)
        self.batch = batch
        self.row = 0
        self.velocity = velocity
        self.rows = np.empty((2, n, k)) if velocity else np.zeros((2, n, k))
        self.phi_r = np.zeros((n, k, 3)) if basis else None
        self.phi_pi = np.zeros((n, k, 3)) if basis else None
        self.jac = np.zeros((2, n, k, p)) if jacobians else None
        self._body: dict[tuple[int | None, int | None], tuple[FloatArray, FloatArray]] = {}
        self._world: dict[tuple[int, str], tuple[FloatArray, FloatArray]] = {}

    def body_vector(self, alpha: FloatArray, b_slice: slice) -> tuple[FloatArray, FloatArray]:
        """``(A_i b, omega_i x A_i b)`` ``(n, 3)`` each for ``b = alpha[b_slice]`` (the
        second only with velocity rows), once per evaluation (read them, never write)."""
        key = (b_slice.start, b_slice.stop)
        hit = self._body.get(key)
        if hit is None:
            b = alpha[b_slice]
            ab = self.batch.body_to_world(b)
            wab = (self.batch.wa_rows @ b).reshape(-1, 3) if self.velocity else ab
            hit = (ab, wab)
            self._body[key] = hit
        return hit

    def world_direction(self, frame: Frame, axis: str) -> tuple[FloatArray, FloatArray]:
        """``(A_i^T g, (skew(omega_i) A_i)^T g)`` ``(n, 3)`` each for ``g = R e_axis``
        (the second only with velocity rows), once per evaluation."""
        key = (id(frame), axis)
        hit = self._world.get(key)
        if hit is None:
            g = frame.col(axis)
            atg = self.batch.world_to_body(g)
            watg = (self.batch.wat_rows @ g).reshape(-1, 3) if self.velocity else atg
            hit = (atg, watg)
            self._world[key] = hit
        return hit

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
        batch, i, velocity = self.batch, self.row, self.velocity
        g = frame.col(axis)
        if b_slice is None:
            u, vel = batch.r, batch.v
            ab = None
        else:
            ab, wab = self.body_vector(alpha, b_slice)
            u = batch.r + ab
            vel = batch.v + wab if velocity else batch.v
        self.rows[0, :, i] = alpha[c_index] - u @ g
        if velocity:
            self.rows[1, :, i] = -(vel @ g)
        if self.jac is not None:
            dg = frame.dcol(axis)  # (3, 2)
            jac = self.jac
            jac[0, :, i, c_index] = 1.0
            jac[0, :, i, w_slice] = -(u @ dg)
            if velocity:
                jac[1, :, i, w_slice] = -(vel @ dg)
            if b_slice is not None:
                atg, watg = self.world_direction(frame, axis)
                jac[0, :, i, b_slice] = -atg
                if velocity:
                    jac[1, :, i, b_slice] = -watg
        if self.phi_r is not None and self.phi_pi is not None:
            self.phi_r[:, i, :] = -g
            if ab is not None:
                self.phi_pi[:, i, :] = ab @ skew(g).T
        self.row += 1

    def align(
        self, alpha: FloatArray, frame: Frame, axis: str, b_slice: slice, w_slice: slice
    ) -> None:
        """``phi = (A b) . g`` with ``g = R e_axis``."""
        i, velocity = self.row, self.velocity
        g = frame.col(axis)
        ab, wab = self.body_vector(alpha, b_slice)  # A b, omega x (A b)
        self.rows[0, :, i] = ab @ g
        if velocity:
            self.rows[1, :, i] = wab @ g
        if self.jac is not None:
            dg = frame.dcol(axis)
            jac = self.jac
            atg, watg = self.world_direction(frame, axis)
            jac[0, :, i, b_slice] = atg
            jac[0, :, i, w_slice] = ab @ dg
            if velocity:
                jac[1, :, i, b_slice] = watg
                jac[1, :, i, w_slice] = wab @ dg
        if self.phi_pi is not None:
            self.phi_pi[:, i, :] = -(ab @ skew(g).T)  # (A b) x g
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
        batch, i, velocity = self.batch, self.row, self.velocity
        rows = slice(i, i + 3)
        ab, wab = self.body_vector(alpha, b_slice)
        d = alpha[point_slice]
        point = d if frame is None else frame.R @ d
        self.rows[0, :, rows] = batch.r + ab - point
        if velocity:
            self.rows[1, :, rows] = batch.v + wab
        if self.jac is not None:
            jac = self.jac
            jac[0, :, rows, b_slice] = batch.A
            if velocity:
                jac[1, :, rows, b_slice] = batch.wa
            if frame is None:
                jac[0, :, rows, point_slice] = -_EYE3
            else:
                assert w_slice is not None
                jac[0, :, rows, point_slice] = -frame.R
                jac[0, :, rows, w_slice] = -frame.d_times(d)
        if self.phi_r is not None and self.phi_pi is not None:
            self.phi_r[:, rows, :] = _EYE3
            self.phi_pi[:, rows, :] = -skew(ab)
        self.row += 3

    def finish(self) -> Evaluation:
        assert self.row == self.rows.shape[2], "constraint rows left unfilled"
        return Evaluation(rows=self.rows, jac=self.jac, basis_r=self.phi_r,
                          basis_pi=self.phi_pi)


def _missing(what: str) -> ValueError:
    return ValueError(f"this evaluation was made without {what}")


@dataclass(frozen=True)
class Evaluation:
    """A model's pose constraint equations on n samples (k rows, p parameters).

    ``rows`` (2, n, k) = (``phi``, ``delta_phi``); ``jac`` (2, n, k, p) their
    derivatives by alpha (``jac_phi``, ``jac_delta_phi``; None when not asked for);
    ``phi_r``, ``phi_pi`` (n, k, 3) the wrench basis (None when not asked for).
    """

    rows: FloatArray
    jac: FloatArray | None = None
    basis_r: FloatArray | None = None
    basis_pi: FloatArray | None = None

    @property
    def phi(self) -> FloatArray:
        """``Phi`` ``(n, k)``."""
        out: FloatArray = self.rows[0]
        return out

    @property
    def delta_phi(self) -> FloatArray:
        """``delta Phi = Phi_r v + Phi_pi omega`` ``(n, k)``."""
        out: FloatArray = self.rows[1]
        return out

    @property
    def jac_phi(self) -> FloatArray:
        """``d Phi / d alpha`` ``(n, k, p)``."""
        if self.jac is None:
            raise _missing("Jacobians")
        out: FloatArray = self.jac[0]
        return out

    @property
    def jac_delta_phi(self) -> FloatArray:
        """``d delta Phi / d alpha`` ``(n, k, p)``."""
        if self.jac is None:
            raise _missing("Jacobians")
        out: FloatArray = self.jac[1]
        return out

    @property
    def phi_r(self) -> FloatArray:
        """``d Phi / d r`` ``(n, k, 3)``."""
        if self.basis_r is None:
            raise _missing("the wrench basis")
        return self.basis_r

    @property
    def phi_pi(self) -> FloatArray:
        """``d Phi / d pi`` (world virtual rotation) ``(n, k, 3)``."""
        if self.basis_pi is None:
            raise _missing("the wrench basis")
        return self.basis_pi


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
