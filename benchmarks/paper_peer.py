"""The authors' computation as a peer: cgi's inference against a per-sample BFGS
reimplementation of the paper's method, on the same simulated segments (issue 12,
target 6).

The peer is written here from the paper (CoRL 2018, "Inference Approach"), not from the
authors' code, and uses cgi's own constraint models (``cgi_infer.core.models``: the
equations Phi and their Jacobians Phi_r, Phi_pi), so the physics is identical and only
the computation pattern differs:

* kinematic fit, per model: ``scipy.optimize.minimize(method="BFGS")`` with scipy's
  finite-difference gradient on the paper's objective ``sum Phi^T Phi + dPhi^T dPhi``
  (cgi's :func:`~cgi_infer.core.fit.objective` at velocity and angle weight 1, the
  parameter equations included), from each of the model's data-driven initial guesses
  (the best kept), on the paper's random fit samples (the same 200 as cgi's);
* force and moment criteria, per model and PER SAMPLE: the multipliers
  ``lambda_i = argmin |J_i lambda - w_i|^2`` (``J_i = [Phi_r^T; Phi_pi^T]``, ``w_i``
  the measured force and moment) by a BFGS minimisation of its own for every sample (the
  paper: "the Lagrange multipliers are solved at every sample using least squares
  optimization"), then the reaction, the residual, friction removed along the unit
  velocity and angular velocity, and the errors, sample by sample; cgi instead solves
  all samples at once with one batched pseudo-inverse;
* kinematic criterion (paper Table 2, cgi's ``paper_kinematic_error``), Table 3
  thresholds, the vote and the fewest-DOF tie-break.

Not reproduced (the issue lists them as bugs of the authors' code): the force residual
is the unexplained force ``f - f_react`` (not the constraint-carried one); the BFGS
gradient of the multiplier solve is the exact gradient of its objective
``2 J^T (J lambda - w)`` (``--fd-multipliers``: scipy's finite differences instead, which
also match it); a sample at rest has no direction of motion and no friction is removed
there (no division by zero). The peer has no weight model, no moment weighting and plain
least squares: it is the paper's method, to be compared with ``InferenceOptions.paper()``
(same criteria) and with cgi's defaults.

The agreement check: on the first segment, for every model at the peer's fitted
parameters, the peer's per-sample multipliers, force and moment errors are compared with
cgi's batched ``wrench_criteria`` (paper settings), at the timed BFGS tolerance (scipy's
default: multipliers within 1e-2, errors within 1e-3 of scale) and converged (gtol 1e-9:
both within 1e-6), and the votes at Table 3's thresholds must be identical.

The per-sample solve is slow: ``--peer-samples M`` times it on M evenly spread samples
of each segment and extrapolates it to the segment's length (said so in the output);
by default it runs on every sample.

    python benchmarks/paper_peer.py [--samples 2000] [--types planar,prismatic]
        [--peer-samples 0] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np
from scipy.optimize import minimize

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.constraint_types import PAPER_CONSTRAINT_TYPES
from cgi_infer.core.fit import batch_from_samples, fit_sample_indices, objective
from cgi_infer.core.forces import constraint_wrench_basis, unit_or_zero, wrench_criteria
from cgi_infer.core.infer import infer_segment
from cgi_infer.core.models import MODELS, ConstraintModel, PoseBatch
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.samples import Samples
from cgi_infer.core.sim import CONSTRAINT_TYPES, SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import PAPER_THRESHOLDS

#: The paper's six models: the peer is the paper's computation.
PAPER_MODELS = {name: MODELS[name] for name in PAPER_CONSTRAINT_TYPES}

RATE_HZ = 120.0
NS = 1_000_000_000
REST_SPEED = 1e-3  # as InferenceOptions.rest_speed
#: Gradient tolerance of the per-sample BFGS: scipy's default, as the authors' pattern
#: would run it (the faster peer; ``--gtol`` changes it).
GTOL = 1e-5
#: The tolerance of a converged per-sample solve, for the agreement check.
TIGHT_GTOL = 1e-9
#: Agreement of the peer's per-sample solve with cgi's batched one: multipliers within
#: LAMBDA_TOL of the model's largest multiplier on the segment, force and moment errors
#: within ERROR_TOL of the largest measured force (N) or moment (N m). At scipy's default
#: tolerance an ill-conditioned J (the collar's) leaves its multipliers about 1e-3 off,
#: its errors 1e-4 to 1e-3; converged (TIGHT_GTOL) both agree to about 1e-7.
LAMBDA_TOL = 1e-2
ERROR_TOL = 1e-3
TIGHT_TOL = 1e-6


@dataclass(frozen=True)
class PeerCriteria:
    """The peer's per-sample results for one model: multipliers (n, k), force and moment
    errors (n,)."""

    multipliers: FloatArray
    f_error: FloatArray
    n_error: FloatArray


def peer_fit(model: ConstraintModel, batch: PoseBatch) -> tuple[FloatArray, int]:
    """Parameters minimising the paper's objective by BFGS with finite-difference
    gradients from each data-driven initial guess; the best, and the evaluations used."""
    def fun(alpha: FloatArray) -> float:
        return objective(model, batch, alpha, 1.0, 1.0)

    best: tuple[float, FloatArray] | None = None
    nfev = 0
    for guess in model.initial_guesses(batch):
        sol = minimize(fun, guess, method="BFGS")
        nfev += int(sol.nfev)
        if best is None or float(sol.fun) < best[0]:
            best = (float(sol.fun), np.asarray(sol.x, dtype=np.float64))
    assert best is not None
    return model.normalize(best[1], batch), nfev


def peer_criteria(model: ConstraintModel, batch: PoseBatch, alpha: FloatArray,
                  force: FloatArray, moment: FloatArray, *, fd: bool = False,
                  index: np.ndarray | None = None, gtol: float = GTOL) -> PeerCriteria:
    """Per-sample multipliers (a BFGS solve each), reaction, friction removal and errors,
    at the samples ``index`` (default all)."""
    basis = constraint_wrench_basis(model.evaluate(batch, alpha))  # (n, 6, k)
    wrench = np.concatenate([force, moment], axis=1)
    v_hat = unit_or_zero(batch.v, REST_SPEED)
    w_hat = unit_or_zero(batch.omega, REST_SPEED)
    rows = np.arange(len(batch)) if index is None else index
    k = basis.shape[2]
    lam = np.zeros((len(rows), k))
    f_err = np.zeros(len(rows))
    n_err = np.zeros(len(rows))
    for out, i in enumerate(rows):
        jac_i, w_i = basis[i], wrench[i]

        def fun(x: FloatArray, jac_i: FloatArray = jac_i, w_i: FloatArray = w_i) -> float:
            r = jac_i @ x - w_i
            return float(r @ r)

        grad: Callable[[FloatArray], FloatArray] | None = None
        if not fd:
            def grad(x: FloatArray, jac_i: FloatArray = jac_i,
                     w_i: FloatArray = w_i) -> FloatArray:
                out_g: FloatArray = 2.0 * (jac_i.T @ (jac_i @ x - w_i))
                return out_g

        sol = minimize(fun, np.zeros(k), jac=grad, method="BFGS", options={"gtol": gtol})
        lam[out] = sol.x
        react = jac_i @ sol.x  # the part of the applied wrench the constraint carries
        f_res, n_res = w_i[:3] - react[:3], w_i[3:] - react[3:]
        f_mu = (f_res @ v_hat[i]) * v_hat[i]  # zero at rest: no direction of motion
        n_mu = (n_res @ w_hat[i]) * w_hat[i]
        f_err[out] = np.linalg.norm(f_res - f_mu)
        n_err[out] = np.linalg.norm(n_res - n_mu)
    return PeerCriteria(lam, f_err, n_err)


@dataclass(frozen=True)
class PeerResult:
    constraint: str
    votes: dict[str, int]
    fit_ns: int
    criteria_ns: int  # the per-sample part, extrapolated when run on a subset
    criteria_samples: int
    rest_ns: int
    alphas: dict[str, FloatArray]


def peer_infer(samples: Samples, *, peer_samples: int = 0, fd: bool = False,
               gtol: float = GTOL, seed: int = 0, fit_samples: int = 200) -> PeerResult:
    """The paper's method on one segment, the per-sample way (see the module docstring)."""
    assert samples.force is not None and samples.moment is not None
    n = len(samples)
    rng = np.random.default_rng(seed)
    fit_batch = batch_from_samples(samples.select(fit_sample_indices(n, fit_samples, rng)))
    whole = batch_from_samples(samples)
    index = None if peer_samples <= 0 or peer_samples >= n else np.unique(
        np.linspace(0, n - 1, peer_samples).round().astype(np.intp))
    m = n if index is None else len(index)
    fit_ns = crit_ns = rest_ns = 0
    votes: dict[str, int] = {}
    alphas: dict[str, FloatArray] = {}
    for name, model in PAPER_MODELS.items():
        t0 = time.perf_counter_ns()
        alpha, _ = peer_fit(model, fit_batch)
        t1 = time.perf_counter_ns()
        crit = peer_criteria(model, whole, alpha, samples.force, samples.moment, fd=fd,
                             index=index, gtol=gtol)
        t2 = time.perf_counter_ns()
        th = PAPER_THRESHOLDS[name]
        kin = model.paper_kinematic_error(whole, alpha)
        kin = kin if index is None else kin[index]
        ok = (kin <= th.position) & (crit.f_error <= th.force) & (crit.n_error <= th.moment)
        votes[name] = round(int(np.count_nonzero(ok)) * n / m)
        t3 = time.perf_counter_ns()
        fit_ns += t1 - t0
        crit_ns += round((t2 - t1) * n / m)
        rest_ns += t3 - t2
        alphas[name] = alpha
    winner = min(PAPER_MODELS, key=lambda c: (-votes[c], PAPER_MODELS[c].dof))
    return PeerResult(winner, votes, fit_ns, crit_ns, m, rest_ns, alphas)


def agreement(samples: Samples, alphas: dict[str, FloatArray], *, fd: bool = False,
              gtol: float = GTOL, max_samples: int = 0
              ) -> list[tuple[str, float, float, float, bool]]:
    """Per model: the peer's per-sample multipliers and errors against cgi's batched
    ``wrench_criteria`` at the same parameters (paper settings): the largest multiplier
    difference relative to the largest multiplier, the largest force and moment error
    differences relative to the largest measured force and moment, and whether the votes
    at Table 3's thresholds are identical."""
    assert samples.force is not None and samples.moment is not None
    batch = batch_from_samples(samples)
    n = len(samples)
    index = None if max_samples <= 0 or max_samples >= n else np.unique(
        np.linspace(0, n - 1, max_samples).round().astype(np.intp))
    rows = np.arange(n) if index is None else index
    f_scale = max(float(np.abs(samples.force).max()), 1e-12)
    n_scale = max(float(np.abs(samples.moment).max()), 1e-12)
    out = []
    for name, model in PAPER_MODELS.items():
        alpha = alphas[name]
        peer = peer_criteria(model, batch, alpha, samples.force, samples.moment, fd=fd,
                             index=index, gtol=gtol)
        ours = wrench_criteria(model, batch, alpha, samples.force, samples.moment,
                               gravity=False, moment_length=None, rest_speed=REST_SPEED,
                               friction="sequential")
        lam = ours.multipliers[rows]
        d_lam = float(np.abs(peer.multipliers - lam).max() / max(np.abs(lam).max(), 1e-12))
        d_f = float(np.abs(peer.f_error - ours.f_error[rows]).max() / f_scale)
        d_n = float(np.abs(peer.n_error - ours.n_error[rows]).max() / n_scale)
        th = PAPER_THRESHOLDS[name]
        same = bool(np.array_equal(peer.f_error <= th.force, ours.f_error[rows] <= th.force)
                    and np.array_equal(peer.n_error <= th.moment,
                                       ours.n_error[rows] <= th.moment))
        out.append((name, d_lam, d_f, d_n, same))
    return out


def cgi_answer(samples: Samples, options: InferenceOptions) -> str:
    """cgi's inference of one segment: the constraint it selects."""
    return infer_segment(samples, PAPER_THRESHOLDS, options).constraint


def best_of(repeat: int, fn: Callable[[], str]) -> tuple[int, str]:
    best: int | None = None
    answer = ""
    for _ in range(repeat):
        t0 = time.perf_counter_ns()
        answer = fn()
        wall = time.perf_counter_ns() - t0
        best = wall if best is None else min(best, wall)
    assert best is not None
    return best, answer


def ms(ns: int) -> str:
    return f"{ns / 1e6:9.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000, help="samples per segment")
    parser.add_argument("--types", default="all",
                        help="comma-separated simulated constraint types, or 'all'")
    parser.add_argument("--peer-samples", type=int, default=0,
                        help="run the peer's per-sample solve on this many evenly spread "
                             "samples and extrapolate it (0: every sample)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of cgi's inference (best)")
    parser.add_argument("--fd-multipliers", action="store_true",
                        help="finite-difference gradients in the per-sample BFGS too")
    parser.add_argument("--gtol", type=float, default=GTOL,
                        help="gradient tolerance of the per-sample BFGS (default: scipy's)")
    parser.add_argument("--seed", type=int, default=11)
    args = parser.parse_args()
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)  # one core each, as in cgi's worker processes
    types = list(CONSTRAINT_TYPES) if args.types == "all" else args.types.split(",")
    sim_options = SimulationOptions(rate_hz=RATE_HZ, duration_s=args.samples / RATE_HZ)
    extrapolated = 0 < args.peer_samples < args.samples
    print(f"{args.samples} samples per segment at {RATE_HZ:.0f} Hz, one core, "
          f"{os.cpu_count()} cores on the machine (load average {os.getloadavg()[0]:.1f}); "
          f"cgi best of {args.repeat}, the peer once; the peer's per-sample solve "
          + (f"timed on {args.peer_samples} samples and extrapolated to {args.samples}"
             if extrapolated else "on every sample")
          + f" (BFGS gtol {args.gtol:g}"
          + (", finite-difference gradients)" if args.fd_multipliers else ")"))
    print(f"\n{'segment':20s} {'cgi ms':>9s} {'paper ms':>9s} {'peer ms':>10s} "
          f"{'fit':>9s} {'per-sample':>10s} {'ratio':>7s} {'ratio':>7s}   answers "
          "(cgi / paper options / peer)")
    print(f"{'':20s} {'default':>9s} {'options':>9s} {'total':>10s} {'':>9s} "
          f"{'lambda':>10s} {'/default':>7s} {'/paper':>7s}")
    rows = []
    checked = False
    for ctype in types:
        sim = simulate_segment(ctype, np.random.default_rng(args.seed), sim_options)
        samples = sim.samples
        ours_ns, ours = best_of(args.repeat, partial(cgi_answer, samples, InferenceOptions()))
        paper_ns, paper = best_of(args.repeat, partial(cgi_answer, samples,
                                                       InferenceOptions.paper()))
        peer = peer_infer(samples, peer_samples=args.peer_samples, fd=args.fd_multipliers,
                          gtol=args.gtol)
        peer_ns = peer.fit_ns + peer.criteria_ns + peer.rest_ns
        rows.append((ours_ns, paper_ns, peer_ns))
        print(f"{ctype:20s} {ms(ours_ns)} {ms(paper_ns)} {ms(peer_ns):>10s} {ms(peer.fit_ns)} "
              f"{ms(peer.criteria_ns):>10s} {peer_ns / ours_ns:7.0f} {peer_ns / paper_ns:7.0f}"
              f"   {ours} / {paper} / {peer.constraint}")
        if not checked:
            checked = True
            where = "all" if not extrapolated else str(args.peer_samples)
            print(f"  agreement on {ctype} ({where} samples, 6 models at the peer's "
                  "parameters), per-sample BFGS against cgi's batched solve (largest "
                  "difference, of the largest multiplier / force / moment):")
            for gtol, tols in ((args.gtol, (LAMBDA_TOL, ERROR_TOL)),
                               (TIGHT_GTOL, (TIGHT_TOL, TIGHT_TOL))):
                check = agreement(samples, peer.alphas, fd=args.fd_multipliers, gtol=gtol,
                                  max_samples=args.peer_samples)
                lam_w = max(c[1] for c in check)
                err_w = max(max(c[2], c[3]) for c in check)
                same = all(c[4] for c in check)
                ok = lam_w <= tols[0] and err_w <= tols[1]
                print(f"    gtol {gtol:g}{' (timed)' if gtol == args.gtol else ''}: multipliers "
                      f"{lam_w:.1e} (tolerance {tols[0]:g}), errors {err_w:.1e} (tolerance "
                      f"{tols[1]:g}): {'agree' if ok else 'DO NOT AGREE'}; votes at Table 3 "
                      f"{'identical' if same else 'DIFFER'}")
                for name, d_lam, d_f, d_n, _ in check:
                    print(f"      {name:20s} lambda {d_lam:.1e}  f_error {d_f:.1e}  "
                          f"n_error {d_n:.1e}")
                if gtol == TIGHT_GTOL:
                    break
    ours_t, paper_t, peer_t = (np.array(c, dtype=np.float64) for c in zip(*rows, strict=True))
    print(f"\nmean per segment: cgi default {ours_t.mean() / 1e6:.1f} ms, cgi paper options "
          f"{paper_t.mean() / 1e6:.1f} ms, peer {peer_t.mean() / 1e6:.1f} ms; the peer takes "
          f"{peer_t.mean() / ours_t.mean():.0f}x cgi's default and "
          f"{peer_t.mean() / paper_t.mean():.0f}x cgi's paper options"
          + (" (its per-sample part extrapolated)" if extrapolated else ""))


if __name__ == "__main__":
    main()
