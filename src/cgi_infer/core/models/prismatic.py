"""Prismatic motion (a drawer): the body origin moves on a world line and the body
does not turn.

With ``R = exp(skew([wx, wy, 0]))``, line direction ``a = R e_z``, line point
``c = R [dx dy 0]^T``: ``Phi_1 = (c - r)^T R e_x``, ``Phi_2 = (c - r)^T R e_y``,
``Phi_3 = (A s_bar)^T R e_x``, ``Phi_4 = (A s_bar)^T R e_y``, ``Phi_5 = (A t_bar)^T R e_x``
(5 equations, 1 DOF left) and the parameter equations ``s_bar . t_bar = 0``,
``t_bar . t_bar - 1 = 0``, ``s_bar . s_bar - 1 = 0``.
``alpha = (t_bar (0:3), s_bar (3:6), dx (6), dy (7), wx, wy (8:10))``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.errors import InvalidParametersError
from cgi_infer.core.models._terms import (
    Evaluation,
    Frame,
    PoseBatch,
    TermStack,
    dot_residual,
    unit,
    unit_residual,
)
from cgi_infer.core.models.base import (
    DirectionalModel,
    ReportParameters,
    ReportParams,
    Vec3,
    principal_directions_of_path,
    upper,
)
from cgi_infer.core.rotations import (
    exp_coords_from_axis,
    matrices_from_quats_xyzw,
    matrices_from_rotvecs,
)

T = slice(0, 3)
S = slice(3, 6)
DX, DY = 6, 7
W = slice(8, 10)


def _alpha(line_dir: FloatArray, point: FloatArray, a_body: FloatArray) -> FloatArray:
    """alpha from a world line and the body orientation's transpose ``A^T`` (3, 3)."""
    a = upper(line_dir)
    w = exp_coords_from_axis(a)
    rot = matrices_from_rotvecs(np.array([w[0], w[1], 0.0]))
    s_bar = unit(a_body @ a)
    t_bar = a_body @ rot[:, 1]
    t_bar = unit(t_bar - (t_bar @ s_bar) * s_bar)
    return np.concatenate([t_bar, s_bar, [point @ rot[:, 0], point @ rot[:, 1]], w])


@dataclass(frozen=True)
class PrismaticParameters(ReportParameters):
    """The report's parameters of this constraint (docs/format.md, Report)."""

    axis_direction_world: Vec3
    axis_point_world: Vec3


class Prismatic(DirectionalModel):
    name: ClassVar[str] = "prismatic"
    dof: ClassVar[int] = 1
    n_rows: ClassVar[int] = 5
    n_params: ClassVar[int] = 10
    parameters_type: ClassVar[type[ReportParameters]] = PrismaticParameters
    w_slice: ClassVar[slice] = W
    orientation_rows: ClassVar[tuple[tuple[int, bool], ...]] = ((2, True), (3, True), (4, True))
    rotation_freedom: ClassVar[str] = "none"

    def evaluate(self, batch: PoseBatch, alpha: FloatArray, *, jacobians: bool = True,
                 basis: bool = True, velocity: bool = True) -> Evaluation:
        frame = Frame.from_w(alpha[W])
        stack = TermStack(batch, self.n_params, self.n_rows, jacobians=jacobians,
                          basis=basis, velocity=velocity)
        stack.offset(alpha, frame, "x", c_index=DX, w_slice=W, b_slice=None)
        stack.offset(alpha, frame, "y", c_index=DY, w_slice=W, b_slice=None)
        stack.align(alpha, frame, "x", b_slice=S, w_slice=W)
        stack.align(alpha, frame, "y", b_slice=S, w_slice=W)
        stack.align(alpha, frame, "x", b_slice=T, w_slice=W)
        return stack.finish()

    def parameter_equations(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        r1, g1 = dot_residual(alpha, S, T, self.n_params)
        r2, g2 = unit_residual(alpha, T, self.n_params)
        r3, g3 = unit_residual(alpha, S, self.n_params)
        return np.array([r1, r2, r3]), np.array([g1, g2, g3])

    def kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        # Distance between the estimated line and the body origin.
        rot = Frame.from_w(alpha[W]).R
        out: FloatArray = np.hypot(alpha[DX] - batch.r @ rot[:, 0], alpha[DY] - batch.r @ rot[:, 1])
        return out

    def guess_for_direction(self, batch: PoseBatch, direction: FloatArray) -> FloatArray:
        a = upper(direction)
        mean = batch.r.mean(axis=0)
        point = mean - (mean @ a) * a
        return _alpha(a, point, batch.A.mean(axis=0).T)

    def candidate_directions(self, batch: PoseBatch) -> list[FloatArray]:
        _, axes, _ = principal_directions_of_path(batch)
        return [axes[0]]

    def normalize(self, alpha: FloatArray, batch: PoseBatch) -> FloatArray:
        out = np.array(alpha, dtype=np.float64)
        out[T] = unit(out[T])
        out[S] = unit(out[S])
        return out

    def report_parameters(self, alpha: FloatArray, batch: PoseBatch) -> ReportParams:
        rot = Frame.from_w(alpha[W]).R
        return {
            "axis_direction_world": rot[:, 2].tolist(),
            "axis_point_world": (alpha[DX] * rot[:, 0] + alpha[DY] * rot[:, 1]).tolist(),
        }

    def alpha_from_report(
        self, params: ReportParams, reference_pose: tuple[FloatArray, FloatArray] | None = None
    ) -> FloatArray:
        if reference_pose is None:
            raise InvalidParametersError("prismatic parameters need a reference pose")
        a = np.asarray(params["axis_direction_world"], float)
        point = np.asarray(params["axis_point_world"], float)
        return _alpha(a, point, matrices_from_quats_xyzw(reference_pose[1]).T)
