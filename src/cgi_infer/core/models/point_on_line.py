"""Point on line (a tip run along a ruler's edge, a bead on a wire): a body point
s* = r + A s_bar confined to a world line.

With ``R = exp(skew([wx, wy, 0]))``, line direction ``a = R e_z`` and line point
``c = R [dx dy 0]^T`` (the line's point nearest the world origin):
``Phi_1 = dx - (R e_x) . (r + A s_bar)``, ``Phi_2 = dy - (R e_y) . (r + A s_bar)``
(2 equations, 4 DOF left: the slide along the line and any rotation about s*), no
parameter equations. ``alpha = (s_bar (0:3), dx (3), dy (4), wx, wy (5:7))``.

The reaction spans two forces normal to the line, acting at s* (their moment about the
body origin is ``(A s_bar) x f``): it does no work on a slide along ``a`` nor on any
turn about s*.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.models._terms import Evaluation, Frame, PoseBatch, TermStack
from cgi_infer.core.models.base import (
    DirectionalModel,
    ReportParameters,
    ReportParams,
    Vec3,
    dominant_rotation_axis,
    misfit_reason,
    principal_directions,
    principal_directions_of_path,
    upper,
)
from cgi_infer.core.models.point_on_plane import _hemisphere
from cgi_infer.core.noise import white_noise_d3
from cgi_infer.core.rotations import exp_coords_from_axis, skew

S = slice(0, 3)
DX, DY = 3, 4
W = slice(5, 7)

#: The line is determined by the body point's path only when the point slides along it
#: by more than this many white-noise levels of the path (a point that stays put, a
#: ball joint, lies on every line through it).
MIN_SLIDE_NOISE_LEVELS = 20.0
_SLIDE_NOISE_FLOOR_M = 1e-5


@dataclass(frozen=True)
class PointOnLineParameters(ReportParameters):
    """The report's parameters of this constraint (docs/format.md, Report)."""

    line_direction_world: Vec3
    line_point_world: Vec3
    point_body: Vec3


class PointOnLine(DirectionalModel):
    name: ClassVar[str] = "point_on_line"
    dof: ClassVar[int] = 4
    n_rows: ClassVar[int] = 2
    n_params: ClassVar[int] = 7
    body_point_slice: ClassVar[slice | None] = S
    parameters_type: ClassVar[type[ReportParameters]] = PointOnLineParameters
    w_slice: ClassVar[slice] = W

    def evaluate(self, batch: PoseBatch, alpha: FloatArray, *, jacobians: bool = True,
                 basis: bool = True, velocity: bool = True) -> Evaluation:
        frame = Frame.from_w(alpha[W])
        stack = TermStack(batch, self.n_params, self.n_rows, jacobians=jacobians,
                          basis=basis, velocity=velocity)
        stack.offset(alpha, frame, "x", c_index=DX, w_slice=W, b_slice=S)
        stack.offset(alpha, frame, "y", c_index=DY, w_slice=W, b_slice=S)
        return stack.finish()

    def parameter_equations(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.zeros(0), np.zeros((0, self.n_params))

    def kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        # Distance between the body point s* and the line.
        rot = Frame.from_w(alpha[W]).R
        tip = batch.r + batch.A @ alpha[S]
        out: FloatArray = np.hypot(alpha[DX] - tip @ rot[:, 0], alpha[DY] - tip @ rot[:, 1])
        return out

    def slide(self, batch: PoseBatch, alpha: FloatArray) -> tuple[float, float]:
        """How far (m, 5th to 95th percentile) the body point slides along the line, and
        the white noise of its path (m, floored at 10 um)."""
        tip = batch.r + batch.A @ alpha[S]
        along = tip @ self.direction(alpha)
        lo, hi = np.percentile(along, [5.0, 95.0])
        return float(hi - lo), max(white_noise_d3(tip), _SLIDE_NOISE_FLOOR_M)

    def identifiable(self, batch: PoseBatch, alpha: FloatArray) -> str | None:
        """The line is determined by the body point's slide along it; a point that stays
        put lies on every line through it (a ball joint)."""
        far = super().identifiable(batch, alpha)
        if far is not None:
            return far
        slide, noise = self.slide(batch, alpha)
        if slide < MIN_SLIDE_NOISE_LEVELS * noise:
            return (f"the body point slides {1000 * slide:.2f} mm along the line (noise "
                    f"{1000 * noise:.2f} mm): every line through it fits")
        return None

    def kinematic_support(self, batch: PoseBatch, alpha: FloatArray) -> str | None:
        """The body point's offsets from the line must be noise (a departure, see
        :meth:`ConstraintModel.kinematic_support`): on a pen tip's planar path some body
        point keeps within a few mm of a line, inside twice the noise."""
        return misfit_reason(self.phi(batch, alpha), "the body point's offsets from the line")

    def _solve(self, batch: PoseBatch, directions: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Best ``(s_bar, dx, dy)`` for each candidate direction ``(c, 3)``: ``(c, 5)``
        and the rms distance from the line."""
        n, c = len(batch), directions.shape[0]
        frames = _frames_of(directions)
        ex, ey = frames[:, :, 0], frames[:, :, 1]  # (c, 3)
        design = np.zeros((c, 2 * n, 5))
        # Rows [ (A_i^T e)^T, -1 (dx or dy) ] x = -e . r_i.
        design[:, :n, :3] = np.moveaxis((batch.at_rows @ ex.T).reshape(n, 3, c), 2, 0)
        design[:, n:, :3] = np.moveaxis((batch.at_rows @ ey.T).reshape(n, 3, c), 2, 0)
        design[:, :n, 3] = -1.0
        design[:, n:, 4] = -1.0
        rhs = -np.concatenate([ex @ batch.r.T, ey @ batch.r.T], axis=1)  # (c, 2n)
        design_t = np.swapaxes(design, 1, 2)
        normal_eq = design_t @ design
        ridge = 1e-9 * np.trace(normal_eq, axis1=1, axis2=2)[:, None, None] * np.eye(5)
        sol = np.linalg.solve(normal_eq + ridge, design_t @ rhs[..., None])
        resid = (design @ sol)[..., 0] - rhs
        return sol[..., 0], np.sqrt(2.0 * np.mean(resid**2, axis=1))

    def guess_for_direction(self, batch: PoseBatch, direction: FloatArray) -> FloatArray:
        a = upper(direction)
        sol, _ = self._solve(batch, a[None, :])
        return np.concatenate([sol[0, :3], sol[0, 3:5], exp_coords_from_axis(a)])

    def candidate_directions(self, batch: PoseBatch) -> list[FloatArray]:
        _, axes, _ = principal_directions_of_path(batch)
        rot_axis, _ = dominant_rotation_axis(batch)
        cands = np.vstack([_hemisphere(96), upper(axes[0]), upper(rot_axis)])
        sol, rms = self._solve(batch, cands)
        # Refine the best few: the principal direction of their body point's path.
        order = np.argsort(rms)[:3]
        refined = []
        for i in order:
            tip = batch.r + batch.A @ sol[i, :3]
            refined.append(upper(principal_directions(tip)[1][0]))
        more = np.vstack([cands[order], np.array(refined)])
        _, rms2 = self._solve(batch, more)
        return [more[i] for i in np.argsort(rms2)[:3]]

    def normalize(self, alpha: FloatArray, batch: PoseBatch) -> FloatArray:
        return np.array(alpha, dtype=np.float64)

    def report_parameters(self, alpha: FloatArray, batch: PoseBatch) -> ReportParams:
        rot = Frame.from_w(alpha[W]).R
        return {
            "line_direction_world": rot[:, 2].tolist(),
            "line_point_world": (alpha[DX] * rot[:, 0] + alpha[DY] * rot[:, 1]).tolist(),
            "point_body": alpha[S].tolist(),
        }

    def alpha_from_report(
        self, params: ReportParams, reference_pose: tuple[FloatArray, FloatArray] | None = None
    ) -> FloatArray:
        a = upper(np.asarray(params["line_direction_world"], float))
        point = np.asarray(params["line_point_world"], float)
        rot = Frame.from_w(exp_coords_from_axis(a)).R
        return np.concatenate([np.asarray(params["point_body"], float),
                               [point @ rot[:, 0], point @ rot[:, 1]],
                               exp_coords_from_axis(a)])


def _frames_of(directions: FloatArray) -> FloatArray:
    """The model's frames ``R = exp(skew([wx, wy, 0]))`` (``Frame.from_w``) of ``(c, 3)``
    unit directions with a non-negative z (their third columns), at once:
    the rotation about ``e_z x d`` taking ``e_z`` onto ``d``,
    ``R = I + K + K^2 / (1 + d_z)`` with ``K = skew(e_z x d)``."""
    d = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    k = np.stack([-d[:, 1], d[:, 0], np.zeros(len(d))], axis=1)
    kk = skew(k)
    out: FloatArray = np.eye(3) + kk + (kk @ kk) / (1.0 + d[:, 2])[:, None, None]
    return out

