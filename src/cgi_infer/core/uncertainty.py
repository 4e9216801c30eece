"""Standard errors of a fitted model's report parameters, and which of them the data does
not determine (issue 10: geometry that says when it is not observable).

The covariance of the fit parameters alpha is the Gauss-Newton one of the pose equations,
``s^2 (J^T W J)^-1``: J the Jacobian of the constraint equations Phi (angle rows times
the fit's angle weight), W Tukey's biweights at the efficient constant (gross outliers
carry no information), s^2 their weighted residual variance per row, the parameter
equations (unit vectors, perpendicularity) imposed as hard constraints (the covariance
lives in the null space of their Jacobian). The velocity
equations are left out (their noise is another quantity; leaving them out can only make
the errors larger). The report parameters' covariance follows by the delta method
(central differences of ``report_parameters``).

Per report parameter: a direction (a key naming an ``axis_direction`` or a
``normal``) gets its angular standard error in degrees (RMS over the two directions
perpendicular to it), a point its RMS standard error in metres, a scalar its standard
error in its own unit (all are lengths); an axis point's error is taken across the axis
(along it the point is a convention). A direction beyond :data:`MAX_DIRECTION_SE_DEG` (the
data do not determine it to 2 degrees with 95 % probability) is flagged not observable
(the value stays in the report, whose fields outside tools parse, with the flag beside
it).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.fit import GEOMETRY_TUKEY_C, _row_scale, tukey_sqrt_weights
from cgi_infer.core.models import ConstraintModel, PoseBatch

#: A direction of alpha whose information is below this fraction of the largest is free.
_FREE_RCOND = 1e-10
#: A report value that moves more than this per unit step along a free direction of
#: alpha is not determined.
_FREE_MOVE = 1e-6

#: A direction is observable when the data determine it to within this angle (degrees)
#: with :data:`DIRECTION_CONFIDENCE` ...
DIRECTION_TOLERANCE_DEG = 2.0
#: ... probability (a direction's angular error has two Gaussian components, so it
#: exceeds ``t`` with probability ``exp(-t^2 / se^2)`` for an RMS (standard) error ``se``).
DIRECTION_CONFIDENCE = 0.95
#: The largest angular standard error (degrees) of an observable direction:
#: ``DIRECTION_TOLERANCE_DEG / sqrt(-ln(1 - DIRECTION_CONFIDENCE))`` = 1.16 degrees; a
#: direction beyond it is flagged not observable.
MAX_DIRECTION_SE_DEG = DIRECTION_TOLERANCE_DEG / math.sqrt(-math.log(1.0 - DIRECTION_CONFIDENCE))


def is_direction(key: str) -> bool:
    return "direction" in key or "normal" in key


def alpha_covariance(
    model: ConstraintModel, batch: PoseBatch, alpha: FloatArray, angle_weight_m: float,
    tukey_c: float = GEOMETRY_TUKEY_C,
) -> tuple[FloatArray, FloatArray]:
    """``(p, p)`` covariance of ``alpha`` over the directions the data determines (see
    the module docstring), and ``(p, f)`` the directions it leaves free (no information:
    infinite variance; usually none)."""
    ev = model.evaluate(batch, alpha)
    w = _row_scale(model, angle_weight_m)
    phi = ev.phi * w  # (n, k)
    jac = ev.jac_phi * w[None, :, None]  # (n, k, p)
    sw = tukey_sqrt_weights(np.sqrt(np.einsum("nk,nk->n", phi, phi)), tukey_c)
    r = (phi * sw[:, None]).ravel()
    jw = (jac * sw[:, None, None]).reshape(-1, model.n_params)
    _, pjac = model.parameter_equations(alpha)
    n_rows = int(np.count_nonzero(sw > 0.0)) * phi.shape[1]
    dof = max(n_rows - (model.n_params - pjac.shape[0]), 1)
    s2 = float(r @ r) / dof
    info = jw.T @ jw
    # Constrained Gauss-Newton: only the directions the parameter equations leave free
    # (null space Z of their Jacobian) are estimated: cov = s^2 Z (Z^T J^T W J Z)^-1 Z^T.
    if pjac.shape[0]:
        _, sv, vt = np.linalg.svd(pjac)
        rank = int(np.count_nonzero(sv > 1e-10 * max(float(sv[0]), 1e-300)))
        z = vt[rank:].T
    else:
        z = np.eye(model.n_params)
    eig, vec = np.linalg.eigh(z.T @ info @ z)
    basis = z @ vec
    known = eig > _FREE_RCOND * max(float(eig[-1]), 1e-300)
    cov: FloatArray = s2 * (basis[:, known] / eig[known]) @ basis[:, known].T
    free: FloatArray = basis[:, ~known]
    return cov, free


def _flat(params: dict[str, Any]) -> tuple[FloatArray, list[tuple[str, slice]]]:
    values, slices, i = [], [], 0
    for key, value in params.items():
        arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
        values.append(arr)
        slices.append((key, slice(i, i + arr.size)))
        i += arr.size
    return np.concatenate(values) if values else np.zeros(0), slices


def parameter_errors(
    model: ConstraintModel, batch: PoseBatch, alpha: FloatArray, angle_weight_m: float,
) -> tuple[dict[str, float | None], dict[str, str]]:
    """The standard error of each report parameter (``<key>_deg`` for directions,
    ``<key>_m`` for points and lengths; None where the data leaves it free) and the
    parameters the data does not determine, with the reason. A rotation vector
    (``rotation_vector_*``) gets ``<key>_deg``, the root sum of its components' variances in
    degrees. A model without parameters (the free model) has none."""
    if model.n_params == 0:
        return {}, {}
    cov, free = alpha_covariance(model, batch, alpha, angle_weight_m)
    base, slices = _flat(model.report_parameters(alpha, batch))
    p = model.n_params
    grad = np.zeros((base.size, p))
    for j in range(p):
        h = 1e-6 * max(1.0, abs(float(alpha[j])))
        up, down = alpha.copy(), alpha.copy()
        up[j] += h
        down[j] -= h
        grad[:, j] = (_flat(model.report_parameters(up, batch))[0]
                      - _flat(model.report_parameters(down, batch))[0]) / (2.0 * h)
    rep = grad @ cov @ grad.T
    moves = grad @ free  # how each report value moves along the free directions
    errors: dict[str, float | None] = {}
    unobservable: dict[str, str] = {}
    axis = None
    for key, sl in slices:
        if key == "axis_direction_world":
            axis = base[sl] / max(float(np.linalg.norm(base[sl])), 1e-300)
    for key, sl in slices:
        c, move, value = rep[sl, sl], moves[sl], base[sl]
        if value.size == 3 and is_direction(key):
            norm = max(float(np.linalg.norm(value)), 1e-300)
            perp = np.eye(3) - np.outer(value, value) / norm**2
            c, move = perp @ c @ perp, perp @ move
            name, scale = f"{key}_deg", float(np.degrees(1.0 / norm))
        elif key.startswith("rotation_vector"):
            name, scale = f"{key}_deg", float(np.degrees(1.0))
        else:
            if value.size == 3 and key == "axis_point_world" and axis is not None:
                across = np.eye(3) - np.outer(axis, axis)
                c, move = across @ c @ across, across @ move
            name, scale = f"{key}_m", 1.0
        if move.size and float(np.max(np.abs(move))) > _FREE_MOVE:
            errors[name] = None
            unobservable[key] = "the motion leaves it free (no information)"
            continue
        se = scale * float(np.sqrt(max(float(np.trace(c)), 0.0)))
        errors[name] = se
        if name.endswith("_deg") and se > MAX_DIRECTION_SE_DEG:
            unobservable[key] = (
                f"standard error {se:.3g} deg > {MAX_DIRECTION_SE_DEG:.3g} deg: the motion "
                f"does not determine it to {DIRECTION_TOLERANCE_DEG:g} deg "
                f"({100 * DIRECTION_CONFIDENCE:g} %)")
    return errors, unobservable
