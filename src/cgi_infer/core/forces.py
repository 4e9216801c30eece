"""Force and moment criteria (paper "Evaluating fit quality using Force and Moment
information").

At every sample the permissible constraint wrenches are the columns of
``J = [Phi_r^T; Phi_pi^T]`` (6 x k), from the virtual-work equations
``Phi_r^T lambda + f = 0``, ``Phi_pi^T lambda + n = 0``. The multipliers are the
least-squares solution for all samples at once (batched pseudo-inverse of the
(n, 6, k) stack, no per-sample optimiser).

Sign convention. The paper writes ``lambda = argmin |Phi_r^T lambda + f|^2 + ...`` and then
``f_residual = f - Phi_r^T lambda``; with its own sign of lambda that residual is
``f + (carried force)``, i.e. about 2 f, not the unexplained force. Here lambda solves
``J lambda ~ (f, n)``, so ``f_react = Phi_r^T lambda`` is the part of the applied force
the constraint carries (the constraint's reaction on the body is its negative), and
``f_residual = f - f_react`` is what the constraint cannot explain, as the paper intends.

Then friction is removed along the unit velocity and unit angular velocity (after the
reaction, as the paper insists), ``f_error = |f_res - (f_res . v_hat) v_hat|`` and
``n_error`` likewise; samples at rest (speed below ``rest_speed``) have no direction
of motion, so nothing is removed there (no division by zero).

``friction="joint"`` instead fits the two friction magnitudes together with the
multipliers (not before them, which the paper rightly rejects): with sequential removal
the reaction fit absorbs part of a friction force whose direction is not orthogonal to
the reaction space, and the rest stays as error.

Two departures from the paper, both switchable off to reproduce it:

(a) gravity: the object's weight (objects of 20-300 g weigh up to 3 N, ten times the
    force thresholds) is modelled by four parameters constant over the segment,
    theta = (m, m c_bar) with c_bar the centre of mass in the body frame. The tool
    supports the weight with the wrench ``G_i theta``, ``G_i = [[-g, 0], [0, skew(g) A_i]]``.
    theta is estimated jointly with the multipliers and friction: every sample's
    error vector (after reaction and friction removal) is linear in theta, so theta
    minimises the sum of the weighted squared errors through 4 x 4 normal equations
    (see :func:`estimate_gravity`). A prior estimate (from free-space motion) can be
    passed instead.
(b) moment weighting: the multiplier fit minimises ``|f|^2 + |n / L|^2`` with a
    characteristic length L (m), so large moments do not bias the forces (the paper
    names that bias as the cause of its fixed-point errors). L = None is the paper.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.choices import FRICTION_MODES
from cgi_infer.core.errors import CoreError
from cgi_infer.core.models import ConstraintModel, PoseBatch
from cgi_infer.core.models._terms import Evaluation
from cgi_infer.core.rotations import check_finite, skew


@dataclass(frozen=True)
class GravityEstimate:
    """Mass (kg) and centre of mass in the body frame (m) of the carried object.

    ``mass_se_kg`` and ``com_se_m`` are standard errors (from the normal equations and
    the criteria's residual variance; None for a prior). ``mass_unobservable`` says why
    the mass is not reported (the constraint carries the weight, or the least-squares
    mass was negative and is bounded at 0), ``com_unobservable`` why the centre of mass
    is not (no mass to speak of, or the constraint carries the moments that would show
    it). ``mass_kg`` and ``com_body`` keep the values used for the criteria.
    """

    mass_kg: float
    com_body: FloatArray
    mass_se_kg: float | None = None
    com_se_m: FloatArray | None = None
    mass_unobservable: str | None = None
    com_unobservable: str | None = None

    @property
    def theta(self) -> FloatArray:
        """The linear parameters ``(m, m c_bar)`` ``(4,)``."""
        return np.concatenate([[self.mass_kg], self.mass_kg * self.com_body])

    @staticmethod
    def from_theta(theta: FloatArray) -> GravityEstimate:
        m = float(theta[0])
        com = theta[1:] / m if abs(m) > 1e-9 else np.zeros(3)
        return GravityEstimate(mass_kg=m, com_body=np.asarray(com, dtype=np.float64))

    def to_report(self) -> dict[str, object]:
        """The candidate's ``gravity`` entry: a quantity the data does not determine is
        null, with the reason under ``not_observable``."""
        reasons = {k: v for k, v in (("mass_kg", self.mass_unobservable),
                                     ("com_body", self.com_unobservable)) if v}
        com_ok = self.mass_unobservable is None and self.com_unobservable is None
        return {
            "mass_kg": None if self.mass_unobservable else self.mass_kg,
            "mass_se_kg": None if self.mass_unobservable else self.mass_se_kg,
            "com_body": self.com_body.tolist() if com_ok else None,
            "com_se_m": (self.com_se_m.tolist() if com_ok and self.com_se_m is not None
                         else None),
            "not_observable": reasons,
        }


#: A direction of theta is unobservable when its eigenvalue of the normal equations is
#: below this fraction of the largest (the constraint's reaction absorbs it).
_THETA_RCOND = 1e-6
#: The mass is unobservable when more than this share of its unit vector lies in the
#: unobservable directions.
_MASS_LEAK = 0.5
#: A centre of mass is reported only for a mass this many standard errors above zero
#: and within this distance (m) of the body origin.
_MASS_SIGNIFICANCE = 3.0
_MAX_COM_M = 1.0


@dataclass(frozen=True)
class WrenchCriteria:
    """Per-sample force/moment analysis of one model, all ``(n, ...)`` arrays.

    ``multipliers`` (n, k); ``f_react``, ``n_react`` the constraint-carried wrench;
    ``f_residual``, ``n_residual`` after removing it; ``f_friction``, ``n_friction`` the
    parts along the motion; ``f_error`` (N), ``n_error`` (N m) ``(n,)``.
    """

    multipliers: FloatArray
    f_react: FloatArray
    n_react: FloatArray
    f_residual: FloatArray
    n_residual: FloatArray
    f_friction: FloatArray
    n_friction: FloatArray
    f_error: FloatArray
    n_error: FloatArray
    gravity: GravityEstimate | None
    #: With a ``noise_sources`` map: ``(n, 4)`` per sample ``tr C_f``, ``tr C_f^2``,
    #: ``tr C_n``, ``tr C_n^2`` of the covariances of the force and moment errors that
    #: the wrench noise leaves after the reaction and friction removal (N^2, N^4, ...).
    noise_moments: FloatArray | None = None


def constraint_wrench_basis(ev: Evaluation) -> FloatArray:
    """``J = [Phi_r^T; Phi_pi^T]`` per sample: ``(n, 6, k)``."""
    return np.concatenate([np.swapaxes(ev.phi_r, 1, 2), np.swapaxes(ev.phi_pi, 1, 2)], axis=1)


def unit_or_zero(vec: FloatArray, threshold: float) -> FloatArray:
    """Rows of ``vec`` (n, 3) scaled to unit length; zero rows where ``|vec| <= threshold``."""
    norm = np.linalg.norm(vec, axis=1, keepdims=True)
    moving = norm > threshold
    return np.where(moving, vec / np.where(moving, norm, 1.0), 0.0)


def gravity_wrench_matrix(batch: PoseBatch, gravity_vector: FloatArray) -> FloatArray:
    """``G_i`` ``(n, 6, 4)``: the tool's wrench supporting the weight is ``G_i theta``."""
    n = len(batch)
    g = np.asarray(gravity_vector, dtype=np.float64)
    out = np.zeros((n, 6, 4))
    out[:, :3, 0] = -g
    out[:, 3:, 1:] = skew(g) @ batch.A
    return out


def _weights(moment_length: float | None) -> FloatArray:
    scale = 1.0 if moment_length is None else 1.0 / moment_length
    return np.array([1.0, 1.0, 1.0, scale, scale, scale])


def estimate_gravity(
    error_maps: FloatArray, wrench: FloatArray, gmat: FloatArray
) -> GravityEstimate:
    """Least-squares theta minimising the weighted criteria errors of all samples.

    The (weighted) error vector of sample i is linear in the applied wrench,
    ``e_i = K_i (w_i - G_i theta)`` with ``K_i`` = weights x friction removal x
    reaction removal (``error_maps`` (n, 6, 6)), so theta solves the 4 x 4 normal
    equations ``sum (K_i G_i)^T (K_i G_i) theta = sum (K_i G_i)^T K_i w_i``
    (minimum norm where the constraint leaves part of theta unobservable).
    """
    kg = error_maps @ gmat
    kw = np.einsum("nij,nj->ni", error_maps, wrench)
    return gravity_from_errors(kg, kw)


def gravity_from_errors(kg: FloatArray, kw: FloatArray) -> GravityEstimate:
    """:func:`estimate_gravity` from the error maps already applied: ``kg = K_i G_i``
    ``(n, 6, 4)`` and ``kw = K_i w_i`` ``(n, 6)``."""
    kg2: FloatArray = kg.reshape(-1, kg.shape[-1])
    normal: FloatArray = kg2.T @ kg2
    rhs: FloatArray = kg2.T @ kw.reshape(-1)
    theta = np.asarray(np.linalg.lstsq(normal, rhs, rcond=1e-9)[0], dtype=np.float64)
    eig, vec = np.linalg.eigh(normal)
    weak = eig < _THETA_RCOND * max(float(eig[-1]), 1e-300)
    resid = kw - kg @ theta
    dof = max(resid.size - int(np.count_nonzero(~weak)), 1)
    inv = (vec[:, ~weak] / eig[~weak]) @ vec[:, ~weak].T
    cov = float(np.sum(resid**2)) / dof * inv
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    mass_leak = float(np.linalg.norm(vec[0, weak]))
    mass_reason = com_reason = None
    if mass_leak > _MASS_LEAK:
        mass_reason = ("the constraint carries the weight: the reaction explains it "
                       "whatever the mass")
    elif theta[0] < 0.0:
        mass_reason = (f"the least-squares mass is negative ({theta[0]:.3g} kg +- "
                       f"{se[0]:.2g}): bounded at 0, no weight modelled")
        theta = np.zeros(4)
    estimate = GravityEstimate.from_theta(theta)
    m = estimate.mass_kg
    com_se = None
    if mass_reason is None:
        if m <= _MASS_SIGNIFICANCE * se[0]:
            com_reason = f"the mass ({m:.3g} kg +- {se[0]:.2g}) is not distinguishable from 0"
        elif float(np.linalg.norm(vec[1:, weak], axis=1).max(initial=0.0)) > _MASS_LEAK:
            com_reason = "the constraint carries the moments that would show it"
        elif float(np.linalg.norm(estimate.com_body)) > _MAX_COM_M:
            com_reason = (f"{np.linalg.norm(estimate.com_body):.3g} m from the body origin: "
                          "not determined by this motion")
        else:  # first order: c = (m c) / m
            jac = np.hstack([-estimate.com_body[:, None] / m, np.eye(3) / m])
            com_se = np.sqrt(np.clip(np.diag(jac @ cov @ jac.T), 0.0, None))
    return GravityEstimate(mass_kg=m, com_body=estimate.com_body,
                           mass_se_kg=None if mass_reason else float(se[0]), com_se_m=com_se,
                           mass_unobservable=mass_reason, com_unobservable=com_reason)


#: Pseudo-inverse cutoff of the multiplier fit (``np.linalg.pinv``'s ``rcond``).
_PINV_RCOND = 1e-9
#: A sample whose QR diagonal falls below this fraction of its largest column norm is
#: (nearly) rank deficient: it is solved by the SVD pseudo-inverse at ``_PINV_RCOND``.
_QR_RCOND = 1e-6


class _BatchedLstsq:
    """The least-squares solutions ``X^+ y`` of ``(n, 6, c)`` stacked systems: modified
    Gram-Schmidt over the batch (a few array operations per column pair instead of an
    SVD per sample), the same as ``np.linalg.pinv(X, rcond=1e-9)`` for every sample of
    full column rank; samples that are (nearly) rank deficient (a zero friction
    direction at rest, a body point on the axis) are solved by that pseudo-inverse."""

    def __init__(self, mats: FloatArray) -> None:
        n, rows, c = mats.shape
        cols = np.ascontiguousarray(np.moveaxis(mats, 2, 0))  # (c, n, rows)
        norms = np.sqrt(np.einsum("cni,cni->cn", cols, cols))
        scale = norms.max(axis=0) if c else np.zeros(n)
        q = cols.copy()
        r = np.zeros((c, c, n))
        ok = np.ones(n, dtype=bool) if c <= rows else np.zeros(n, dtype=bool)
        for j in range(min(c, rows)):
            for i in range(j):
                rij = np.einsum("ni,ni->n", q[i], q[j])
                r[i, j] = rij
                q[j] -= rij[:, None] * q[i]
            rjj = np.sqrt(np.einsum("ni,ni->n", q[j], q[j]))
            good = rjj > _QR_RCOND * scale
            ok &= good
            r[j, j] = rjj
            q[j] /= np.where(good, rjj, 1.0)[:, None]
        self.q, self.r, self.ok = q, r, ok
        # Q per sample (n, c, rows) and its transpose, for batched matrix products (an
        # einsum over these three indices costs ten times more).
        self.qn = np.ascontiguousarray(np.moveaxis(q, 0, 1))
        self.qt = np.swapaxes(self.qn, 1, 2)
        self.bad = np.flatnonzero(~ok)
        self.c = c
        self.pinv = (np.linalg.pinv(mats[self.bad], rcond=_PINV_RCOND) if self.bad.size
                     else np.zeros((0, c, rows)))
        self.mats_bad = mats[self.bad]

    def replace_rows(self, rows: NDArray[np.intp], mats_rows: FloatArray) -> None:
        """Samples ``rows`` take the systems ``mats_rows`` ``(len(rows), 6, c)``, solved by
        the pseudo-inverse (in place: only those samples' work is redone)."""
        if rows.size == 0:
            return
        self.ok[rows] = False
        keep = ~np.isin(self.bad, rows)
        bad = np.concatenate([self.bad[keep], rows])
        order = np.argsort(bad, kind="stable")
        pinv = np.concatenate([self.pinv[keep],
                               np.linalg.pinv(mats_rows, rcond=_PINV_RCOND)])[order]
        mats_bad = np.concatenate([self.mats_bad[keep], mats_rows])[order]
        self.bad, self.pinv, self.mats_bad = bad[order], pinv, mats_bad

    def _project(self, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``Q^T y`` ``(n, c, m)`` and ``y - Q Q^T y`` for ``(n, rows, m)`` right-hand sides
        (Q orthonormal to rounding: one projection suffices)."""
        z = self.qn @ y
        out: FloatArray = y - self.qt @ z
        return z, out

    def residual(self, y: FloatArray) -> FloatArray:
        """``y - X X^+ y`` for ``(n, rows, m)`` right-hand sides."""
        if self.bad.size == len(self.ok):
            all_bad: FloatArray = y - self.mats_bad @ (self.pinv @ y)
            return all_bad
        _, out = self._project(y)
        if self.bad.size:
            yb = y[self.bad]
            out[self.bad] = yb - self.mats_bad @ (self.pinv @ yb)
        return out

    def coefficients(self, y: FloatArray) -> FloatArray:
        """``X^+ y`` ``(n, c)`` for ``(n, rows)`` right-hand sides."""
        if self.bad.size == len(self.ok):
            out: FloatArray = (self.pinv @ y[:, :, None])[:, :, 0]
            return out
        z = np.ascontiguousarray((self.qn @ y[:, :, None])[:, :, 0].T)  # (c, n)
        coef = np.zeros((self.c, y.shape[0]))
        diag = np.where(self.ok, 1.0, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            for j in range(self.c - 1, -1, -1):
                acc = z[j] - np.einsum("in,in->n", self.r[j, j + 1:], coef[j + 1:])
                coef[j] = np.where(self.ok, acc / np.where(self.ok, self.r[j, j], 1.0), 0.0)
        coef *= diag
        out = np.ascontiguousarray(coef.T)
        if self.bad.size:
            out[self.bad] = (self.pinv @ y[self.bad][:, :, None])[:, :, 0]
        return out


def _drop_implausible_friction(solver: _BatchedLstsq, fitted: FloatArray,
                               weights: FloatArray, k: int, wrench: FloatArray,
                               ) -> tuple[FloatArray, NDArray[np.intp]]:
    """``fitted`` with each sample's friction column zeroed where the joint fit needs a
    friction larger than the whole applied wrench (in the fit's metric, ``|f|^2 +
    |n / L|^2``), and those samples: no friction is; such a fit exploits a friction
    direction the reaction nearly spans (a collar's friction force along a hinge's
    measured velocity, off by a degree, and its friction moment then take the axial
    force the hinge carries, with magnitudes a hundred times the wrench)."""
    coef = solver.coefficients(wrench * weights)
    bound = np.linalg.norm(wrench * weights, axis=1)
    out = fitted.copy()
    dropped = np.zeros(len(bound), dtype=bool)
    for j, scale in ((k, 1.0), (k + 1, float(weights[3]))):
        drop = np.abs(coef[:, j]) * scale > bound
        dropped |= drop
        out[:, :, j] = np.where(drop[:, None], 0.0, fitted[:, :, j])
    return out, np.flatnonzero(dropped).astype(np.intp)


def _remove_along_motion(cols: FloatArray, v_hat: FloatArray, w_hat: FloatArray) -> None:
    """The sequential friction removal applied in place to ``(n, 6, m)`` wrench columns:
    each force column's part along ``v_hat`` and moment column's along ``w_hat``
    (a removal within each block, so the same with the moment rows weighted)."""
    for part, hat in ((slice(0, 3), v_hat), (slice(3, 6), w_hat)):
        cols[:, part] -= hat[:, :, None] * (hat[:, None, :] @ cols[:, part])


def _batch_memo(batch: PoseBatch, key: object, make: Callable[[], FloatArray]) -> FloatArray:
    """``make()`` once per batch and ``key`` (read-only)."""
    out = batch.memo.get(key)
    if out is None:
        out = make()
        out.flags.writeable = False
        batch.memo[key] = out
    return out


def wrench_criteria(
    model: ConstraintModel,
    batch: PoseBatch,
    alpha: FloatArray,
    force: FloatArray,
    moment: FloatArray,
    *,
    gravity: bool = True,
    gravity_vector: FloatArray | tuple[float, float, float] = (0.0, 0.0, -9.81),
    moment_length: float | None = 0.1,
    rest_speed: float = 1e-3,
    gravity_prior: GravityEstimate | None = None,
    evaluation: Evaluation | None = None,
    friction: str = "sequential",
    noise_sources: FloatArray | None = None,
    velocity_noise: tuple[float, float] = (0.0, 0.0),
) -> WrenchCriteria:
    """Force and moment errors of ``model`` with parameters ``alpha`` at every sample.

    ``force``, ``moment``: ``(n, 3)`` applied by the tool to the object, moment about the
    body origin, world axes. See the module docstring for the method and departures.

    ``noise_sources`` ``(n, 6, m)``: the noise of the applied wrench as a linear map of
    m independent unit-variance sources (``cgi_infer.core.noise.wrench_noise_sources``).
    The errors are linear in the wrench, ``e_i = F_i (I - B (W B)^+ W) w_i`` (F_i the
    friction removal), so the noise's error is ``E_i = F_i W^-1 P_i W S_i`` with
    ``P_i`` the weighted projection off the fitted columns, and its covariance
    ``E_i E_i^T``: its traces go to ``noise_moments`` (the gravity fit's error, pooled
    over the segment, is left out). ``velocity_noise`` (m/s, rad/s per axis) adds the
    friction's direction error: the friction is removed along the measured unit
    velocity, which errs by about ``s_v / |v|`` across the motion, so a friction of
    magnitude ``|f_fric|`` leaves ``|f_fric| s_v / |v|`` per crossing axis (at most
    ``|f_fric|``), likewise for the moment; ``|f_fric|`` is taken as the applied force
    along the motion, ``|f . v_hat|`` (after the weight), whatever the model.
    """
    check_finite("force", force)
    check_finite("moment", moment)
    ev = model.evaluate(batch, alpha, jacobians=False) if evaluation is None else evaluation
    basis = constraint_wrench_basis(ev)  # (n, 6, k)
    weights = _weights(moment_length)
    wrench = np.concatenate([force, moment], axis=1)
    # The same for every model of a segment: kept with the batch.
    v_hat = _batch_memo(batch, ("v_hat", rest_speed), lambda: unit_or_zero(batch.v, rest_speed))
    w_hat = _batch_memo(batch, ("w_hat", rest_speed),
                        lambda: unit_or_zero(batch.omega, rest_speed))

    if friction not in FRICTION_MODES:
        raise CoreError(
            f"unknown friction removal {friction!r}; choose one of {', '.join(FRICTION_MODES)}"
        )
    k = basis.shape[2]
    # Columns fitted together: the reaction alone (sequential), or reaction and friction.
    if friction == "sequential":
        fitted = basis
    else:
        zeros = np.zeros_like(v_hat)
        friction_cols = np.stack([np.concatenate([v_hat, zeros], axis=1),
                                  np.concatenate([zeros, w_hat], axis=1)], axis=2)
        fitted = np.concatenate([basis, friction_cols], axis=2)
    # coef = (W B)^+ W w; the residual r = w - B coef = (I - B (W B)^+ W) w.
    solver = _BatchedLstsq(fitted * weights[None, :, None])
    if friction != "sequential" and noise_sources is not None:
        fitted, dropped = _drop_implausible_friction(solver, fitted, weights, k, wrench)
        solver.replace_rows(dropped, fitted[dropped] * weights[None, :, None])
    # With the noise to propagate: the weighted projection applied to W once, ``P W``
    # (n, 6, 6); every right-hand side's residual is then a product with it.
    proj_w = None
    if noise_sources is not None:
        proj_w = solver.residual(np.repeat(np.diag(weights)[None], wrench.shape[0], axis=0))

    estimate: GravityEstimate | None = None
    if gravity:
        g_vec = np.asarray(gravity_vector, dtype=np.float64)
        gmat = _batch_memo(batch, ("gravity", g_vec.tobytes()),
                           lambda: gravity_wrench_matrix(batch, g_vec))
        if gravity_prior is None:
            # The weighted error maps K_i = W F_i (I - B (W B)^+ W) (F_i the sequential
            # friction removal, which commutes with W) applied to G_i and w_i.
            cols = np.concatenate([gmat, wrench[:, :, None]], axis=2)
            errs = (solver.residual(cols * weights[None, :, None]) if proj_w is None
                    else proj_w @ cols)
            if friction == "sequential":
                _remove_along_motion(errs, v_hat, w_hat)
            estimate = gravity_from_errors(errs[:, :, :4], errs[:, :, 4])
        else:
            estimate = gravity_prior
        wrench = wrench - gmat @ estimate.theta

    coef = solver.coefficients(wrench * weights)
    lam = coef[:, :k]
    react = (basis @ lam[:, :, None])[:, :, 0]
    f_react, n_react = react[:, :3], react[:, 3:]
    f_res = wrench[:, :3] - f_react
    n_res = wrench[:, 3:] - n_react
    if friction == "sequential":
        f_fric = np.einsum("ni,ni->n", f_res, v_hat)[:, None] * v_hat
        n_fric = np.einsum("ni,ni->n", n_res, w_hat)[:, None] * w_hat
    else:
        f_fric = coef[:, k : k + 1] * v_hat
        n_fric = coef[:, k + 1 : k + 2] * w_hat
    moments = None
    if noise_sources is not None:
        n = wrench.shape[0]
        direction = np.zeros((n, 6, 6))
        for part, hat, speed, s_v in ((slice(0, 3), v_hat, batch.v, velocity_noise[0]),
                                      (slice(3, 6), w_hat, batch.omega, velocity_noise[1])):
            rel = np.minimum(s_v / np.maximum(np.linalg.norm(speed, axis=1), 1e-300), 1.0)
            across = np.eye(3) - hat[:, :, None] * hat[:, None, :]
            # The friction's size: the applied wrench along the motion (an ideal
            # reaction does no work on it), not the model's fitted friction (a wrong
            # model's absorbs what it cannot carry).
            # A friction direction the joint fit dropped (noise) removes nothing.
            fric = np.abs(np.einsum("ni,ni->n", wrench[:, part], hat))
            if friction != "sequential":
                col = k if part.start == 0 else k + 1
                fric = np.where(np.any(fitted[:, :, col] != 0.0, axis=1), fric, 0.0)
            direction[:, part, part] = (fric * rel)[:, None, None] * across
        assert proj_w is not None
        sources = np.concatenate([noise_sources, direction], axis=2)
        err = (proj_w @ sources) / weights[None, :, None]
        if friction == "sequential":
            _remove_along_motion(err, v_hat, w_hat)
        parts = []
        for part in (slice(0, 3), slice(3, 6)):
            cov = err[:, part] @ np.swapaxes(err[:, part], 1, 2)  # (n, 3, 3)
            parts += [np.einsum("nii->n", cov), np.einsum("nij,nij->n", cov, cov)]
        moments = np.stack(parts, axis=1)
    return WrenchCriteria(
        noise_moments=moments,
        multipliers=lam,
        f_react=f_react,
        n_react=n_react,
        f_residual=f_res,
        n_residual=n_res,
        f_friction=f_fric,
        n_friction=n_fric,
        f_error=np.linalg.norm(f_res - f_fric, axis=1),
        n_error=np.linalg.norm(n_res - n_fric, axis=1),
        gravity=estimate,
    )
