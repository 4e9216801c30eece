"""Free (the null model): nothing constrains the body (6 DOF), e.g. an object carried
through the air.

No pose equations (k = 0), no parameters (``alpha`` is empty), no parameter equations.
Its reaction space is empty: it carries nothing, so its force and moment residuals are
the whole object wrench less what the pipeline's own force model removes (the weight,
:mod:`cgi_infer.core.forces`, and the friction along the motion). It passes a sample
exactly where no contact force acts on the object; its kinematic criterion is 0 by
construction. It has the most degrees of freedom of all the models, so every tie of the
votes goes to a constrained model (the paper's fewest-DOF tie-break), and in the
kinematics-only description length it pays ``dof = 6`` free dimensions per sample and
codes no residual: it wins only where every constrained model misfits.

A departure (cgi adds it; the paper has no null model): docs/format.md, Constraint types.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.models._terms import Evaluation, PoseBatch
from cgi_infer.core.models.base import ConstraintModel, ReportParameters, ReportParams


@dataclass(frozen=True)
class FreeParameters(ReportParameters):
    """The report's parameters of the free model: none (``parameters: {}``)."""


class Free(ConstraintModel):
    name: ClassVar[str] = "free"
    dof: ClassVar[int] = 6
    n_rows: ClassVar[int] = 0
    n_params: ClassVar[int] = 0
    parameters_type: ClassVar[type[ReportParameters]] = FreeParameters
    closed_form: ClassVar[bool] = True

    def evaluate(self, batch: PoseBatch, alpha: FloatArray, *, jacobians: bool = True,
                 basis: bool = True, velocity: bool = True) -> Evaluation:
        n = len(batch)
        return Evaluation(
            rows=np.zeros((2, n, 0)),
            jac=np.zeros((2, n, 0, 0)) if jacobians else None,
            basis_r=np.zeros((n, 0, 3)) if basis else None,
            basis_pi=np.zeros((n, 0, 3)) if basis else None,
        )

    def parameter_equations(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.zeros(0), np.zeros((0, 0))

    def kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        # Nothing is constrained: no sample is off the (empty) constraint.
        return np.zeros(len(batch))

    def fit_closed_form(self, batch: PoseBatch, tukey_c: float | None) -> FloatArray:
        """Nothing to fit."""
        return np.zeros(0)

    def initial_guesses(self, batch: PoseBatch) -> list[FloatArray]:
        return [np.zeros(0)]

    def restart_guesses(
        self, batch: PoseBatch, alpha: FloatArray, rng: np.random.Generator, count: int
    ) -> list[FloatArray]:
        return []

    def normalize(self, alpha: FloatArray, batch: PoseBatch) -> FloatArray:
        return np.zeros(0)

    def report_parameters(self, alpha: FloatArray, batch: PoseBatch) -> ReportParams:
        return {}

    def alpha_from_report(
        self, params: ReportParams, reference_pose: tuple[FloatArray, FloatArray] | None = None
    ) -> FloatArray:
        return np.zeros(0)
