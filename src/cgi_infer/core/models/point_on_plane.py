"""Point on plane (pen tip on paper): a body point s* = r + A s_bar on a world plane.

``Phi_1 = (R [0 0 d]^T - r - A s_bar)^T R [0 0 1]^T = d - n . (r + A s_bar) = 0`` with
``R = exp(skew([wx, wy, 0]))`` and normal ``n = R e_z`` (1 equation, 5 DOF left).
``alpha = (s_bar (0:3), d (3), wx, wy (4:6))``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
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
    is_line,
    path_in_plane,
    principal_directions_of_path,
    upper,
)
from cgi_infer.core.rotations import exp_coords_from_axis

S = slice(0, 3)
D = 3
W = slice(4, 6)


@lru_cache(maxsize=4)
def _hemisphere(count: int) -> FloatArray:
    """``count`` roughly uniform unit vectors with z >= 0 (a Fibonacci lattice; made once
    per count, read-only: every initial guess screens them)."""
    i = np.arange(count) + 0.5
    z = i / count
    phi = np.pi * (1.0 + 5.0**0.5) * i
    rho = np.sqrt(1.0 - z * z)
    out = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class PointOnPlaneParameters(ReportParameters):
    """The report's parameters of this constraint (docs/format.md, Report)."""

    plane_normal_world: Vec3
    plane_offset: float
    point_body: Vec3


class PointOnPlane(DirectionalModel):
    name: ClassVar[str] = "point_on_plane"
    dof: ClassVar[int] = 5
    n_rows: ClassVar[int] = 1
    n_params: ClassVar[int] = 6
    body_point_slice: ClassVar[slice | None] = S
    parameters_type: ClassVar[type[ReportParameters]] = PointOnPlaneParameters
    w_slice: ClassVar[slice] = W

    def evaluate(self, batch: PoseBatch, alpha: FloatArray, *, jacobians: bool = True,
                 basis: bool = True, velocity: bool = True) -> Evaluation:
        frame = Frame.from_w(alpha[W])
        stack = TermStack(batch, self.n_params, self.n_rows, jacobians=jacobians,
                          basis=basis, velocity=velocity)
        stack.offset(alpha, frame, "z", c_index=D, w_slice=W, b_slice=S)
        return stack.finish()

    def parameter_equations(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.zeros(0), np.zeros((0, self.n_params))

    def identifiable(self, batch: PoseBatch, alpha: FloatArray) -> str | None:
        """The plane is determined by the tip's path in it, unless that path is a line
        (:func:`~cgi_infer.core.models.base.path_in_plane`): the body's turns do not
        tell (a pen turns freely about its tip)."""
        far = super().identifiable(batch, alpha)
        if far is not None:
            return far
        tip = batch.r + batch.A @ alpha[S]
        wide, narrow, noise = path_in_plane(tip, self.direction(alpha))
        if is_line(wide, narrow, noise):
            return (f"the tip's path in the plane is a line ({1000 * narrow:.1f} mm across "
                    f"{1000 * wide:.0f} mm, noise {1000 * noise:.2f} mm): every plane "
                    "through it fits")
        return None

    def kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        # Distance between the body point s* and the plane.
        n = Frame.from_w(alpha[W]).col("z")
        out: FloatArray = np.abs(alpha[D] - (batch.r + batch.A @ alpha[S]) @ n)
        return out

    def _solve(self, batch: PoseBatch, normals: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Best ``(s_bar, d)`` for each candidate normal ``(c, 3)``: ``(c, 4)`` and rms residual."""
        # Rows [ (A_i^T n)^T, -1 ] x = -n . r_i, for all candidates at once (batched matrix
        # products: an einsum over three indices costs several times more).
        n, c = len(batch), normals.shape[0]
        an = (batch.at_rows @ normals.T).reshape(n, 3, c)  # A_i^T n_c
        design = np.empty((c, n, 4))
        design[:, :, :3] = np.moveaxis(an, 2, 0)
        design[:, :, 3] = -1.0
        rhs = -(normals @ batch.r.T)  # (c, n)
        design_t = np.swapaxes(design, 1, 2)
        normal_eq = design_t @ design
        ridge = 1e-9 * np.trace(normal_eq, axis1=1, axis2=2)[:, None, None] * np.eye(4)
        sol = np.linalg.solve(normal_eq + ridge, design_t @ rhs[..., None])
        resid = (design @ sol)[..., 0] - rhs
        return sol[..., 0], np.sqrt(np.mean(resid**2, axis=1))

    def guess_for_direction(self, batch: PoseBatch, direction: FloatArray) -> FloatArray:
        n = upper(direction)
        sol, _ = self._solve(batch, n[None, :])
        return np.concatenate([sol[0, :3], [sol[0, 3]], exp_coords_from_axis(n)])

    def candidate_directions(self, batch: PoseBatch) -> list[FloatArray]:
        _, axes, _ = principal_directions_of_path(batch)
        rot_axis, _ = dominant_rotation_axis(batch)
        cands = np.vstack([_hemisphere(96), upper(axes[2]), upper(rot_axis)])
        _, rms = self._solve(batch, cands)
        order = np.argsort(rms)
        return [cands[i] for i in order[:3]]

    def normalize(self, alpha: FloatArray, batch: PoseBatch) -> FloatArray:
        return np.array(alpha, dtype=np.float64)

    def report_parameters(self, alpha: FloatArray, batch: PoseBatch) -> ReportParams:
        return {
            "plane_normal_world": self.direction(alpha).tolist(),
            "plane_offset": float(alpha[D]),
            "point_body": alpha[S].tolist(),
        }

    def alpha_from_report(
        self, params: ReportParams, reference_pose: tuple[FloatArray, FloatArray] | None = None
    ) -> FloatArray:
        n = np.asarray(params["plane_normal_world"], float)
        return np.concatenate(
            [
                np.asarray(params["point_body"], float),
                [float(params["plane_offset"]) / np.linalg.norm(n)],
                exp_coords_from_axis(n),
            ]
        )
