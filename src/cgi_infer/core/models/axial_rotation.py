"""Axial rotation (a hinge, a knob): the body turns about a fixed world axis.

With ``R = exp(skew([wx, wy, 0]))`` and axis direction ``a = R e_z``:
``Phi_1 = r + A s_bar - R [dx dy dz]^T`` (3 rows: the body point s* at the axis point),
``Phi_2 = (A t_bar)^T a``, ``Phi_3 = (A s_bar)^T a`` (5 equations, 1 DOF left) and the
parameter equations ``s_bar . t_bar = 0``, ``t_bar . t_bar - 1 = 0``.
``alpha = (t_bar (0:3), s_bar (3:6), d (6:9), wx, wy (9:11))``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cgi_infer.core.models._terms import (
    Evaluation,
    Frame,
    PoseBatch,
    TermStack,
    dot_residual,
    unit,
    unit_normal_to,
    unit_residual,
)
from cgi_infer.core.models.base import (
    DirectionalModel,
    FloatArray,
    ReportParameters,
    ReportParams,
    Vec3,
    dominant_rotation_axis,
    fixed_point_lstsq,
    upper,
)
from cgi_infer.core.rotations import (
    exp_coords_from_axis,
    matrices_from_quats_xyzw,
    matrices_from_rotvecs,
)

T = slice(0, 3)
S = slice(3, 6)
DP = slice(6, 9)
W = slice(9, 11)


def _alpha(
    axis: FloatArray, point: FloatArray, s_bar: FloatArray, body_axis: FloatArray
) -> FloatArray:
    """alpha from a world axis, a world point on it, a body point and the body axis."""
    a = upper(axis)
    w = exp_coords_from_axis(a)
    rot = matrices_from_rotvecs(np.array([w[0], w[1], 0.0]))
    t_bar = unit_normal_to(body_axis, s_bar)
    return np.concatenate([t_bar, s_bar, rot.T @ point, w])


@dataclass(frozen=True)
class AxialRotationParameters(ReportParameters):
    """The report's parameters of this constraint (CONTRACT section 5)."""

    axis_direction_world: Vec3
    axis_point_world: Vec3
    radius: float


class AxialRotation(DirectionalModel):
    name: ClassVar[str] = "axial_rotation"
    dof: ClassVar[int] = 1
    n_rows: ClassVar[int] = 5
    n_params: ClassVar[int] = 11
    parameters_type: ClassVar[type[ReportParameters]] = AxialRotationParameters
    w_slice: ClassVar[slice] = W
    orientation_rows: ClassVar[tuple[tuple[int, bool], ...]] = ((3, True), (4, False))

    def evaluate(self, batch: PoseBatch, alpha: FloatArray) -> Evaluation:
        frame = Frame.from_w(alpha[W])
        stack = TermStack(batch, self.n_params, self.n_rows)
        stack.coincide(alpha, b_slice=S, point_slice=DP, frame=frame, w_slice=W)
        stack.align(alpha, frame, "z", b_slice=T, w_slice=W)
        stack.align(alpha, frame, "z", b_slice=S, w_slice=W)
        return stack.finish()

    def parameter_equations(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        r1, g1 = dot_residual(alpha, S, T, self.n_params)
        r2, g2 = unit_residual(alpha, T, self.n_params)
        return np.array([r1, r2]), np.stack([g1, g2])

    def kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        # Distance between the rotation point on the body, s*, and its point on the axis.
        point = Frame.from_w(alpha[W]).R @ alpha[DP]
        out: FloatArray = np.linalg.norm(batch.r + batch.A @ alpha[S] - point, axis=1)
        return out

    def guess_for_direction(self, batch: PoseBatch, direction: FloatArray) -> FloatArray:
        a = upper(direction)
        s_bar, point = fixed_point_lstsq(batch)
        body_axis = unit(np.einsum("nji,j->i", batch.A, a))
        shift = s_bar @ body_axis
        # Slide s* along the axis to the foot of the perpendicular from the body origin.
        return _alpha(a, point - shift * a, s_bar - shift * body_axis, body_axis)

    def candidate_directions(self, batch: PoseBatch) -> list[FloatArray]:
        rot_axis, _ = dominant_rotation_axis(batch)
        return [rot_axis]

    def normalize(self, alpha: FloatArray, batch: PoseBatch) -> FloatArray:
        out = np.array(alpha, dtype=np.float64)
        out[T] = unit(out[T])
        return out

    def report_parameters(self, alpha: FloatArray, batch: PoseBatch) -> ReportParams:
        rot = Frame.from_w(alpha[W]).R
        a = rot[:, 2]
        point = rot @ alpha[DP]
        return {
            "axis_direction_world": a.tolist(),
            "axis_point_world": (point - (point @ a) * a).tolist(),
            "radius": float(np.linalg.norm(alpha[S])),
        }

    def alpha_from_report(
        self, params: ReportParams, reference_pose: tuple[FloatArray, FloatArray] | None = None
    ) -> FloatArray:
        if reference_pose is None:
            raise ValueError("axial_rotation parameters need a reference pose")
        a = unit(np.asarray(params["axis_direction_world"], float))
        point = np.asarray(params["axis_point_world"], float)
        r0 = np.asarray(reference_pose[0], float)
        rel = r0 - point
        foot = point + (rel @ a) * a  # s* for the reference pose
        a_ref = matrices_from_quats_xyzw(reference_pose[1])
        s_bar = a_ref.T @ (foot - r0)
        return _alpha(a, foot, s_bar, a_ref.T @ a)
