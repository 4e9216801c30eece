"""Concentric cylinder (collar on a shaft): the body slides along and turns about a
world axis.

With ``R = exp(skew([wx, wy, 0]))``, axis direction ``a = R e_z`` and axis point
``c = R [dx dy 0]^T``, and ``s* = r + A s_bar``:
``Phi_1 = (c - s*)^T R e_x``, ``Phi_2 = (c - s*)^T R e_y`` (s* on the axis),
``Phi_3 = (A t_bar)^T a``, ``Phi_4 = (A s_bar)^T a`` (4 equations, 2 DOF left), and
the parameter equations ``s_bar . t_bar = 0``, ``t_bar . t_bar - 1 = 0``.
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
    unit_normal_to,
    unit_residual,
)
from cgi_infer.core.models.base import (
    DirectionalModel,
    ReportParameters,
    ReportParams,
    Vec3,
    dominant_rotation_axis,
    principal_directions_of_path,
    turn_about,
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


def axis_point_and_body_vectors(
    batch: PoseBatch, axis: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """For a world axis direction: (dx, dy) of the axis, s_bar, t_bar and the frame R.

    Least squares for a body point whose world image stays on a line of direction
    ``axis``; ``s_bar`` is then made perpendicular to the body image of the axis.
    """
    a = upper(axis)
    w = exp_coords_from_axis(a)
    rot = matrices_from_rotvecs(np.array([w[0], w[1], 0.0]))
    ex, ey = rot[:, 0], rot[:, 1]
    n = len(batch)
    # Rows [ (A_i^T e)^T, -1 (dx or dy) ] x = -e . r_i for e in (ex, ey).
    design = np.zeros((2 * n, 5))
    design[:n, :3] = np.einsum("nji,j->ni", batch.A, ex)
    design[n:, :3] = np.einsum("nji,j->ni", batch.A, ey)
    design[:n, 3] = -1.0
    design[n:, 4] = -1.0
    rhs = np.concatenate([-batch.r @ ex, -batch.r @ ey])
    sol = np.linalg.lstsq(design, rhs, rcond=1e-8)[0]
    body_axis = unit(np.einsum("nji,j->i", batch.A, a))
    s_bar = sol[:3] - (sol[:3] @ body_axis) * body_axis
    t_bar = unit_normal_to(body_axis, s_bar)
    return np.array([sol[3], sol[4]]), s_bar, t_bar, rot


@dataclass(frozen=True)
class ConcentricCylinderParameters(ReportParameters):
    """The report's parameters of this constraint (docs/format.md, Report)."""

    axis_direction_world: Vec3
    axis_point_world: Vec3
    point_body: Vec3


class ConcentricCylinder(DirectionalModel):
    name: ClassVar[str] = "concentric_cylinder"
    dof: ClassVar[int] = 2
    n_rows: ClassVar[int] = 4
    n_params: ClassVar[int] = 10
    body_point_slice: ClassVar[slice | None] = S
    parameters_type: ClassVar[type[ReportParameters]] = ConcentricCylinderParameters
    w_slice: ClassVar[slice] = W
    orientation_rows: ClassVar[tuple[tuple[int, bool], ...]] = ((2, True), (3, False))
    rotation_freedom: ClassVar[str] = "axis"
    #: The axis's place is determined by the motion only when the body turns about it
    #: by at least this much: sliding alone fits every parallel axis (a drawer's run).
    min_turn_rad: ClassVar[float] = np.deg2rad(10.0)

    def identifiable(self, batch: PoseBatch, alpha: FloatArray) -> str | None:
        far = super().identifiable(batch, alpha)
        if far is not None:
            return far
        turn = turn_about(batch, alpha[T], self.direction(alpha))  # A t_bar is normal to it
        if turn < self.min_turn_rad:
            return (f"turn about the axis {np.degrees(turn):.1f} deg < "
                    f"{np.degrees(self.min_turn_rad):.0f} deg: sliding alone fits every "
                    "parallel axis")
        return None

    def evaluate(self, batch: PoseBatch, alpha: FloatArray, *, jacobians: bool = True,
                 basis: bool = True, velocity: bool = True) -> Evaluation:
        frame = Frame.from_w(alpha[W])
        stack = TermStack(batch, self.n_params, self.n_rows, jacobians=jacobians,
                          basis=basis, velocity=velocity)
        stack.offset(alpha, frame, "x", c_index=DX, w_slice=W, b_slice=S)
        stack.offset(alpha, frame, "y", c_index=DY, w_slice=W, b_slice=S)
        stack.align(alpha, frame, "z", b_slice=T, w_slice=W)
        stack.align(alpha, frame, "z", b_slice=S, w_slice=W)
        return stack.finish()

    def parameter_equations(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        r1, g1 = dot_residual(alpha, S, T, self.n_params)
        r2, g2 = unit_residual(alpha, T, self.n_params)
        return np.array([r1, r2]), np.array([g1, g2])

    def kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        # Distance between the body point s* and the axis.
        rot = Frame.from_w(alpha[W]).R
        u = batch.r + batch.A @ alpha[S]
        out: FloatArray = np.hypot(alpha[DX] - u @ rot[:, 0], alpha[DY] - u @ rot[:, 1])
        return out

    def guess_for_direction(self, batch: PoseBatch, direction: FloatArray) -> FloatArray:
        dxy, s_bar, t_bar, rot = axis_point_and_body_vectors(batch, direction)
        w = exp_coords_from_axis(rot[:, 2])
        return np.concatenate([t_bar, s_bar, dxy, w])

    def candidate_directions(self, batch: PoseBatch) -> list[FloatArray]:
        _, axes, _ = principal_directions_of_path(batch)
        rot_axis, _ = dominant_rotation_axis(batch)
        return [rot_axis, axes[0]]

    def normalize(self, alpha: FloatArray, batch: PoseBatch) -> FloatArray:
        out = np.array(alpha, dtype=np.float64)
        out[T] = unit(out[T])
        return out

    def report_parameters(self, alpha: FloatArray, batch: PoseBatch) -> ReportParams:
        rot = Frame.from_w(alpha[W]).R
        return {
            "axis_direction_world": rot[:, 2].tolist(),
            "axis_point_world": (alpha[DX] * rot[:, 0] + alpha[DY] * rot[:, 1]).tolist(),
            "point_body": alpha[S].tolist(),
        }

    def alpha_from_report(
        self, params: ReportParams, reference_pose: tuple[FloatArray, FloatArray] | None = None
    ) -> FloatArray:
        a = unit(np.asarray(params["axis_direction_world"], float))
        w = exp_coords_from_axis(a)
        rot = matrices_from_rotvecs(np.array([w[0], w[1], 0.0]))
        point = np.asarray(params["axis_point_world"], float)
        s_bar = np.asarray(params["point_body"], float)
        if reference_pose is None:
            raise InvalidParametersError("concentric_cylinder parameters need a reference pose")
        body_axis = matrices_from_quats_xyzw(reference_pose[1]).T @ a
        t_bar = unit_normal_to(body_axis, s_bar)
        return np.concatenate([t_bar, s_bar, [point @ rot[:, 0], point @ rot[:, 1]], w])
