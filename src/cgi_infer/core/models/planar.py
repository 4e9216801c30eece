"""Planar motion (eraser on a whiteboard): the body origin moves in a world plane and
the body turns only about the plane normal.

``Phi_1 = (R [0 0 d]^T - r)^T R e_z = d - n . r``, ``Phi_2 = (A t_bar)^T R e_x``,
``Phi_3 = (A t_bar)^T R e_y`` and the parameter equation ``t_bar . t_bar - 1 = 0``
(3 equations, 3 DOF left). ``alpha = (t_bar (0:3), d (3), wx, wy (4:6))``.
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
    unit,
    unit_residual,
)
from cgi_infer.core.models.base import (
    DirectionalModel,
    ReportParameters,
    ReportParams,
    Vec3,
    dominant_rotation_axis,
    is_line,
    normal_to,
    path_in_plane,
    principal_directions_of_path,
    turn_about,
    upper,
)
from cgi_infer.core.rotations import exp_coords_from_axis, matrices_from_quats_xyzw

T = slice(0, 3)
D = 3
W = slice(4, 6)


@dataclass(frozen=True)
class PlanarParameters(ReportParameters):
    """The report's parameters of this constraint (docs/format.md, Report)."""

    plane_normal_world: Vec3
    plane_offset: float
    normal_body: Vec3


class Planar(DirectionalModel):
    name: ClassVar[str] = "planar"
    dof: ClassVar[int] = 3
    n_rows: ClassVar[int] = 3
    n_params: ClassVar[int] = 6
    parameters_type: ClassVar[type[ReportParameters]] = PlanarParameters
    w_slice: ClassVar[slice] = W
    orientation_rows: ClassVar[tuple[tuple[int, bool], ...]] = ((1, True), (2, True))
    rotation_freedom: ClassVar[str] = "axis"
    #: The plane is determined by the motion when the body turns about its normal by at
    #: least this much (the turn axis is the normal), or when its origin's path in the
    #: plane is not a line (:func:`~cgi_infer.core.models.base.path_in_plane`; a line
    #: lies in every plane through it, e.g. a drawer's).
    min_turn_rad: ClassVar[float] = np.deg2rad(10.0)

    def motion_spread(self, batch: PoseBatch, alpha: FloatArray
                      ) -> tuple[float, float, float, float]:
        """The body's turn about the plane normal (rad, 5th to 95th percentile), the
        wider and narrower extent (m) of its origin's path in the plane and that path's
        white noise (m), see :func:`~cgi_infer.core.models.base.path_in_plane`."""
        n = self.direction(alpha)
        wide, narrow, noise = path_in_plane(batch.r, n)
        return turn_about(batch, normal_to(alpha[T]), n), wide, narrow, noise

    def identifiable(self, batch: PoseBatch, alpha: FloatArray) -> str | None:
        turn, wide, narrow, noise = self.motion_spread(batch, alpha)
        if turn < self.min_turn_rad and is_line(wide, narrow, noise):
            return (f"turn about the normal {np.degrees(turn):.1f} deg < "
                    f"{np.degrees(self.min_turn_rad):.0f} deg and the path in the plane is a "
                    f"line ({1000 * narrow:.1f} mm across {1000 * wide:.0f} mm, noise "
                    f"{1000 * noise:.2f} mm): every plane through it fits")
        return None

    def evaluate(self, batch: PoseBatch, alpha: FloatArray, *, jacobians: bool = True,
                 basis: bool = True, velocity: bool = True) -> Evaluation:
        frame = Frame.from_w(alpha[W])
        stack = TermStack(batch, self.n_params, self.n_rows, jacobians=jacobians,
                          basis=basis, velocity=velocity)
        stack.offset(alpha, frame, "z", c_index=D, w_slice=W, b_slice=None)
        stack.align(alpha, frame, "x", b_slice=T, w_slice=W)
        stack.align(alpha, frame, "y", b_slice=T, w_slice=W)
        return stack.finish()

    def parameter_equations(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        res, grad = unit_residual(alpha, T, self.n_params)
        return np.array([res]), grad[None, :]

    def kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        # Distance between the body origin and the plane.
        n = self.direction(alpha)
        out: FloatArray = np.abs(alpha[D] - batch.r @ n)
        return out

    def guess_for_direction(self, batch: PoseBatch, direction: FloatArray) -> FloatArray:
        n = upper(direction)
        t_bar = unit(np.einsum("nji,j->i", batch.A, n))
        return np.concatenate([t_bar, [float(np.mean(batch.r @ n))], exp_coords_from_axis(n)])

    def candidate_directions(self, batch: PoseBatch) -> list[FloatArray]:
        _, axes, spread = principal_directions_of_path(batch)
        rot_axis, rms_angle = dominant_rotation_axis(batch)
        # The rotation axis is the better cue when the body turns more than it travels
        # (compare the angle with the travel over a 0.1 m lever).
        if rms_angle * 0.1 > spread[1]:
            return [rot_axis, axes[2]]
        return [axes[2], rot_axis]

    def normalize(self, alpha: FloatArray, batch: PoseBatch) -> FloatArray:
        out = np.array(alpha, dtype=np.float64)
        t_bar = unit(out[T])
        # Give normal_body the sign of the world normal.
        if float(np.mean(batch.A @ t_bar @ self.direction(out))) < 0.0:
            t_bar = -t_bar
        out[T] = t_bar
        return out

    def report_parameters(self, alpha: FloatArray, batch: PoseBatch) -> ReportParams:
        return {
            "plane_normal_world": self.direction(alpha).tolist(),
            "plane_offset": float(alpha[D]),
            "normal_body": unit(alpha[T]).tolist(),
        }

    def alpha_from_report(
        self, params: ReportParams, reference_pose: tuple[FloatArray, FloatArray] | None = None
    ) -> FloatArray:
        n = np.asarray(params["plane_normal_world"], float)
        norm = float(np.linalg.norm(n))
        if "normal_body" in params:
            t_bar = unit(np.asarray(params["normal_body"], float))
        elif reference_pose is not None:
            t_bar = matrices_from_quats_xyzw(reference_pose[1]).T @ (n / norm)
        else:
            raise InvalidParametersError(
                "planar parameters need normal_body or a reference orientation")
        return np.concatenate(
            [t_bar, [float(params["plane_offset"]) / norm], exp_coords_from_axis(n)]
        )
