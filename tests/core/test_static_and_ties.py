"""Static segments (core/infer.py ``motion_extent``, ``STATIC``) and undecided ties
(core/select.py ``all_tied``, ``select(..., undecided_ties=...)``)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cgi_infer.core.constraint_types import PAPER_CONSTRAINT_TYPES
from cgi_infer.core.infer import STATIC, infer_segment, motion_extent
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.samples import Samples
from cgi_infer.core.select import Votes, all_tied, select
from cgi_infer.core.sim import CONSTRAINT_TYPES, DOF, SimulationOptions, simulate_segment
from cgi_infer.core.thresholds import PAPER_THRESHOLDS

FloatArray = NDArray[np.float64]

START_NS = 1_700_000_000_000_000_000
RATE_HZ = 120.0
TURN_LENGTH_M = 0.1  # turns count as the arc they sweep at this distance


def _stamps(n: int) -> NDArray[np.int64]:
    return START_NS + np.round(np.arange(n) * 1e9 / RATE_HZ).astype(np.int64)


def _samples(pos: FloatArray, rot: Rotation, *, wrench: bool = False,
             quat_xyzw: FloatArray | None = None) -> Samples:
    """Samples of the poses with velocities consistent with the motion (finite differences);
    ``quat_xyzw`` overrides the quaternions (e.g. sign-flipped ones) of ``rot``."""
    n = pos.shape[0]
    t_ns = _stamps(n)
    t_s = (t_ns - t_ns[0]).astype(np.float64) * 1e-9
    velocity = np.gradient(pos, t_s, axis=0)
    step = (rot[1:] * rot[:-1].inv()).as_rotvec() / np.diff(t_s)[:, None]  # world frame
    omega = np.vstack((step, step[-1:]))
    zeros = np.zeros((n, 3))
    return Samples(
        t_ns=t_ns,
        position=pos,
        quat_xyzw=rot.as_quat() if quat_xyzw is None else quat_xyzw,
        velocity=velocity,
        angular_velocity=omega,
        force=zeros if wrench else None,
        moment=zeros if wrench else None,
    )


def _unit(rng: np.random.Generator) -> FloatArray:
    v = rng.normal(size=3)
    out: FloatArray = v / np.linalg.norm(v)
    return out


def _resting(rng: np.random.Generator, n: int = 300, *, wrench: bool = False) -> Samples:
    """An object at rest seen through 0.2 mm / 0.001 rad (per axis) mocap noise."""
    p0 = rng.uniform(-0.5, 0.5, 3)
    pos = p0 + 2e-4 * rng.normal(size=(n, 3))
    rot = Rotation.from_rotvec(1e-3 * rng.normal(size=(n, 3))) * Rotation.random(
        random_state=rng)
    return _samples(pos, rot, wrench=wrench)


# -- 1. motion_extent ---------------------------------------------------------------------


def test_motion_extent_of_a_resting_object_is_below_half_a_millimetre() -> None:
    rng = np.random.default_rng(1)
    samples = _resting(rng)
    # Without the pose smoothing the noise alone would be about 0.56 mm (95th percentile
    # of a 3-D normal's norm: 2.8 s.d.); the 0.1 s window divides it by sqrt(13).
    raw = np.percentile(np.linalg.norm(samples.position - np.median(samples.position, 0),
                                       axis=1), 95)
    assert raw > 5e-4
    assert motion_extent(samples) < 5e-4


def test_motion_extent_of_a_translation_ramp() -> None:
    rng = np.random.default_rng(2)
    n, length = 600, 0.04
    s = np.linspace(-0.5, 0.5, n)
    pos = rng.uniform(-0.5, 0.5, 3) + np.outer(s * length, _unit(rng))
    rot = Rotation.from_quat(np.tile(Rotation.random(random_state=rng).as_quat(), (n, 1)))
    # |x - median| is uniform on [0, D/2]: its 95th percentile is 0.95 D/2 (the maximum,
    # D/2, is 5.3 % more; the tolerance tells them apart).
    assert motion_extent(_samples(pos, rot)) == pytest.approx(0.95 * length / 2, rel=0.02)


def test_motion_extent_of_a_rotation_ramp() -> None:
    rng = np.random.default_rng(3)
    n, theta = 600, 0.25
    angle = np.linspace(-theta, theta, n)
    rot = Rotation.from_rotvec(np.outer(angle, _unit(rng))) * Rotation.random(random_state=rng)
    pos = np.tile(rng.uniform(-0.5, 0.5, 3), (n, 1))  # the axis passes through the origin
    # The turn from the mean orientation is |angle|, uniform on [0, theta].
    assert motion_extent(_samples(pos, rot)) == pytest.approx(
        0.95 * theta * TURN_LENGTH_M, rel=0.02)


def _line_and_turn(rng: np.random.Generator, length: float, theta: float,
                   n: int = 500) -> tuple[FloatArray, Rotation]:
    """A straight-line translation of ``length`` combined with a turn of +-``theta``
    (non-uniform in time) about a random axis, plus a little orientation noise (the
    positions stay exactly on the line)."""
    s = np.sin(np.linspace(-1.2, 1.2, n)) / np.sin(1.2)
    pos = rng.uniform(-0.5, 0.5, 3) + np.outer(0.5 * length * s, _unit(rng))
    rot = Rotation.from_rotvec(np.outer(theta * s**3, _unit(rng))) * Rotation.random(
        random_state=rng)
    rot = Rotation.from_rotvec(1e-5 * rng.normal(size=(n, 3))) * rot
    return pos, rot


@pytest.mark.parametrize(("length", "theta"), [(0.03, 0.05), (0.01, 0.3)],
                         ids=["translation_dominates", "turn_dominates"])
def test_motion_extent_invariant_to_world_frame_and_quaternion_signs(
        length: float, theta: float) -> None:
    rng = np.random.default_rng(4)
    pos, rot = _line_and_turn(rng, length, theta)
    base = motion_extent(_samples(pos, rot))
    assert base > 5e-3
    world = Rotation.random(random_state=rng)
    shift = rng.uniform(-2.0, 2.0, 3)
    moved = motion_extent(_samples(world.apply(pos) + shift, world * rot))
    assert moved == pytest.approx(base, rel=1e-9, abs=1e-12)

    quat = rot.as_quat()
    flips = np.where(rng.random(pos.shape[0]) < 0.3, -1.0, 1.0)
    flips[0] = -1.0
    flipped = motion_extent(_samples(pos, rot, quat_xyzw=quat * flips[:, None]))
    assert np.count_nonzero(flips < 0) > 50
    assert flipped == pytest.approx(base, rel=1e-9, abs=1e-12)


def test_motion_extent_invariant_to_quaternion_signs_on_a_curved_path() -> None:
    rng = np.random.default_rng(5)
    n = 400
    s = np.linspace(0.0, 1.0, n)
    pos = 0.02 * np.stack((np.cos(3 * s), np.sin(3 * s), s), axis=1)
    rot = Rotation.from_rotvec(np.outer(s, [0.2, -0.1, 0.3])) * Rotation.random(
        random_state=rng)
    base = motion_extent(_samples(pos, rot))
    flips = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    flipped = motion_extent(_samples(pos, rot, quat_xyzw=rot.as_quat() * flips[:, None]))
    assert flipped == pytest.approx(base, rel=1e-12)


def test_motion_extent_invariant_to_world_frame_on_a_curved_path() -> None:
    n = 600
    s = np.linspace(0.0, np.pi, n)
    radius = 0.004  # a semicircle of 4 mm radius in the xy plane, constant orientation
    pos = radius * np.stack((np.cos(s), np.sin(s), np.zeros(n)), axis=1)
    rot = Rotation.identity(n)
    base = motion_extent(_samples(pos, rot))
    world = Rotation.from_euler("z", 45.0, degrees=True)
    moved = motion_extent(_samples(world.apply(pos), world * rot))
    assert moved == pytest.approx(base, rel=1e-6)


# -- 2, 3. static segments in infer_segment -----------------------------------------------


def test_resting_segment_is_static_without_fits() -> None:
    samples = _resting(np.random.default_rng(6), wrench=True)
    options = InferenceOptions()
    result = infer_segment(samples, PAPER_THRESHOLDS, options)
    assert result.constraint == STATIC == "static"
    assert result.candidates == ()
    assert result.n_samples == 300
    assert result.extra["motion_extent_m"] < options.min_motion_m
    assert result.extra["motion_extent_m"] == pytest.approx(motion_extent(samples))


@pytest.mark.parametrize("undecided_ties", [True, False])
def test_resting_segment_is_classified_with_min_motion_zero(undecided_ties: bool) -> None:
    samples = _resting(np.random.default_rng(6), wrench=True)
    options = InferenceOptions(min_motion_m=0.0, undecided_ties=undecided_ties)
    result = infer_segment(samples, PAPER_THRESHOLDS, options)
    assert {c.constraint for c in result.candidates} == set(CONSTRAINT_TYPES)
    assert "motion_extent_m" not in result.extra
    if undecided_ties and all_tied([c.votes() for c in result.candidates], result.mode):
        assert result.constraint == "unknown"
    else:
        assert result.constraint in CONSTRAINT_TYPES


def test_min_motion_threshold_compares_with_the_extent() -> None:
    pos, rot = _line_and_turn(np.random.default_rng(7), 0.006, 0.0, n=120)
    samples = _samples(pos, rot, wrench=True)
    extent = motion_extent(samples)
    assert 1e-3 < extent <= 0.003  # at most half the 6 mm line
    above = infer_segment(samples, PAPER_THRESHOLDS, InferenceOptions(min_motion_m=1.1 * extent))
    assert above.constraint == STATIC
    below = infer_segment(samples, PAPER_THRESHOLDS,
                          InferenceOptions(min_motion_m=0.9 * extent, fit_samples=60))
    assert below.constraint != STATIC and len(below.candidates) == len(CONSTRAINT_TYPES)


# Every type that moves (rigid does not: tests/core/test_null_models.py).
@pytest.mark.parametrize("constraint", [c for c in CONSTRAINT_TYPES if c != "rigid"])
def test_simulated_moving_segment_is_not_static(constraint: str) -> None:
    seg = simulate_segment(constraint, np.random.default_rng(8), SimulationOptions())
    # The truth moves: its largest turn (x 0.1 m) or excursion from the start exceeds 5 mm.
    truth = seg.truth
    turn = (Rotation.from_quat(truth.quat_xyzw)
            * Rotation.from_quat(truth.quat_xyzw[0]).inv()).magnitude()
    travel = np.linalg.norm(truth.position - truth.position[0], axis=1)
    assert max(np.max(turn) * TURN_LENGTH_M, np.max(travel)) > 2 * InferenceOptions().min_motion_m
    result = infer_segment(seg.samples, PAPER_THRESHOLDS)
    assert result.constraint != STATIC
    assert len(result.candidates) == len(CONSTRAINT_TYPES)
    assert "motion_extent_m" not in result.extra


# -- 4. all_tied and undecided ties -------------------------------------------------------


N = 1000
#: The selection functions do not depend on the types; synthetic votes of the paper's six.
SIX = PAPER_CONSTRAINT_TYPES
# Distinct fit errors decide between the two 1-DOF models in the paper's tie-break.
FIT_ERROR = {"prismatic": 2e-4, "axial_rotation": 3e-4, "planar": 1e-4,
             "fixed_point": 1e-4, "point_on_plane": 1e-5, "concentric_cylinder": 5e-5}


def _votes(counts: dict[str, int], field: str) -> list[Votes]:
    out = []
    for name in SIX:
        c = counts[name]
        if field == "eligible":  # force mode: eligible decides, position counts differ
            out.append(Votes(name, DOF[name], position_ok=N - 7 * DOF[name], force_ok=c,
                             moment_ok=c, eligible=c, fit_error_mean=FIT_ERROR[name]))
        else:  # kinematics: position_ok decides, no wrench, eligible counts differ
            out.append(Votes(name, DOF[name], position_ok=c, force_ok=None, moment_ok=None,
                             eligible=c - 3 * DOF[name], fit_error_mean=FIT_ERROR[name]))
    return out


def _fewest_dof() -> str:
    """The paper's tie-break: fewest DOF, then the lower fit error."""
    return min(SIX, key=lambda name: (DOF[name], FIT_ERROR[name]))


@pytest.mark.parametrize(("mode", "field"), [("force", "eligible"), ("kinematics", "position")])
def test_all_tied_votes_are_undecided(mode: str, field: str) -> None:
    tied = _votes(dict.fromkeys(SIX, 950), field)
    assert all_tied(tied, mode)
    kw = {"min_fraction": 0.0, "kinematic_fraction": 0.9}
    assert select(tied, N, mode, undecided_ties=True, **kw) == "unknown"
    paper = select(tied, N, mode, undecided_ties=False, **kw)
    assert paper == _fewest_dof() == "prismatic"
    # The order of the votes does not matter.
    assert select(tied[::-1], N, mode, undecided_ties=False, **kw) == paper
    assert select(tied[::-1], N, mode, undecided_ties=True, **kw) == "unknown"


@pytest.mark.parametrize(("mode", "field"), [("force", "eligible"), ("kinematics", "position")])
def test_unequal_votes_are_not_tied_and_undecided_ties_has_no_effect(
        mode: str, field: str) -> None:
    counts = dict.fromkeys(SIX, 950)
    counts["prismatic"] = 500  # fewest DOF, but not explaining enough in either mode
    counts["axial_rotation"] = 200
    counts["fixed_point"] = 990
    votes = _votes(counts, field)
    assert not all_tied(votes, mode)
    kw = {"min_fraction": 0.0, "kinematic_fraction": 0.9}
    # Force: most eligible (fixed_point, 990); kinematics: the least-DOF model with at
    # least 90 % of the positions (concentric_cylinder, 2 DOF, 950).
    expected = "fixed_point" if mode == "force" else "concentric_cylinder"
    assert select(votes, N, mode, undecided_ties=True, **kw) == expected
    assert select(votes, N, mode, undecided_ties=False, **kw) == expected


def test_all_tied_uses_the_modes_own_count() -> None:
    # Equal eligible counts but different position counts: tied in force mode only.
    force_tied = _votes(dict.fromkeys(SIX, 800), "eligible")
    assert all_tied(force_tied, "force")
    assert not all_tied(force_tied, "kinematics")
    assert not all_tied(force_tied, "position_votes")
    # Equal position counts, different eligible counts: tied in kinematics modes only.
    kin_tied = _votes(dict.fromkeys(SIX, 800), "position")
    assert all_tied(kin_tied, "kinematics")
    assert all_tied(kin_tied, "position_votes")
    assert not all_tied(kin_tied, "force")
    # A single model is never "all tied".
    assert not all_tied(force_tied[:1], "force")


# -- 5. options -----------------------------------------------------------------------------


@pytest.mark.parametrize("value", [-1.0, -1e-9, float("nan"), float("inf")])
def test_min_motion_must_be_finite_and_not_negative(value: float) -> None:
    with pytest.raises(ValueError, match="min_motion_m"):
        InferenceOptions(min_motion_m=value)


def test_min_motion_and_undecided_ties_defaults_and_zero() -> None:
    assert InferenceOptions(min_motion_m=0.0).min_motion_m == 0.0
    defaults = InferenceOptions()
    assert defaults.min_motion_m > 0.0
    assert defaults.undecided_ties is True
