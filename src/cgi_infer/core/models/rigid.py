"""Rigid (0 DOF): the body held at a fixed world pose, e.g. an object pressed against a
fixture.

With the fixed pose ``(P, A0)``, ``A0 = exp(skew(w0))``, and ``D = A A0^T`` (the body's
turn away from ``A0``, world frame):

* ``Phi_1:3 = r - P`` (the body origin at its place, m),
* ``Phi_4:6 = (1/2) vee(D - D^T)`` (``sin(angle)`` times the turn's axis: the turn in
  radians to first order; these are the model's ``orientation_rows``)

(6 equations, 0 DOF left), no parameter equations. ``alpha = (P (0:3), w0 (3:6))``.

Derivatives (``vee(skew(u) M + M^T skew(u)) = (tr(M) I - M) u``): a world virtual
rotation ``d_pi`` turns ``D`` into ``skew(d_pi) D``, so ``Phi_pi`` of the orientation rows
is ``(1/2)(tr(D) I - D)``; ``A0`` moves by ``skew(J_l(w0) dw0) A0`` (``J_l`` the left
Jacobian), so ``d Phi_4:6 / d w0 = -(1/2)(tr(D) I - D^T) J_l(w0)``.

The reaction spans every wrench (``J = [Phi_r^T; Phi_pi^T]`` is 6 x 6 and regular for
turns below a half turn): the force and moment criteria pass every sample, and the
kinematic criterion (and the rule that it fits at the noise, :meth:`Rigid.kinematic_support`)
decides. There is no allowed motion, so the reaction does no work trivially.

A departure (cgi adds it; the paper has no 0-DOF model): docs/format.md, Constraint types.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.models._terms import Evaluation, PoseBatch
from cgi_infer.core.models.base import (
    ConstraintModel,
    ReportParameters,
    ReportParams,
    Vec3,
    _mean_rotation,
    misfit_reason,
)
from cgi_infer.core.rotations import (
    matrices_from_rotvecs,
    right_jacobians_so3,
    rotvecs_from_matrices,
    skew,
)

P = slice(0, 3)
W = slice(3, 6)
_EYE3 = np.eye(3)
#: Length (m) at which a radian of turn counts as a metre in the closed-form fit's
#: robust weights (the kinematic criterion's L).
_WEIGHT_LENGTH_M = 0.1
_IRLS_ROUNDS = 3


@dataclass(frozen=True)
class RigidParameters(ReportParameters):
    """The report's parameters of this constraint (docs/format.md, Report)."""

    position_world: Vec3
    rotation_vector_world: Vec3


def _trace_minus(d: FloatArray, transpose: bool) -> FloatArray:
    """``tr(D) I - D`` (or ``- D^T``) for ``(n, 3, 3)`` matrices."""
    tr = np.trace(d, axis1=1, axis2=2)
    m = np.swapaxes(d, 1, 2) if transpose else d
    out: FloatArray = tr[:, None, None] * _EYE3 - m
    return out


class Rigid(ConstraintModel):
    name: ClassVar[str] = "rigid"
    dof: ClassVar[int] = 0
    n_rows: ClassVar[int] = 6
    n_params: ClassVar[int] = 6
    parameters_type: ClassVar[type[ReportParameters]] = RigidParameters
    orientation_rows: ClassVar[tuple[tuple[int, bool], ...]] = ((3, True), (4, True),
                                                                 (5, True))
    rotation_freedom: ClassVar[str] = "none"
    closed_form: ClassVar[bool] = True

    def evaluate(self, batch: PoseBatch, alpha: FloatArray, *, jacobians: bool = True,
                 basis: bool = True, velocity: bool = True) -> Evaluation:
        n = len(batch)
        w0 = alpha[W]
        a0 = matrices_from_rotvecs(w0)
        d = batch.A @ a0.T
        s = 0.5 * np.stack([d[:, 2, 1] - d[:, 1, 2], d[:, 0, 2] - d[:, 2, 0],
                            d[:, 1, 0] - d[:, 0, 1]], axis=1)
        m_pi = 0.5 * _trace_minus(d, transpose=False)  # (n, 3, 3)
        rows = np.empty((2, n, 6))
        rows[0, :, :3] = batch.r - alpha[P]
        rows[0, :, 3:] = s
        if velocity:
            rows[1, :, :3] = batch.v
            rows[1, :, 3:] = np.einsum("nij,nj->ni", m_pi, batch.omega)
        else:
            rows[1] = 0.0
        jac = None
        if jacobians:
            jl = right_jacobians_so3(-w0)  # J_l(w0)
            jac = np.zeros((2, n, 6, 6))
            jac[0, :, :3, P] = -_EYE3
            jac[0, :, 3:, W] = -0.5 * _trace_minus(d, transpose=True) @ jl
            if velocity:
                # d/du of (1/2)(tr(D) I - D) omega with dD = -D skew(u):
                # omega s^T - (1/2) D skew(omega)
                dd = np.einsum("ni,nj->nij", batch.omega, s) - 0.5 * d @ skew(batch.omega)
                jac[1, :, 3:, W] = dd @ jl
        basis_r = basis_pi = None
        if basis:
            basis_r = np.zeros((n, 6, 3))
            basis_r[:, :3, :] = _EYE3
            basis_pi = np.zeros((n, 6, 3))
            basis_pi[:, 3:, :] = m_pi
        return Evaluation(rows=rows, jac=jac, basis_r=basis_r, basis_pi=basis_pi)

    def parameter_equations(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.zeros(0), np.zeros((0, self.n_params))

    def kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        # Distance of the body origin from its fixed place (the turn is the orientation
        # part, ``orientation_rows``).
        out: FloatArray = np.linalg.norm(batch.r - alpha[P], axis=1)
        return out

    def kinematic_support(self, batch: PoseBatch, alpha: FloatArray) -> str | None:
        """The body origin's offsets from its place must be noise (a departure, see
        :meth:`ConstraintModel.kinematic_support`): a body that moves, however little,
        is not held rigidly."""
        return misfit_reason(batch.r - alpha[P], "the body origin's offsets from its place")

    def fit_closed_form(self, batch: PoseBatch, tukey_c: float | None) -> FloatArray:
        """The mean position and the chordal mean orientation (the rotation nearest the
        mean matrix); with ``tukey_c``, reweighted a few times by Tukey's biweight of each
        sample's ``hypot(|r - P|, L |turn|)`` at ``tukey_c`` robust scales."""
        from cgi_infer.core.fit import tukey_sqrt_weights  # fit imports the models

        weights = np.ones(len(batch))
        alpha = self._weighted(batch, weights)
        if tukey_c is None:
            return alpha
        for _ in range(_IRLS_ROUNDS):
            phi = self.phi(batch, alpha)
            rho = np.hypot(np.linalg.norm(phi[:, :3], axis=1),
                           _WEIGHT_LENGTH_M * np.linalg.norm(phi[:, 3:], axis=1))
            weights = np.square(tukey_sqrt_weights(rho, tukey_c))
            if float(weights.sum()) <= 0.0:
                break
            alpha = self._weighted(batch, weights)
        return alpha

    @staticmethod
    def _weighted(batch: PoseBatch, weights: FloatArray) -> FloatArray:
        w = weights / max(float(weights.sum()), 1e-300)
        position = w @ batch.r
        mean = np.einsum("n,nij->ij", w, batch.A)
        rot = _mean_rotation(mean[None, :, :])
        return np.concatenate([position, rotvecs_from_matrices(rot)])

    def initial_guesses(self, batch: PoseBatch) -> list[FloatArray]:
        return [self.fit_closed_form(batch, None)]

    def restart_guesses(
        self, batch: PoseBatch, alpha: FloatArray, rng: np.random.Generator, count: int
    ) -> list[FloatArray]:
        # The closed form is the optimum: restarts are small perturbations of it.
        return [alpha + rng.normal(scale=0.01, size=self.n_params) for _ in range(count)]

    def normalize(self, alpha: FloatArray, batch: PoseBatch) -> FloatArray:
        out = np.array(alpha, dtype=np.float64)
        out[W] = rotvecs_from_matrices(matrices_from_rotvecs(out[W]))  # angle in [0, pi]
        return out

    def report_parameters(self, alpha: FloatArray, batch: PoseBatch) -> ReportParams:
        return {"position_world": alpha[P].tolist(),
                "rotation_vector_world": alpha[W].tolist()}

    def alpha_from_report(
        self, params: ReportParams, reference_pose: tuple[FloatArray, FloatArray] | None = None
    ) -> FloatArray:
        return np.concatenate([np.asarray(params["position_world"], float),
                               np.asarray(params["rotation_vector_world"], float)])
