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
    """The report's parameters of this constraint (docs/format.md, Report)."""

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
    rotation_freedom: ClassVar[str] = "axis"
    criterion_dims: ClassVar[tuple[int, int] | None] = (2, 2)
    #: Below this swing (rad) of the body origin about the axis the arc is a line to the
    #: data: the axis (its radius) is not determined.
    min_swing_rad: ClassVar[float] = np.deg2rad(10.0)

    def swing(self, batch: PoseBatch, alpha: FloatArray) -> float:
        """The angle (rad) the body origin sweeps about the axis (5th to 95th percentile)."""
        rot = Frame.from_w(alpha[W]).R
        rel = batch.r - rot @ alpha[DP]
        phi = np.unwrap(np.arctan2(rel @ rot[:, 1], rel @ rot[:, 0]))
        lo, hi = np.percentile(phi, [5.0, 95.0])
        return float(hi - lo)

    def identifiable(self, batch: PoseBatch, alpha: FloatArray) -> str | None:
        swing = self.swing(batch, alpha)
        if swing < self.min_swing_rad:
            return (f"swing {np.degrees(swing):.1f} deg < {np.degrees(self.min_swing_rad):.0f} "
                    "deg: the arc is a line to the data")
        return None

    def evaluate(self, batch: PoseBatch, alpha: FloatArray, *, jacobians: bool = True,
                 basis: bool = True, velocity: bool = True) -> Evaluation:
        frame = Frame.from_w(alpha[W])
        stack = TermStack(batch, self.n_params, self.n_rows, jacobians=jacobians,
                          basis=basis, velocity=velocity)
        stack.coincide(alpha, b_slice=S, point_slice=DP, frame=frame, w_slice=W)
        stack.align(alpha, frame, "z", b_slice=T, w_slice=W)
        stack.align(alpha, frame, "z", b_slice=S, w_slice=W)
        return stack.finish()

    def parameter_equations(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        r1, g1 = dot_residual(alpha, S, T, self.n_params)
        r2, g2 = unit_residual(alpha, T, self.n_params)
        return np.array([r1, r2]), np.array([g1, g2])

    def kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        """Distance (m) of the body origin from its circle about the axis.

        Departure from Table 2, which measures the body point s* = r + A s_bar against
        the axis: s* carries the orientation noise times |s_bar|, and for a door |s_bar|
        is the door's width (1 degree of tracking noise at 0.5 m is 9 mm), while the
        body origin moves on a circle of radius |s_bar| about the axis, in the plane
        through the axis point s* sits at, whatever the orientation noise. Sliding
        along the axis (a collar) leaves that plane: the criterion rejects it, as the
        hinge forbids it. The orientation is checked by :meth:`orientation_error`.
        """
        rot = Frame.from_w(alpha[W]).R
        a = rot[:, 2]
        rel = batch.r - rot @ alpha[DP]
        axial = rel @ a
        radial = np.linalg.norm(rel - axial[:, None] * a, axis=1) - np.linalg.norm(alpha[S])
        out: FloatArray = np.hypot(axial, radial)
        return out

    def criterion_residuals(
        self, batch: PoseBatch, alpha: FloatArray, length: float
    ) -> FloatArray | None:
        """Per sample: the body origin's axial and radial offsets from its circle (m) and
        the two tilts times ``length`` (see :meth:`orientation_error`)."""
        rot = Frame.from_w(alpha[W]).R
        a = rot[:, 2]
        rel = batch.r - rot @ alpha[DP]
        axial = rel @ a
        radial = np.linalg.norm(rel - axial[:, None] * a, axis=1) - np.linalg.norm(alpha[S])
        lever = max(float(np.linalg.norm(alpha[S])), length)
        tilt_r = np.einsum("nij,j->ni", batch.A, alpha[T]) @ a
        tilt_t = (np.einsum("nij,j->ni", batch.A, alpha[S]) @ a) / lever
        out: FloatArray = np.stack([axial, radial, length * tilt_r, length * tilt_t], axis=1)
        return out

    def paper_kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        """Table 2: distance (m) between the rotation point on the body, s*, and the axis."""
        rot = Frame.from_w(alpha[W]).R
        a = rot[:, 2]
        rel = batch.r + batch.A @ alpha[S] - rot @ alpha[DP]
        out: FloatArray = np.linalg.norm(rel - (rel @ a)[:, None] * a, axis=1)
        return out

    def orientation_error(
        self, batch: PoseBatch, alpha: FloatArray, length: float, phi: FloatArray | None = None
    ) -> FloatArray:
        """The body's two tilts off the axis as a distance (m), each angle times ``length``:
        ``(A t_bar) . a`` (about the radial direction) and ``(A s_bar) . a / |s_bar|``
        (about the tangent; ``|s_bar|`` floored at ``length``), so a long lever arm
        does not turn tracking noise into a large error."""
        values = self.phi(batch, alpha) if phi is None else phi
        lever = max(float(np.linalg.norm(alpha[S])), length)
        out: FloatArray = length * np.hypot(values[:, 3], values[:, 4] / lever)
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
            raise InvalidParametersError("axial_rotation parameters need a reference pose")
        a = unit(np.asarray(params["axis_direction_world"], float))
        point = np.asarray(params["axis_point_world"], float)
        r0 = np.asarray(reference_pose[0], float)
        rel = r0 - point
        foot = point + (rel @ a) * a  # s* for the reference pose
        a_ref = matrices_from_quats_xyzw(reference_pose[1])
        s_bar = a_ref.T @ (foot - r0)
        return _alpha(a, foot, s_bar, a_ref.T @ a)
