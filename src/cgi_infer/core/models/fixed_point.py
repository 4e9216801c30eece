"""Fixed point (ball joint): a body point s* = r + A s_bar held at a world point P.

``Phi = r + A s_bar - P = 0`` (3 equations, 3 DOF left).
``alpha = (P (0:3), s_bar (3:6))``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.models._terms import Evaluation, PoseBatch, TermStack
from cgi_infer.core.models.base import (
    ConstraintModel,
    ReportParameters,
    ReportParams,
    Vec3,
    fixed_point_lstsq,
)

P = slice(0, 3)
S = slice(3, 6)


@dataclass(frozen=True)
class FixedPointParameters(ReportParameters):
    """The report's parameters of this constraint (docs/format.md, Report)."""

    point_world: Vec3
    point_body: Vec3


class FixedPoint(ConstraintModel):
    name: ClassVar[str] = "fixed_point"
    dof: ClassVar[int] = 3
    n_rows: ClassVar[int] = 3
    n_params: ClassVar[int] = 6
    body_point_slice: ClassVar[slice | None] = S
    parameters_type: ClassVar[type[ReportParameters]] = FixedPointParameters

    def evaluate(self, batch: PoseBatch, alpha: FloatArray, *, jacobians: bool = True,
                 basis: bool = True, velocity: bool = True) -> Evaluation:
        stack = TermStack(batch, self.n_params, self.n_rows, jacobians=jacobians,
                          basis=basis, velocity=velocity)
        stack.coincide(alpha, b_slice=S, point_slice=P)
        return stack.finish()

    def parameter_equations(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.zeros(0), np.zeros((0, self.n_params))

    def kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        # Distance between the world point P and the body point s*.
        out: FloatArray = np.linalg.norm(batch.r + batch.A @ alpha[S] - alpha[P], axis=1)
        return out

    def initial_guesses(self, batch: PoseBatch) -> list[FloatArray]:
        s_bar, point = fixed_point_lstsq(batch)
        return [np.concatenate([point, s_bar])]

    def restart_guesses(
        self, batch: PoseBatch, alpha: FloatArray, rng: np.random.Generator, count: int
    ) -> list[FloatArray]:
        # The problem is linear in alpha: the least-squares guess is the optimum.
        return [alpha + rng.normal(scale=0.05, size=self.n_params) for _ in range(count)]

    def normalize(self, alpha: FloatArray, batch: PoseBatch) -> FloatArray:
        return np.array(alpha, dtype=np.float64)

    def report_parameters(self, alpha: FloatArray, batch: PoseBatch) -> ReportParams:
        return {"point_world": alpha[P].tolist(), "point_body": alpha[S].tolist()}

    def alpha_from_report(
        self, params: ReportParams, reference_pose: tuple[FloatArray, FloatArray] | None = None
    ) -> FloatArray:
        return np.concatenate(
            [np.asarray(params["point_world"], float), np.asarray(params["point_body"], float)]
        )
