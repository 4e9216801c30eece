"""Kinematic fit of a constraint model (paper section "Fitting Geometric Models").

The paper estimates ``alpha = argmin sum_i (Phi_i^T Phi_i + dPhi_i^T dPhi_i)`` over the
fit samples with BFGS. The parameter equations (``t . t = 1`` ...) belong to ``Phi``
in the paper, so they enter that sum once per sample, i.e. with weight n.

Departure: ``dPhi`` (m/s) is weighted by a time ``velocity_weight_s`` (default 0.1 s)
so both terms are lengths. Differentiated mocap velocities are about ten times noisier
(1 mm/s) than positions (0.1 mm); with the paper's weight 1 s the velocity rows dominate
and, e.g., a pen tip comes out over 1 mm off. ``velocity_weight_s=1`` is the paper.

Default here: that objective as a stacked residual vector
``[Phi (n k), tau dPhi (n k), sqrt(n) Phi_p (m)]`` minimised by Levenberg-Marquardt
(MINPACK's ``lmder``, the algorithm of ``scipy.optimize.least_squares(method="lm")``,
here on the normal equations of the analytic Jacobian: :func:`levenberg_marquardt`),
from data-driven initial guesses plus random restarts. ``optimizer="bfgs"`` minimises the
scalar objective with BFGS as the paper did, with its exact gradient ``2 J^T res``.

Robust fit (departure, ``loss="tukey"``, the default): real tracks carry gross outliers
(single-frame pose jumps, orientation flips), which a least-squares fit follows. Each
sample's pose rows (norm ``|Phi_i|``) and velocity rows (``|tau dPhi_i|``) get Tukey's
biweight ``w = (1 - (rho / c)^2)^2`` (0 beyond c), with ``c = 10 x`` the robust scale of
that group's norms (1.4826 x their median, the noise level of the data itself; a pose
outlier corrupts the velocities of a whole differentiation window, so the groups keep
their own scales): samples
within a few noise levels keep nearly full weight, gross outliers none. The weighted
problem is solved by LM, re-weighted until the weights settle (iteratively reweighted
least squares: every round is the same analytic-Jacobian LM). The starts are ranked by
the median residual (least median of squares) and include the data-driven guesses on
small random subsets of the samples (a RANSAC-style draw: a subset free of outliers gives
a clean start). ``loss="linear"`` is the plain least-squares objective (the paper's).

Convergence: the final LM run continues in rounds up to ``max_nfev`` evaluations; a fit
that still has not converged is redone from the next best start, and is reported with
``success=False`` when that fails too (such a fit cannot win the selection).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares, minimize

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.choices import LOSSES, OPTIMIZERS
from cgi_infer.core.errors import CoreError
from cgi_infer.core.models import ConstraintModel, PoseBatch
from cgi_infer.core.models._terms import Evaluation
from cgi_infer.core.rotations import check_finite
from cgi_infer.core.samples import Samples

#: Tukey constant (times the robust scale of the residual norms). Far larger than the
#: 4.685 of 95 % Gaussian efficiency: samples within several noise levels keep nearly full
#: weight, so a wrong model cannot make itself fit by discounting the part of a segment
#: it does not explain (with Cauchy weights at 2.4 and 5 scales a hinge fitted to a collar
#: or a ball joint gained votes that way in the seeded classification matrix), while gross
#: outliers (pose jumps of tens to hundreds of noise levels) get none.
TUKEY_C = 10.0
#: A sample whose residual norm exceeds this many robust scales is an outlier (weight 0).
OUTLIER_SCALES = TUKEY_C
#: Tukey constant of the winner's final geometry fit (:func:`tighten_fit`): the standard
#: 4.685 (95 % Gaussian efficiency). The wide ``TUKEY_C`` keeps the comparison between
#: models honest; once the model is chosen, samples at 5-10 noise levels (the velocity
#: rows of an outlier's Savitzky-Golay neighbours, tracker glitches) no longer pull its
#: axis: on the seeded kinematics matrix (3 % gross outliers) the worst drawer axis went
#: from 4.5 to 0.8 degrees.
GEOMETRY_TUKEY_C = 4.685
#: Default evaluation budget of the final run of :func:`fit_model` (all rounds); a fit
#: that matters for the selection and has not converged gets :data:`REFINE_NFEV` more
#: (:func:`refine_fit`).
MAX_NFEV = 40
REFINE_NFEV = 150


@dataclass(frozen=True)
class FitResult:
    """Outcome of fitting one model (scipy.optimize-style record).

    ``cost`` is the paper's objective at ``alpha`` on the fit samples (sum of squares,
    parameter equations weighted by n); ``nfev`` counts residual evaluations over all
    starts; ``starts`` is the number of starting points tried. ``scale`` is the robust
    scale (m) of the per-sample pose-row residual norms at ``alpha`` (1.4826 x their
    median); ``n_outliers`` the fit samples beyond ``OUTLIER_SCALES`` of it (0 for
    ``linear``).
    """

    model: str
    alpha: FloatArray
    success: bool
    message: str
    cost: float
    nfev: int
    n_fit_samples: int
    starts: int
    scale: float = 0.0
    n_outliers: int = 0
    loss: str = "linear"


_LAST_BATCH: tuple[weakref.ref[Samples], weakref.ref[PoseBatch]] | None = None


def batch_from_samples(samples: Samples) -> PoseBatch:
    """The pose batch (r, A, v, omega) of ``samples``. The last one made is reused while
    it is alive, for the same (unchanging) samples object: a segment's inference asks
    for it for every candidate, and the batch carries the per-sample products its
    models share (held weakly: it goes with the inference that made it)."""
    global _LAST_BATCH
    if _LAST_BATCH is not None and _LAST_BATCH[0]() is samples:
        alive = _LAST_BATCH[1]()
        if alive is not None:
            return alive
    batch = PoseBatch(
        r=samples.position,
        A=samples.rotation,
        v=samples.velocity,
        omega=samples.angular_velocity,
    )
    _LAST_BATCH = (weakref.ref(samples), weakref.ref(batch))
    return batch


def fit_sample_indices(n: int, fit_samples: int, rng: np.random.Generator) -> NDArray[np.intp]:
    """All indices (``fit_samples`` <= 0 or >= n), else ``fit_samples`` random ones, sorted.

    Random samples across the whole segment beat contiguous ones (paper Figure 6).
    """
    if fit_samples <= 0 or fit_samples >= n:
        return np.arange(n)
    return np.sort(rng.choice(n, size=fit_samples, replace=False))


#: Default weight (s) of the velocity equations: about the ratio of mocap position
#: noise to differentiated-velocity noise (0.1 mm vs 1 mm/s); 1.0 is the paper.
VELOCITY_WEIGHT_S = 0.1
#: Default weight (m) of the angle equations (``(A t) . g``, a sine) in the objective:
#: 1.0 is the paper (a radian weighs as much as a metre, so a degree of tracking noise
#: outweighs 17 mm of position error); kinematics-only inference uses the criterion's
#: L = 0.1 m (``InferenceOptions.angle_weight_m``).
ANGLE_WEIGHT_M = 1.0


def _row_scale(model: ConstraintModel, angle_weight_m: float) -> FloatArray:
    """``(k,)`` weights of the pose equations: ``angle_weight_m`` for the angle rows."""
    scale = np.ones(model.n_rows)
    for row, is_angle in model.orientation_rows:
        if is_angle:
            scale[row] = angle_weight_m
    return scale


_STACK_SCALES: dict[tuple[type, float, float], FloatArray] = {}


def _stack_scale(model: ConstraintModel, velocity_weight_s: float,
                 angle_weight_m: float) -> FloatArray:
    """``(2, 1, k)`` weights of the pose rows and the velocity rows (``tau`` times);
    read-only (kept per model type and weights)."""
    key = (type(model), velocity_weight_s, angle_weight_m)
    out = _STACK_SCALES.get(key)
    if out is None:
        w = _row_scale(model, angle_weight_m)
        out = np.stack([w, velocity_weight_s * w])[:, None, :]
        out.flags.writeable = False
        _STACK_SCALES[key] = out
    return out


def median(x: FloatArray) -> float:
    """``np.median`` of a 1-d array (the same number, by one partition)."""
    n = x.size
    k = n // 2
    if n % 2:
        return float(np.partition(x, k)[k])
    part = np.partition(x, (k - 1, k))
    return float((part[k - 1] + part[k]) / 2.0)


def quantile(x: FloatArray, q: float) -> float:
    """``np.quantile(x, q)`` (linear interpolation) of a 1-d array, by one partition."""
    virtual = q * (x.size - 1)
    lo = math.floor(virtual)
    hi = min(lo + 1, x.size - 1)
    part = np.partition(x, (lo, hi))
    a, b = float(part[lo]), float(part[hi])
    t = virtual - lo
    return b - (b - a) * (1.0 - t) if t >= 0.5 else a + (b - a) * t


def _residuals(
    model: ConstraintModel, batch: PoseBatch, alpha: FloatArray, velocity_weight_s: float,
    angle_weight_m: float = 1.0,
) -> FloatArray:
    ev = model.evaluate(batch, alpha, jacobians=False, basis=False)
    pres, _ = model.parameter_equations(alpha)
    scale = _stack_scale(model, velocity_weight_s, angle_weight_m)
    return np.concatenate([(ev.rows * scale).ravel(), np.sqrt(len(batch)) * pres])


def _normal_equations(
    model: ConstraintModel, batch: PoseBatch, alpha: FloatArray, scale: FloatArray,
    pose_only: bool = False,
) -> tuple[float, FloatArray, FloatArray]:
    """The objective ``|res|^2`` of the stacked residuals ``res = [Phi, tau dPhi,
    sqrt(n) Phi_p]`` (the pose and velocity rows times ``scale``, (2, n, k) or
    broadcastable), and with their Jacobian J: ``J^T J`` and ``J^T res`` (all that
    Levenberg-Marquardt needs; J itself is never stacked). ``pose_only``: the velocity
    rows' weight is 0, so they are neither evaluated nor multiplied (the same numbers,
    half the work)."""
    ev = model.evaluate(batch, alpha, basis=False, velocity=not pose_only)
    assert ev.jac is not None
    pres, pjac = model.parameter_equations(alpha)
    n = len(batch)
    rows, jac = ev.rows, ev.jac
    if pose_only:
        rows, jac, scale = rows[0], jac[0], scale[0]
    rows *= scale  # the evaluation's own arrays: scaled in place
    jac *= scale[..., None]
    rows, jac = rows.reshape(-1), jac.reshape(rows.size, model.n_params)
    cost = float(rows @ rows) + n * float(pres @ pres)
    h = jac.T @ jac + n * (pjac.T @ pjac)
    g = jac.T @ rows + n * (pjac.T @ pres)
    return cost, h, g


def objective(
    model: ConstraintModel,
    batch: PoseBatch,
    alpha: FloatArray,
    velocity_weight_s: float = VELOCITY_WEIGHT_S,
    angle_weight_m: float = 1.0,
) -> float:
    """The fit objective at ``alpha`` (see module docstring); ``velocity_weight_s=1`` and
    ``angle_weight_m=1`` are the paper's."""
    ev = model.evaluate(batch, alpha, jacobians=False, basis=False)
    flat = (ev.rows * _stack_scale(model, velocity_weight_s, angle_weight_m)).ravel()
    pres, _ = model.parameter_equations(alpha)
    return float(flat @ flat) + len(batch) * float(pres @ pres)


class _Cache:
    """The objective and its normal equations, evaluated once per alpha."""

    def __init__(self, model: ConstraintModel, batch: PoseBatch, velocity_weight_s: float,
                 angle_weight_m: float = 1.0, tukey_c: float = TUKEY_C) -> None:
        self.model = model
        self.tukey_c = tukey_c
        self.batch = batch
        self.tau = velocity_weight_s
        self.angle = angle_weight_m
        self.key: bytes | None = None
        self.value: tuple[float, FloatArray, FloatArray] = (0.0, np.zeros((0, 0)), np.zeros(0))
        self.nfev = 0
        self.base_scale = _stack_scale(model, velocity_weight_s, angle_weight_m)
        self.scale = self.base_scale
        self.version = 0
        self.memo: dict[bytes, tuple[FloatArray, FloatArray, float]] = {}

    def set_sample_weights(self, sqrt_w: FloatArray | None) -> None:
        """Weight sample i's pose rows by ``sqrt_w[i, 0]`` and its velocity rows by
        ``sqrt_w[i, 1]`` (``(n, 2)``; None: unweighted)."""
        if sqrt_w is None:
            self.scale = self.base_scale
        else:
            self.scale = self.base_scale * sqrt_w.T[:, :, None]
        self.version += 1
        self.key = None

    def normal_equations(self, alpha: FloatArray) -> tuple[float, FloatArray, FloatArray]:
        """``(|res|^2, J^T J, J^T res)`` at ``alpha`` (see :func:`_normal_equations`)."""
        key = alpha.tobytes() + self.version.to_bytes(8, "little")
        if key != self.key:
            self.value = _normal_equations(self.model, self.batch, alpha, self.scale,
                                           pose_only=self.tau == 0.0)
            self.key = key
            self.nfev += 1
        return self.value

    def value_and_gradient(self, alpha: FloatArray) -> tuple[float, FloatArray]:
        cost, _, g = self.normal_equations(alpha)
        return cost, 2.0 * g

    def _unweighted(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray, float]:
        key = alpha.tobytes()
        hit = self.memo.get(key)
        if hit is None:
            ev = self.model.evaluate(self.batch, alpha, jacobians=False, basis=False,
                                     velocity=self.tau != 0.0)
            scaled = ev.rows * self.base_scale
            pose, vel = _row_norms(scaled)
            pres, _ = self.model.parameter_equations(alpha)
            flat = scaled.ravel()
            hit = (pose, vel, float(flat @ flat) + len(self.batch) * float(pres @ pres))
            self.memo[key] = hit
        return hit

    def parts(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        """:func:`sample_residual_parts` at ``alpha`` (kept per alpha)."""
        pose, vel, _ = self._unweighted(alpha)
        return pose, vel

    def norms(self, alpha: FloatArray) -> FloatArray:
        """:func:`sample_residual_norms` at ``alpha``."""
        pose, vel, _ = self._unweighted(alpha)
        out: FloatArray = np.sqrt(pose * pose + vel * vel)
        return out

    def objective(self, alpha: FloatArray) -> float:
        """:func:`objective` at ``alpha`` (kept per alpha)."""
        return self._unweighted(alpha)[2]


#: LM's relative tolerances (scipy's defaults): 1e-10 left a third of the wrong models'
#: fits crawling at their budget with nothing left to gain at the noise level.
_TOL = 1e-8


def _solve(
    cache: _Cache, alpha0: FloatArray, optimizer: str, max_nfev: int = 40
) -> tuple[FloatArray, bool, str]:
    if optimizer == "least_squares":
        return levenberg_marquardt(cache.normal_equations, alpha0, max_nfev=max_nfev)
    out = minimize(
        cache.value_and_gradient,
        alpha0,
        jac=True,
        method="BFGS",
        options={"gtol": 1e-10, "maxiter": 10 * max_nfev},
    )
    return np.asarray(out.x, dtype=np.float64), bool(out.success), str(out.message)


_EPS = float(np.finfo(np.float64).eps)
_DWARF = float(np.finfo(np.float64).tiny)
#: The messages of ``scipy.optimize.least_squares`` for MINPACK's exit codes.
_LM_MESSAGES = {
    1: "`ftol` termination condition is satisfied.",
    2: "`xtol` termination condition is satisfied.",
    3: "Both `ftol` and `xtol` termination conditions are satisfied.",
    4: "`gtol` termination condition is satisfied.",
    5: "The maximum number of function evaluations is exceeded.",
    6: "`ftol` is too small: no further reduction in the sum of squares is possible.",
    7: "`xtol` is too small: no further improvement in the solution is possible.",
    8: "`gtol` is too small: the residuals are orthogonal to the Jacobian to machine "
       "precision.",
}


def _norm(v: FloatArray) -> float:
    return math.sqrt(float(v @ v))


def _lm_parameter(
    lam: FloatArray, vec: FloatArray, c: FloatArray, delta: float, par: float
) -> tuple[float, FloatArray]:
    """MINPACK's ``lmpar`` in the scaled variables, from the eigen-decomposition
    ``(lam, vec)`` of the scaled normal matrix and the scaled gradient ``c`` (in its
    eigenbasis): the damping ``par`` whose step ``q = (H + par I)^-1 g`` has a length
    within 10 % of ``delta`` (0 when the Gauss-Newton step is shorter), and that step."""
    singular = lam <= _EPS * max(float(lam[-1]), 0.0) * lam.size
    inv = np.where(singular, 0.0, 1.0 / np.where(singular, 1.0, lam))
    q = vec @ (c * inv)
    dxnorm = _norm(q)
    fp = dxnorm - delta
    if fp <= 0.1 * delta:
        return 0.0, q
    parl = 0.0
    if not bool(np.any(singular)):
        parl = fp * dxnorm * dxnorm / (delta * float(np.sum(c * c * inv**3)))
    gnorm = _norm(c)
    paru = gnorm / delta
    if paru == 0.0:
        paru = _DWARF / min(delta, 0.1)
    par = min(max(par, parl), paru)
    if par == 0.0:
        par = gnorm / dxnorm
    for it in range(1, 11):
        if par == 0.0:
            par = max(_DWARF, 0.001 * paru)
        d = np.maximum(lam, 0.0) + par
        q = vec @ (c / d)
        dxnorm = _norm(q)
        previous, fp = fp, dxnorm - delta
        if (abs(fp) <= 0.1 * delta or (parl == 0.0 and fp <= previous < 0.0)
                or it == 10):
            break
        parc = fp * dxnorm * dxnorm / (delta * float(np.sum(c * c / d**3)))
        if fp > 0.0:
            parl = max(parl, par)
        elif fp < 0.0:
            paru = min(paru, par)
        par = max(parl, par + parc)
    return par, q


def levenberg_marquardt(
    fun: Callable[[FloatArray], tuple[float, FloatArray, FloatArray]], x0: FloatArray, *,
    max_nfev: int, ftol: float = _TOL, xtol: float = _TOL, gtol: float = _TOL,
    factor: float = 100.0,
) -> tuple[FloatArray, bool, str]:
    """Minimise ``|f(x)|^2`` by Levenberg-Marquardt: MINPACK's ``lmder`` (the algorithm
    of ``scipy.optimize.least_squares(method="lm")``: Moré's trust region with the
    variables scaled by the Jacobian's column norms, the same step-bound updates and
    convergence tests) on the normal equations of the scaled Jacobian (eigen-decomposed,
    a few parameters), without scipy's per-call overhead. ``fun(x)`` returns the sum
    of squares ``|f|^2``, ``J^T J`` and ``J^T f``; ``max_nfev`` bounds its calls.
    Returns the solution, whether a convergence test (ftol, xtol, gtol) was met, and
    the message (scipy's wording)."""
    x = np.array(x0, dtype=np.float64)
    cost, h, g = fun(x)
    nfev = 1
    fnorm = math.sqrt(cost)
    par = 0.0
    first = True
    info = 0
    diag = np.ones(x.size)
    delta = xnorm = 0.0
    while info == 0:
        acnorm = np.sqrt(np.maximum(np.diag(h), 0.0))
        if first:
            diag = np.where(acnorm == 0.0, 1.0, acnorm)
            xnorm = _norm(diag * x)
            delta = factor * xnorm if xnorm != 0.0 else factor
        gnorm = 0.0
        if fnorm != 0.0:
            live = acnorm != 0.0
            if np.any(live):
                gnorm = float(np.max(np.abs(g[live]) / acnorm[live])) / fnorm
        if gnorm <= gtol:
            info = 4
            break
        diag = np.maximum(diag, acnorm)
        lam, vec = np.linalg.eigh(h / np.outer(diag, diag))
        c = vec.T @ (g / diag)
        while True:
            par, q = _lm_parameter(lam, vec, c, delta, par)
            step = -q / diag
            pnorm = _norm(q)
            if first:
                delta = min(delta, pnorm)
            trial = x + step
            cost1, h1, g1 = fun(trial)
            nfev += 1
            fnorm1 = math.sqrt(cost1)
            actred = 1.0 - (fnorm1 / fnorm) ** 2 if 0.1 * fnorm1 < fnorm else -1.0
            temp1 = math.sqrt(max(float(step @ h @ step), 0.0)) / fnorm
            temp2 = math.sqrt(par) * pnorm / fnorm
            prered = temp1**2 + temp2**2 / 0.5
            dirder = -(temp1**2 + temp2**2)
            ratio = actred / prered if prered != 0.0 else 0.0
            if ratio <= 0.25:
                temp = 0.5 if actred >= 0.0 else 0.5 * dirder / (dirder + 0.5 * actred)
                if 0.1 * fnorm1 >= fnorm or temp < 0.1 or not math.isfinite(temp):
                    temp = 0.1
                delta = temp * min(delta, pnorm / 0.1)
                par = par / temp
            elif par == 0.0 or ratio >= 0.75:
                delta = pnorm / 0.5
                par = 0.5 * par
            accepted = ratio >= 1e-4
            if accepted:
                x, h, g = trial, h1, g1
                xnorm = _norm(diag * x)
                fnorm = fnorm1
                first = False
            small = abs(actred) <= ftol and prered <= ftol and 0.5 * ratio <= 1.0
            if small:
                info = 1
            if delta <= xtol * xnorm:
                info = 3 if small else 2
            if info:
                break
            if nfev >= max_nfev:
                info = 5
            elif abs(actred) <= _EPS and prered <= _EPS and 0.5 * ratio <= 1.0:
                info = 6
            elif delta <= _EPS * xnorm:
                info = 7
            elif gnorm <= _EPS:
                info = 8
            if info or accepted:
                break
    return x, info != 5, _LM_MESSAGES[info]


_SCREEN_NFEV = 6
_ROUND_NFEV = 40  # evaluations per run before the convergence is looked at
_SUBSETS = 8  # random subsets whose data-driven guesses join the starts (robust fit)
_SCREENED = 4  # starts (ranked by median residual) that get the short screening run
_IRLS_ROUNDS = 4
_WEIGHT_TOL = 0.02  # reweighting stops when no weight moves more than this


def sample_residual_norms(
    model: ConstraintModel, batch: PoseBatch, alpha: FloatArray,
    velocity_weight_s: float = VELOCITY_WEIGHT_S, angle_weight_m: float = ANGLE_WEIGHT_M,
) -> FloatArray:
    """``(n,)`` per-sample residual norms ``|(Phi_i, tau dPhi_i)|`` (m) of the fit
    objective (angle rows times ``angle_weight_m``)."""
    pose, vel = sample_residual_parts(model, batch, alpha, velocity_weight_s, angle_weight_m)
    out: FloatArray = np.sqrt(pose * pose + vel * vel)
    return out


def sample_residual_parts(
    model: ConstraintModel, batch: PoseBatch, alpha: FloatArray,
    velocity_weight_s: float = VELOCITY_WEIGHT_S, angle_weight_m: float = ANGLE_WEIGHT_M,
    evaluation: Evaluation | None = None,
) -> tuple[FloatArray, FloatArray]:
    """``(n,)`` norms of each sample's pose rows ``|Phi_i|`` and velocity rows
    ``|tau dPhi_i|`` (m; angle rows times ``angle_weight_m``); ``evaluation``: the
    model's evaluation at ``alpha`` when there is one."""
    ev = (model.evaluate(batch, alpha, jacobians=False, basis=False) if evaluation is None
          else evaluation)
    return _row_norms(ev.rows * _stack_scale(model, velocity_weight_s, angle_weight_m))


def _row_norms(scaled: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The per-sample norms of the scaled pose rows and velocity rows ``(2, n, k)``."""
    sq = np.sqrt(np.einsum("snk,snk->sn", scaled, scaled))
    return sq[0], sq[1]


def robust_scale(rho: FloatArray) -> float:
    """Robust scale of residual norms: 1.4826 x their median (floored at 1e-12)."""
    return max(1.4826 * median(rho), 1e-12) if rho.size else 1e-12


def tukey_sqrt_weights(rho: FloatArray, scales: float = TUKEY_C) -> FloatArray:
    """Square roots of Tukey's biweights of residual norms ``rho``: ``1 - (rho / c)^2``,
    ``c`` = ``scales`` robust scales."""
    c = scales * robust_scale(rho)
    out: FloatArray = np.clip(1.0 - np.square(rho / c), 0.0, 1.0)
    return out


#: The velocity rows' robust scale comes from the lower quartile of their norms (times
#: 1 / 0.3186, the half-normal's 62.5 % point, so it is the s.d. for Gaussian rows): a
#: few per cent of pose outliers corrupt the differentiated velocities of most samples
#: (every outlier spoils a whole Savitzky-Golay window), beyond a median's breakdown.
_VELOCITY_QUANTILE = 0.25
_VELOCITY_QUANTILE_SCALE = 1.0 / 0.3186


def _robust_sqrt_weights(cache: _Cache, alpha: FloatArray) -> FloatArray:
    """``(n, 2)`` square-root weights of each sample's pose rows and velocity rows, each
    group with its own robust scale: a pose outlier corrupts the differentiated velocities
    of a whole window of neighbours, and one scale for both would let those inflate it."""
    pose, vel = cache.parts(alpha)
    q = quantile(vel, _VELOCITY_QUANTILE) if vel.size else 0.0
    c_vel = cache.tukey_c * max(_VELOCITY_QUANTILE_SCALE * q, 1e-12) if vel.size else 1.0
    w_vel = np.clip(1.0 - np.square(vel / c_vel), 0.0, 1.0)
    out: FloatArray = np.stack([tukey_sqrt_weights(pose, cache.tukey_c), w_vel], axis=1)
    return out


def _screen(
    cache: _Cache, model: ConstraintModel, batch: PoseBatch, alpha0: FloatArray,
    optimizer: str, robust: bool,
) -> tuple[FloatArray, float]:
    """A few iterations from ``alpha0``: the point reached and its score (the objective,
    or for a robust fit the median residual norm)."""
    if robust:
        cache.set_sample_weights(_robust_sqrt_weights(cache, alpha0))
    alpha, _, _ = _solve(cache, alpha0, optimizer, max_nfev=_SCREEN_NFEV)
    alpha = model.normalize(alpha, batch)
    if robust:
        cache.set_sample_weights(None)
        return alpha, median(cache.norms(alpha))
    return alpha, cache.objective(alpha)


def _converge(
    cache: _Cache, model: ConstraintModel, batch: PoseBatch, alpha0: FloatArray,
    optimizer: str, robust: bool, max_nfev: int,
) -> tuple[FloatArray, bool, str]:
    """Run from ``alpha0`` to convergence: LM in rounds of ``_ROUND_NFEV`` evaluations
    until it converges or ``max_nfev`` is spent; a robust fit reweights between rounds
    (until the weights settle) and converges once the weights and LM both have."""
    alpha = alpha0
    spent = 0
    ok, msg = False, "no iteration"
    weights = None
    rounds = 0
    while spent < max_nfev:
        if robust:
            new = _robust_sqrt_weights(cache, alpha)
            settled = weights is not None and float(np.max(np.abs(new - weights))) < _WEIGHT_TOL
            if settled and ok:
                break
            if rounds >= _IRLS_ROUNDS and ok:
                break  # weights still moving a little after the last round: accept
            weights = new
            cache.set_sample_weights(weights)
        before = cache.nfev
        alpha, ok, msg = _solve(cache, alpha, optimizer,
                                max_nfev=min(_ROUND_NFEV, max_nfev - spent))
        alpha = model.normalize(alpha, batch)
        spent += max(cache.nfev - before, 1)
        rounds += 1
        if not robust and ok:
            break
    cache.set_sample_weights(None)
    if not ok:
        msg = f"not converged in {spent} evaluations: {msg}"
    return alpha, ok, msg


def fit_model(
    model: ConstraintModel,
    batch: PoseBatch,
    *,
    restarts: int = 2,
    optimizer: str = "least_squares",
    rng: np.random.Generator | None = None,
    velocity_weight_s: float = VELOCITY_WEIGHT_S,
    loss: str = "tukey",
    max_nfev: int = MAX_NFEV,
    refit: bool = False,
    angle_weight_m: float = ANGLE_WEIGHT_M,
) -> FitResult:
    """Fit ``model`` to the poses and velocities of ``batch``.

    Every start — the model's data-driven initial guesses (for a robust ``loss`` also
    those of ``_SUBSETS`` small random subsets, the starts ranked by their median
    residual), then ``restarts`` random restarts around the best of them — gets a few
    iterations; the best start is then run to convergence within ``max_nfev`` (see the
    module docstring) and, with ``refit``, the next best start when it does not converge.
    A wrong model often crawls along a valley without converging: it is reported with
    ``success=False``; :func:`refine_fit` gives the fits that matter more budget.
    """
    if optimizer not in OPTIMIZERS:
        raise CoreError(f"unknown optimizer {optimizer!r}; choose one of {', '.join(OPTIMIZERS)}")
    if loss not in LOSSES:
        raise CoreError(f"unknown loss {loss!r}; choose one of {', '.join(LOSSES)}")
    if len(batch) < 2:
        raise CoreError(f"cannot fit {model.name} to {len(batch)} sample(s)")
    for name in ("r", "A", "v", "omega"):
        check_finite(name, getattr(batch, name))
    rng = np.random.default_rng(0) if rng is None else rng
    robust = loss == "tukey"
    cache = _Cache(model, batch, velocity_weight_s, angle_weight_m)
    n = len(batch)
    if model.closed_form:
        return _closed_form_fit(model, batch, cache, robust, TUKEY_C, loss)

    guesses = list(model.initial_guesses(batch))
    if robust:
        size = min(n, max(10, model.n_params + 2))
        if size < n:
            for _ in range(_SUBSETS):
                sub = batch.take(np.sort(rng.choice(n, size=size, replace=False)))
                guesses.append(model.initial_guess(sub))
        ranked = sorted(
            guesses,
            key=lambda g: median(cache.norms(g)),
        )
        guesses = ranked[:_SCREENED]
    starts = list(guesses)
    screened = [_screen(cache, model, batch, g, optimizer, robust) for g in guesses]
    best = min(screened, key=lambda item: item[1])
    starts += model.restart_guesses(batch, best[0], rng, restarts)
    screened += [_screen(cache, model, batch, g, optimizer, robust)
                 for g in starts[len(guesses):]]
    order = sorted(range(len(screened)), key=lambda i: screened[i][1])
    alpha, ok, msg = _converge(cache, model, batch, screened[order[0]][0], optimizer, robust,
                               max_nfev)
    if refit and not ok and len(order) > 1:  # refit from the next best start
        alpha2, ok2, msg2 = _converge(cache, model, batch, screened[order[1]][0], optimizer,
                                      robust, max_nfev)
        if ok2:
            alpha, ok, msg = alpha2, ok2, "refitted from the next best start: " + msg2
    cost = cache.objective(alpha)
    best_alpha, best_score = screened[order[0]]
    if not robust:
        if cost > best_score * (1.0 + 1e-9) + 1e-20:  # the final run never makes it worse
            alpha, cost, ok = best_alpha, best_score, False
            msg = "final run did not improve: " + msg
        elif cost > best_score:  # equal up to rounding: keep the screened point
            alpha, cost = best_alpha, best_score
    rho, _ = cache.parts(alpha)
    scale = robust_scale(rho)
    n_out = int(np.count_nonzero(rho > OUTLIER_SCALES * scale)) if robust else 0
    return FitResult(
        model=model.name,
        alpha=alpha,
        success=ok and bool(np.isfinite(cost)),
        message=msg,
        cost=cost,
        nfev=cache.nfev,
        n_fit_samples=n,
        starts=len(starts),
        scale=scale,
        n_outliers=n_out,
        loss=loss,
    )


def _closed_form_fit(model: ConstraintModel, batch: PoseBatch, cache: _Cache, robust: bool,
                     tukey_c: float, loss: str) -> FitResult:
    """The fit of a model with a closed-form geometry (``model.closed_form``: nothing to
    iterate; ``nfev`` 0, converged by construction)."""
    alpha = model.normalize(model.fit_closed_form(batch, tukey_c if robust else None), batch)
    cost = cache.objective(alpha)
    rho, _ = cache.parts(alpha)
    scale = robust_scale(rho) if model.n_rows else 0.0
    n_out = int(np.count_nonzero(rho > OUTLIER_SCALES * scale)) if robust and model.n_rows \
        else 0
    return FitResult(
        model=model.name, alpha=alpha, success=bool(np.isfinite(cost)),
        message=("nothing to fit (no parameters)" if model.n_params == 0
                 else "closed form (no iterations)"),
        cost=cost, nfev=0, n_fit_samples=len(batch), starts=1, scale=scale,
        n_outliers=n_out, loss=loss,
    )


def refine_fit(
    model: ConstraintModel,
    batch: PoseBatch,
    fit: FitResult,
    *,
    optimizer: str = "least_squares",
    rng: np.random.Generator | None = None,
    velocity_weight_s: float = VELOCITY_WEIGHT_S,
    max_nfev: int = REFINE_NFEV,
    angle_weight_m: float = ANGLE_WEIGHT_M,
) -> FitResult:
    """A fit that has not converged, continued: from where it stopped with ``max_nfev``
    more evaluations, then, if it still has not converged, afresh from every start with
    the next best start as fallback (:func:`fit_model` with ``refit``). The converged
    result with the lower objective is returned (the input when nothing converged, its
    message saying so)."""
    if fit.success:
        return fit
    robust = fit.loss == "tukey"
    cache = _Cache(model, batch, velocity_weight_s, angle_weight_m)
    alpha, ok, msg = _converge(cache, model, batch, fit.alpha, optimizer, robust, max_nfev)
    if not ok:
        again = fit_model(model, batch, restarts=2, optimizer=optimizer,
                          rng=np.random.default_rng(1) if rng is None else rng,
                          velocity_weight_s=velocity_weight_s, loss=fit.loss,
                          max_nfev=max_nfev, refit=True, angle_weight_m=angle_weight_m)
        if again.success:
            return replace(again, nfev=again.nfev + cache.nfev + fit.nfev,
                           message="refitted from other starts: " + again.message)
        return replace(fit, nfev=fit.nfev + cache.nfev + again.nfev,
                       message=f"not converged after {fit.nfev + cache.nfev + again.nfev} "
                       f"evaluations (continued, then refitted from other starts): {msg}")
    cost = cache.objective(alpha)  # objective() and sample_residual_parts(), kept
    rho, _ = cache.parts(alpha)
    scale = robust_scale(rho)
    return replace(
        fit, alpha=alpha, success=bool(np.isfinite(cost)), cost=cost,
        message="continued: " + msg, nfev=fit.nfev + cache.nfev, scale=scale,
        n_outliers=int(np.count_nonzero(rho > OUTLIER_SCALES * scale)) if robust else 0,
    )


def tighten_fit(
    model: ConstraintModel,
    batch: PoseBatch,
    fit: FitResult,
    *,
    optimizer: str = "least_squares",
    velocity_weight_s: float = VELOCITY_WEIGHT_S,
    angle_weight_m: float = ANGLE_WEIGHT_M,
    tukey_c: float = GEOMETRY_TUKEY_C,
    max_nfev: int = REFINE_NFEV,
) -> FitResult:
    """A converged robust fit continued with Tukey's constant ``tukey_c`` (the chosen
    model's geometry, see :data:`GEOMETRY_TUKEY_C`) on ``batch`` (the inference passes
    every sample of the segment and ``velocity_weight_s=0``: the pose equations alone), its
    ``cost`` and ``n_fit_samples`` those of that refit. A fit that is not robust or has not
    converged is returned unchanged, as is one whose continuation does not converge.
    ``n_outliers`` keeps counting samples beyond ``OUTLIER_SCALES`` (gross outliers)."""
    if fit.loss != "tukey" or not fit.success:
        return fit
    cache = _Cache(model, batch, velocity_weight_s, angle_weight_m, tukey_c=tukey_c)
    if model.closed_form:
        if model.n_params == 0:
            return fit
        again = _closed_form_fit(model, batch, cache, True, tukey_c, fit.loss)
        return replace(again, message=f"{fit.message}; geometry refitted at Tukey {tukey_c:g}")
    alpha, ok, msg = _converge(cache, model, batch, fit.alpha, optimizer, True, max_nfev)
    cost = cache.objective(alpha)  # objective() and sample_residual_parts(), kept
    if not ok or not np.isfinite(cost):
        return replace(fit, nfev=fit.nfev + cache.nfev)
    rho, _ = cache.parts(alpha)
    scale = robust_scale(rho)
    return replace(
        fit, alpha=alpha, cost=cost, nfev=fit.nfev + cache.nfev, scale=scale,
        n_fit_samples=len(batch),
        message=f"{fit.message}; geometry refitted at Tukey {tukey_c:g}: {msg}",
        n_outliers=int(np.count_nonzero(rho > OUTLIER_SCALES * scale)),
    )


_POLISH_NFEV = 30  # evaluations of the (finite-difference) polish


def polish_on_criterion(
    model: ConstraintModel, batch: PoseBatch, fit: FitResult, length: float
) -> FitResult:
    """``fit`` refined on the model's own criterion rows (``model.criterion_residuals``),
    for the models whose criterion is not their pose equations (the hinge: the body
    origin's circle and the tilts, which do not carry orientation noise times a lever
    arm as ``r + A s_bar`` does). A small problem (a few parameters, 4 rows a sample):
    trust-region least squares with a finite-difference Jacobian, for a robust fit a
    Cauchy loss at 10 times the rows' own robust scale, the parameter equations as rows.
    Returns ``fit`` unchanged when the model has no such rows or the polish does not
    lower the criterion."""
    first = model.criterion_residuals(batch, fit.alpha, length)
    if first is None:
        return fit
    root_n = np.sqrt(len(batch))

    def rows(alpha: FloatArray) -> FloatArray:
        crit = model.criterion_residuals(batch, alpha, length)
        assert crit is not None
        pres, _ = model.parameter_equations(alpha)
        return np.concatenate([crit.ravel(), root_n * pres])

    norms = np.linalg.norm(first, axis=1)
    scale = max(1.4826 * float(np.median(norms)), 1e-9)
    robust = fit.loss == "tukey"
    sol = least_squares(rows, fit.alpha, method="trf", jac="2-point",
                        loss="cauchy" if robust else "linear", f_scale=TUKEY_C * scale,
                        max_nfev=_POLISH_NFEV, xtol=1e-10, ftol=1e-10, gtol=1e-10)
    alpha = model.normalize(np.asarray(sol.x, dtype=np.float64), batch)
    after = model.criterion_residuals(batch, alpha, length)
    assert after is not None
    new_norms = np.linalg.norm(after, axis=1)
    if float(np.median(new_norms)) >= float(np.median(norms)):
        return fit
    cost = objective(model, batch, alpha)
    return replace(fit, alpha=alpha, cost=cost, nfev=fit.nfev + int(sol.nfev),
                   message=fit.message + "; polished on its criterion")
