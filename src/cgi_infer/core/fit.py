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
(``scipy.optimize.least_squares(method="lm")``) with the analytic Jacobian, from
data-driven initial guesses plus random restarts. ``optimizer="bfgs"`` minimises the
scalar objective with BFGS as the paper did, with its exact gradient ``2 J^T res``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares, minimize

from cgi_infer.core.errors import CoreError
from cgi_infer.core.models import ConstraintModel, PoseBatch
from cgi_infer.core.rotations import check_finite
from cgi_infer.core.samples import Samples

FloatArray = NDArray[np.float64]

OPTIMIZERS = ("least_squares", "bfgs")


@dataclass(frozen=True)
class FitResult:
    """Outcome of fitting one model (scipy.optimize-style record).

    ``cost`` is the paper's objective at ``alpha`` on the fit samples (sum of squares,
    parameter equations weighted by n); ``nfev`` counts residual evaluations over all
    starts; ``starts`` is the number of starting points tried.
    """

    model: str
    alpha: FloatArray
    success: bool
    message: str
    cost: float
    nfev: int
    n_fit_samples: int
    starts: int


def batch_from_samples(samples: Samples) -> PoseBatch:
    """The pose batch (r, A, v, omega) of ``samples``."""
    return PoseBatch(
        r=samples.position,
        A=samples.rotation,
        v=samples.velocity,
        omega=samples.angular_velocity,
    )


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


def _residuals(
    model: ConstraintModel, batch: PoseBatch, alpha: FloatArray, velocity_weight_s: float
) -> FloatArray:
    ev = model.evaluate(batch, alpha)
    pres, _ = model.parameter_equations(alpha)
    return np.concatenate(
        [ev.phi.ravel(), velocity_weight_s * ev.delta_phi.ravel(), np.sqrt(len(batch)) * pres]
    )


def _residuals_and_jacobian(
    model: ConstraintModel, batch: PoseBatch, alpha: FloatArray, velocity_weight_s: float
) -> tuple[FloatArray, FloatArray]:
    ev = model.evaluate(batch, alpha)
    pres, pjac = model.parameter_equations(alpha)
    root_n = np.sqrt(len(batch))
    tau = velocity_weight_s
    res = np.concatenate([ev.phi.ravel(), tau * ev.delta_phi.ravel(), root_n * pres])
    p = model.n_params
    jac = np.concatenate(
        [ev.jac_phi.reshape(-1, p), tau * ev.jac_delta_phi.reshape(-1, p), root_n * pjac]
    )
    return res, jac


def objective(
    model: ConstraintModel,
    batch: PoseBatch,
    alpha: FloatArray,
    velocity_weight_s: float = VELOCITY_WEIGHT_S,
) -> float:
    """The fit objective at ``alpha`` (see module docstring); ``velocity_weight_s=1``
    is the paper's."""
    res = _residuals(model, batch, alpha, velocity_weight_s)
    return float(res @ res)


class _Cache:
    """Residuals and Jacobian evaluated once per alpha (LM asks for both separately)."""

    def __init__(self, model: ConstraintModel, batch: PoseBatch, velocity_weight_s: float) -> None:
        self.model = model
        self.batch = batch
        self.tau = velocity_weight_s
        self.key: bytes | None = None
        self.res = np.zeros(0)
        self.jac = np.zeros((0, 0))
        self.nfev = 0

    def _update(self, alpha: FloatArray) -> None:
        key = alpha.tobytes()
        if key != self.key:
            self.res, self.jac = _residuals_and_jacobian(self.model, self.batch, alpha, self.tau)
            self.key = key
            self.nfev += 1

    def residuals(self, alpha: FloatArray) -> FloatArray:
        self._update(alpha)
        return self.res

    def jacobian(self, alpha: FloatArray) -> FloatArray:
        self._update(alpha)
        return self.jac

    def value_and_gradient(self, alpha: FloatArray) -> tuple[float, FloatArray]:
        self._update(alpha)
        return float(self.res @ self.res), 2.0 * (self.jac.T @ self.res)


def _solve(
    cache: _Cache, alpha0: FloatArray, optimizer: str, max_nfev: int = 40
) -> tuple[FloatArray, bool, str]:
    if optimizer == "least_squares":
        sol = least_squares(
            cache.residuals,
            alpha0,
            jac=cache.jacobian,
            method="lm",
            xtol=1e-10,
            ftol=1e-10,
            gtol=1e-10,
            max_nfev=max_nfev,
        )
        return np.asarray(sol.x, dtype=np.float64), bool(sol.success), str(sol.message)
    out = minimize(
        cache.value_and_gradient,
        alpha0,
        jac=True,
        method="BFGS",
        options={"gtol": 1e-10, "maxiter": 10 * max_nfev},
    )
    return np.asarray(out.x, dtype=np.float64), bool(out.success), str(out.message)


_SCREEN_NFEV = 6
_FINAL_NFEV = 40


def _screen(
    cache: _Cache, model: ConstraintModel, batch: PoseBatch, alpha0: FloatArray, optimizer: str
) -> tuple[FloatArray, float]:
    """A few iterations from ``alpha0``: the point reached and its objective."""
    alpha, _, _ = _solve(cache, alpha0, optimizer, max_nfev=_SCREEN_NFEV)
    alpha = model.normalize(alpha, batch)
    return alpha, objective(model, batch, alpha, cache.tau)


def fit_model(
    model: ConstraintModel,
    batch: PoseBatch,
    *,
    restarts: int = 2,
    optimizer: str = "least_squares",
    rng: np.random.Generator | None = None,
    velocity_weight_s: float = VELOCITY_WEIGHT_S,
) -> FitResult:
    """Fit ``model`` to the poses and velocities of ``batch``.

    Every start — the model's data-driven initial guesses, then ``restarts`` random
    restarts around the best of them — gets a few iterations; the start with the
    lowest objective is then iterated to convergence.
    """
    if optimizer not in OPTIMIZERS:
        raise CoreError(f"unknown optimizer {optimizer!r}; choose one of {', '.join(OPTIMIZERS)}")
    if len(batch) < 2:
        raise CoreError(f"cannot fit {model.name} to {len(batch)} sample(s)")
    for name in ("r", "A", "v", "omega"):
        check_finite(name, getattr(batch, name))
    rng = np.random.default_rng(0) if rng is None else rng
    cache = _Cache(model, batch, velocity_weight_s)

    # Every start gets a short run; the best is then run to convergence.
    guesses = model.initial_guesses(batch)
    starts = list(guesses)
    screened = [_screen(cache, model, batch, g, optimizer) for g in guesses]
    best = min(screened, key=lambda item: item[1])
    starts += model.restart_guesses(batch, best[0], rng, restarts)
    screened += [_screen(cache, model, batch, g, optimizer) for g in starts[len(guesses) :]]
    best = min(screened, key=lambda item: item[1])
    alpha, ok, msg = _solve(cache, best[0], optimizer, max_nfev=_FINAL_NFEV)
    alpha = model.normalize(alpha, batch)
    cost = objective(model, batch, alpha, velocity_weight_s)
    if cost > best[1] * (1.0 + 1e-9) + 1e-20:  # the final run never makes things worse
        alpha, cost, ok, msg = best[0], best[1], False, "final run did not improve: " + msg
    elif cost > best[1]:  # equal up to rounding: keep the screened point, and its verdict
        alpha, cost = best[0], best[1]
    return FitResult(
        model=model.name,
        alpha=alpha,
        success=ok and bool(np.isfinite(cost)),
        message=msg,
        cost=cost,
        nfev=cache.nfev,
        n_fit_samples=len(batch),
        starts=len(starts),
    )
