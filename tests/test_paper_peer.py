"""The paper peer of ``benchmarks/paper_peer.py`` computes what cgi computes: its
per-sample BFGS multipliers and force/moment errors equal cgi's batched solve."""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pytest

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.constraint_types import PAPER_CONSTRAINT_TYPES
from cgi_infer.core.fit import batch_from_samples, fit_model
from cgi_infer.core.forces import wrench_criteria
from cgi_infer.core.models import MODELS
from cgi_infer.core.samples import Samples
from cgi_infer.core.sim import SimulationOptions, simulate_segment
from tests.scripts import load_script

PAPER_MODELS = {name: MODELS[name] for name in PAPER_CONSTRAINT_TYPES}


@pytest.fixture(scope="module")
def peer() -> ModuleType:
    return load_script("benchmarks/paper_peer.py", "paper_peer")


def fitted(ctype: str, seed: int) -> tuple[Samples, dict[str, FloatArray]]:
    """A 30-sample simulated segment and every model's (cgi) fit to it."""
    sim = simulate_segment(ctype, np.random.default_rng(seed),
                           SimulationOptions(rate_hz=120.0, duration_s=0.25))
    batch = batch_from_samples(sim.samples)
    return sim.samples, {name: fit_model(model, batch, restarts=0, loss="linear").alpha
                         for name, model in PAPER_MODELS.items()}


def test_per_sample_multipliers_equal_the_batched_solve(peer: ModuleType) -> None:
    """On the collar, whose J is the worst conditioned: converged, the per-sample solve
    is the batched one (the paper's sign: the error is the force the constraint does
    not carry)."""
    samples, alphas = fitted("concentric_cylinder", 5)
    assert samples.force is not None and samples.moment is not None
    batch = batch_from_samples(samples)
    for name, model in PAPER_MODELS.items():
        alpha = alphas[name]
        got = peer.peer_criteria(model, batch, alpha, samples.force, samples.moment, gtol=1e-10)
        want = wrench_criteria(model, batch, alpha, samples.force, samples.moment,
                               gravity=False, moment_length=None, friction="sequential")
        scale = np.abs(want.multipliers).max()
        np.testing.assert_allclose(got.multipliers, want.multipliers, rtol=0, atol=1e-6 * scale,
                                   err_msg=name)
        np.testing.assert_allclose(got.f_error, want.f_error, rtol=0, atol=1e-7, err_msg=name)
        np.testing.assert_allclose(got.n_error, want.n_error, rtol=0, atol=1e-7, err_msg=name)


def test_the_benchmarks_agreement_check_passes_at_scipys_tolerance(peer: ModuleType) -> None:
    """The check the benchmark prints, at its default (scipy's) BFGS tolerance: within
    the stated tolerance, and the votes at Table 3's thresholds identical."""
    samples, alphas = fitted("axial_rotation", 2)
    for name, d_lam, d_f, d_n, same in peer.agreement(samples, alphas):
        assert d_lam <= peer.LAMBDA_TOL and max(d_f, d_n) <= peer.ERROR_TOL, name
        assert same, name
    for name, d_lam, d_f, d_n, _ in peer.agreement(samples, alphas, gtol=peer.TIGHT_GTOL):
        assert max(d_lam, d_f, d_n) <= peer.TIGHT_TOL, name
