"""The interface every constraint model implements, and data-driven initial guesses."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Self

import numpy as np

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.errors import InvalidParametersError
from cgi_infer.core.models._terms import Evaluation, Frame, PoseBatch, unit
from cgi_infer.core.noise import white_noise_d3
from cgi_infer.core.rotations import rotvecs_from_matrices

ReportParams = dict[str, Any]


Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ReportParameters:
    """Base of each model's frozen parameter record: its fields are the report's names
    (docs/format.md, Report), 3-vectors as ``(x, y, z)`` tuples, scalars as floats."""

    def to_report(self) -> ReportParams:
        """The report's ``parameters`` mapping (JSON-able lists and floats)."""
        out: ReportParams = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else float(value)
        return out

    @classmethod
    def from_report(cls, values: Mapping[str, Any]) -> Self:
        """The record of a report's ``parameters`` (unknown keys ignored)."""
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            if f.name not in values:
                raise InvalidParametersError(f"{cls.__name__}: missing parameter {f.name!r}")
            value = values[f.name]
            if f.type in ("Vec3", Vec3):
                vec = np.asarray(value, dtype=np.float64).reshape(-1)
                if vec.shape != (3,) or not np.all(np.isfinite(vec)):
                    raise InvalidParametersError(
                        f"{cls.__name__}: {f.name} must be 3 finite numbers")
                kwargs[f.name] = (float(vec[0]), float(vec[1]), float(vec[2]))
            else:
                kwargs[f.name] = float(value)
        return cls(**kwargs)


class ConstraintModel(ABC):
    """A geometric constraint ``Phi(p, alpha) = 0`` on a rigid body (paper section 5).

    ``alpha`` is the paper's parameter vector of the model (``n_params`` entries, laid
    out as the model's docstring says). All batched arrays hold n samples.

    Subclasses provide :meth:`evaluate` (the k pose constraint equations with their
    pose and parameter derivatives), :meth:`parameter_equations` (the paper's
    parameter equations such as ``t . t - 1 = 0``, which do not depend on the pose),
    :meth:`kinematic_error` (paper Table 2, metres), :meth:`initial_guesses` and the
    conversion to the report's parameters.
    """

    name: ClassVar[str]
    dof: ClassVar[int]
    n_rows: ClassVar[int]  # k: pose constraint equations
    n_params: ClassVar[int]
    # Pose equations that hold the body's orientation, outside the paper's kinematic
    # criterion: (row, True when the row is an angle (a unit body vector) rather
    # than a length).
    orientation_rows: ClassVar[tuple[tuple[int, bool], ...]] = ()
    #: The frozen record of this model's report parameters.
    parameters_type: ClassVar[type[ReportParameters]]
    #: How the constraint lets the body turn: "free" (any rotation), "axis" (only about
    #: the model's world direction: hinge, collar, planar) or "none" (prismatic).
    rotation_freedom: ClassVar[str] = "free"
    #: Dimensions the kinematic criterion measures: (position, orientation); None =
    #: the pose equations' (rows outside / inside ``orientation_rows``).
    criterion_dims: ClassVar[tuple[int, int] | None] = None
    #: The slice of ``alpha`` holding the body point s_bar the position criterion
    #: measures (None: it measures the body origin).
    body_point_slice: ClassVar[slice | None] = None
    #: The paper model this one contains as a special case (the screw: the hinge, pitch
    #: 0), or None. When the votes go to that model and this one, supported by the motion
    #: (:meth:`kinematic_support`: its extra parameter determined), has nearly as many
    #: (:data:`NESTED_VOTE_SHARE`), this one wins (see ``core.infer``).
    nests: ClassVar[str | None] = None
    #: Whether the geometry has a closed form (:meth:`fit_closed_form`): the fit then
    #: makes no iterations (the free model has nothing to fit, the rigid one a mean pose).
    closed_form: ClassVar[bool] = False

    def fit_closed_form(self, batch: PoseBatch, tukey_c: float | None) -> FloatArray:
        """The fitted ``alpha`` in closed form (``closed_form`` models): least squares,
        or with ``tukey_c`` reweighted by Tukey's biweight at that many robust scales."""
        raise NotImplementedError(f"{self.name} has no closed-form fit")

    def criterion_lever(self, alpha: FloatArray) -> float:
        """Distance (m) from the body origin to the body point the position criterion
        measures (``body_point_slice`` of ``alpha``; 0 when it measures the origin): the
        orientation noise moves that point by the lever times the angle."""
        if self.body_point_slice is None:
            return 0.0
        return float(np.linalg.norm(alpha[self.body_point_slice]))

    def criterion_dimensions(self) -> tuple[int, int]:
        """(position, orientation) dimensions of the kinematic criterion of a sample."""
        if self.criterion_dims is not None:
            return self.criterion_dims
        k_ori = len(self.orientation_rows)
        return self.n_rows - k_ori, k_ori

    def rotation_residual(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray | None:
        """``(n, d)`` the part of each sample's turn the constraint forbids (rad): the
        rotation vector of ``A_i`` relative to the mean orientation, whole for "none",
        its component off the model's direction for "axis"; None for "free". Free of
        any lever arm and of degenerate body vectors, so comparable across models."""
        if self.rotation_freedom == "free":
            return None
        ref = _mean_rotation(batch.A)
        rv = rotvecs_from_matrices(batch.A @ ref.T)
        if self.rotation_freedom == "none":
            return rv
        if not isinstance(self, DirectionalModel):
            raise TypeError(f"{self.name}: rotation about an axis needs a direction")
        a = self.direction(alpha)
        e1 = unit(np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0]))
        e2 = np.cross(a, e1)
        out: FloatArray = np.stack([rv @ e1, rv @ e2], axis=1)
        return out

    def identifiable(self, batch: PoseBatch, alpha: FloatArray) -> str | None:
        """Why the fitted geometry is not determined by this motion (e.g. a hinge that
        barely turns is a line), or None when it is. Here: a body point more than
        :data:`MAX_LEVER_M` from the body origin (an ill-posed fit runs off along its
        valley; no hand-held object has its contact metres away)."""
        lever = self.criterion_lever(alpha)
        if lever > MAX_LEVER_M:
            return (f"the body point runs off to {lever:.3g} m from the body origin "
                    f"(> {MAX_LEVER_M:g} m): the motion does not place it")
        return None

    def kinematic_support(self, batch: PoseBatch, alpha: FloatArray) -> str | None:
        """Why the motion does not support this model although its fit converged, or
        None; a model it does not support cannot win (in every selection mode). None for
        the paper's six (their votes and description lengths decide alone). The models
        cgi adds (a departure) must fit at the noise (:func:`misfit_reason`: a model that
        constrains more dimensions must not win by hiding a smooth misfit below the
        description length's noise level, twice the white noise), and one that nests a
        paper model must differ from it (a screw whose pitch does not advance it is a
        hinge)."""
        return None

    @abstractmethod
    def evaluate(self, batch: PoseBatch, alpha: FloatArray, *, jacobians: bool = True,
                 basis: bool = True, velocity: bool = True) -> Evaluation:
        """The pose constraint equations and their derivatives at every sample: the
        Jacobians by alpha with ``jacobians``, the wrench basis (``phi_r``, ``phi_pi``)
        with ``basis``; without ``velocity`` the velocity rows (``delta Phi``) and their
        Jacobian are left 0 (a fit of the pose equations alone)."""

    @abstractmethod
    def parameter_equations(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Residuals ``(m,)`` of the parameter equations and their Jacobian ``(m, p)``."""

    @abstractmethod
    def kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        """The paper's kinematic error criterion (Table 2) per sample, metres ``(n,)``."""

    def criterion_residuals(
        self, batch: PoseBatch, alpha: FloatArray, length: float
    ) -> FloatArray | None:
        """``(n, r)`` rows whose norm is ``hypot(kinematic_error, orientation_error)``,
        for a model whose criterion is not its pose equations (then its geometry is
        polished on them, see :func:`cgi_infer.core.fit.polish_on_criterion`); None
        when the criterion is the pose equations themselves."""
        return None

    def paper_kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        """The paper's Table 2 criterion to the letter, metres ``(n,)``; the same as
        :meth:`kinematic_error` except where a model departs from it (and says why)."""
        return self.kinematic_error(batch, alpha)

    @abstractmethod
    def initial_guesses(self, batch: PoseBatch) -> list[FloatArray]:
        """Data-driven starting points for the fit (best first)."""

    def initial_guess(self, batch: PoseBatch) -> FloatArray:
        """The best data-driven starting point (the first of :meth:`initial_guesses`)."""
        return self.initial_guesses(batch)[0]

    @abstractmethod
    def restart_guesses(
        self, batch: PoseBatch, alpha: FloatArray, rng: np.random.Generator, count: int
    ) -> list[FloatArray]:
        """``count`` random restarts around ``alpha`` (directions rotated by tens of degrees)."""

    @abstractmethod
    def normalize(self, alpha: FloatArray, batch: PoseBatch) -> FloatArray:
        """Canonical form of a fitted ``alpha`` (unit vectors, sign conventions)."""

    @abstractmethod
    def report_parameters(self, alpha: FloatArray, batch: PoseBatch) -> ReportParams:
        """The report's semantic parameters (docs/format.md, Report) of ``alpha``."""

    @abstractmethod
    def alpha_from_report(
        self, params: ReportParams, reference_pose: tuple[FloatArray, FloatArray] | None = None
    ) -> FloatArray:
        """``alpha`` from report parameters.

        ``reference_pose`` = (position (3,), quat_xyzw (4,)) of one pose on the
        constraint, for the models whose report omits body vectors (t_bar, s_bar).
        """

    # -- generic helpers -------------------------------------------------------------
    def parameters(self, alpha: FloatArray, batch: PoseBatch) -> ReportParameters:
        """The frozen report-parameter record of ``alpha``."""
        return self.parameters_type.from_report(self.report_parameters(alpha, batch))

    def alpha_from_parameters(
        self, params: ReportParameters, reference_pose: tuple[FloatArray, FloatArray] | None = None
    ) -> FloatArray:
        """``alpha`` from the record (see :meth:`alpha_from_report`)."""
        return self.alpha_from_report(params.to_report(), reference_pose)

    def orientation_error(
        self, batch: PoseBatch, alpha: FloatArray, length: float, phi: FloatArray | None = None
    ) -> FloatArray:
        """Orientation part of the constraint as a distance ``(n,)`` (m).

        The paper's kinematic criteria (Table 2) ignore orientation, so a hinge model
        passes any ball-joint motion. This measures the orientation equations: angle
        rows (``(A t) . g`` with unit t, the sine of a tilt) times the characteristic
        ``length``, length rows as they are. Zero for models without such rows.
        """
        if not self.orientation_rows:
            return np.zeros(len(batch))
        values = self.phi(batch, alpha) if phi is None else phi
        rows = [
            (length if is_angle else 1.0) * values[:, i] for i, is_angle in self.orientation_rows
        ]
        out: FloatArray = np.sqrt(np.sum(np.square(rows), axis=0))
        return out

    def phi(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        """``Phi`` ``(n, k)``."""
        return self.evaluate(batch, alpha, jacobians=False, basis=False).phi

    def delta_phi(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        """``delta Phi = Phi_r v + Phi_pi omega`` ``(n, k)``."""
        return self.evaluate(batch, alpha, jacobians=False, basis=False).delta_phi


class DirectionalModel(ConstraintModel):
    """A model whose geometry hangs on one world direction (a plane normal or an axis).

    Its guesses are built by :meth:`guess_for_direction` from candidate directions
    the data suggest, and its restarts from random rotations of the fitted direction.
    """

    #: Where ``(wx, wy)`` sit in ``alpha``: the direction is ``exp(skew([wx, wy, 0])) e_z``.
    w_slice: ClassVar[slice]

    def direction(self, alpha: FloatArray) -> FloatArray:
        """The world direction (unit normal or axis) of ``alpha``."""
        return Frame.from_w(alpha[self.w_slice]).col("z")

    @abstractmethod
    def guess_for_direction(self, batch: PoseBatch, direction: FloatArray) -> FloatArray:
        """The best ``alpha`` for a given world direction, by linear least squares."""

    @abstractmethod
    def candidate_directions(self, batch: PoseBatch) -> list[FloatArray]:
        """World directions suggested by the data (best first)."""

    def initial_guesses(self, batch: PoseBatch) -> list[FloatArray]:
        return [self.guess_for_direction(batch, d) for d in self.candidate_directions(batch)]

    def initial_guess(self, batch: PoseBatch) -> FloatArray:
        return self.guess_for_direction(batch, self.candidate_directions(batch)[0])

    def restart_guesses(
        self, batch: PoseBatch, alpha: FloatArray, rng: np.random.Generator, count: int
    ) -> list[FloatArray]:
        base = self.direction(alpha)
        return [
            self.guess_for_direction(batch, random_rotation_near(base, rng, 0.5))
            for _ in range(count)
        ]


def _mean_rotation(mats: FloatArray) -> FloatArray:
    """The rotation nearest (Frobenius) to the mean of ``(n, 3, 3)`` rotations."""
    u, _, vt = np.linalg.svd(mats.mean(axis=0))
    d = np.sign(np.linalg.det(u @ vt))
    out: FloatArray = u @ np.diag([1.0, 1.0, d]) @ vt
    return out


def upper(direction: FloatArray) -> FloatArray:
    """The unit direction with a non-negative z component (signs are arbitrary: docs/format.md)."""
    d = unit(direction)
    return -d if d[2] < 0.0 else d


# -- initial-guess helpers -----------------------------------------------------------


def random_rotation_near(vec: FloatArray, rng: np.random.Generator, scale: float) -> FloatArray:
    """``vec`` rotated about a random axis by a normal random angle of s.d. ``scale`` rad."""
    from cgi_infer.core.rotations import matrices_from_rotvecs

    axis = unit(rng.normal(size=3))
    return matrices_from_rotvecs(axis * rng.normal(scale=scale)) @ vec


def dominant_rotation_axis(batch: PoseBatch) -> tuple[FloatArray, float]:
    """World axis of the rotations relative to the middle sample, and their rms angle (rad)
    (once per batch: several models start from it)."""
    hit = batch.memo.get("dominant_rotation_axis")
    if hit is None:
        axis, angle = _dominant_rotation_axis(batch)
        hit = np.concatenate([axis, [angle]])
        hit.flags.writeable = False
        batch.memo["dominant_rotation_axis"] = hit
    return hit[:3].copy(), float(hit[3])


#: Below this cosine of the turn (about 154 degrees) :func:`rotvecs_of` takes the general
#: log map (the skew part alone loses the axis near a half turn).
_LOG_COS_LIMIT = -0.9


def rotvecs_of(mats: FloatArray) -> FloatArray:
    """Rotation vectors (log map) of ``(n, 3, 3)`` rotations: from the skew part,
    ``theta = atan2(|v|, (tr - 1) / 2)`` with ``v = vee(R - R^T) / 2 = sin(theta) u`` (a
    few array operations), and by
    :func:`~cgi_infer.core.rotations.rotvecs_from_matrices` for turns near a half turn."""
    v = 0.5 * np.stack([mats[:, 2, 1] - mats[:, 1, 2], mats[:, 0, 2] - mats[:, 2, 0],
                        mats[:, 1, 0] - mats[:, 0, 1]], axis=1)
    cos = 0.5 * (mats[:, 0, 0] + mats[:, 1, 1] + mats[:, 2, 2] - 1.0)
    sin = np.sqrt(np.einsum("ni,ni->n", v, v))
    theta = np.arctan2(sin, cos)
    small = sin < 1e-12
    out: FloatArray = v * np.where(small, 1.0, theta / np.where(small, 1.0, sin))[:, None]
    far = cos < _LOG_COS_LIMIT
    if np.any(far):
        out[far] = rotvecs_from_matrices(mats[far])
    return out


def _dominant_rotation_axis(batch: PoseBatch) -> tuple[FloatArray, float]:
    ref = batch.A[len(batch) // 2]
    rel = batch.A @ ref.T
    rv = rotvecs_of(rel)
    _, s, vt = np.linalg.svd(rv, full_matrices=False)
    return unit(vt[0]), float(s[0] / np.sqrt(len(batch)))


def principal_directions_of_path(batch: PoseBatch
                                 ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`principal_directions` of the body origin's positions (once per batch)."""
    hit = batch.memo.get("principal_directions")
    if hit is None:
        mean, axes, spread = principal_directions(batch.r)
        hit = np.vstack([mean, axes, spread])
        hit.flags.writeable = False
        batch.memo["principal_directions"] = hit
    return hit[0].copy(), hit[1:4].copy(), hit[4].copy()


def principal_directions(points: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mean ``(3,)``, principal axes (rows, largest spread first) ``(3, 3)``, spreads ``(3,)``."""
    mean = points.mean(axis=0)
    _, s, vt = np.linalg.svd(points - mean, full_matrices=False)
    spread = s / np.sqrt(max(len(points), 1))
    if vt.shape[0] < 3:  # fewer than three samples
        vt = np.linalg.qr(np.vstack([vt, np.eye(3)]).T)[0].T[:3]
        spread = np.concatenate([spread, np.zeros(3 - len(spread))])
    return mean, vt, spread


#: Farthest a body point (contact, ball centre, collar point) may lie from the body
#: origin and count as determined (m).
MAX_LEVER_M = 2.0

#: A path in a plane is a line to the data when its narrower extent is below this many
#: white-noise levels of the path (pure noise spans about 3.3 of them, 5th to 95th
#: percentile) and below :data:`LINE_RATIO` of its wider extent: a plane through it is
#: then not determined by it. (Both: at 2 Hz the third differences of an unresolved
#: motion overstate the noise; a long, slightly bent path is not a line.)
LINE_NOISE_LEVELS = 10.0
LINE_RATIO = 0.1


def is_line(wide: float, narrow: float, noise: float) -> bool:
    """Whether a path with these in-plane extents and noise (:func:`path_in_plane`) is a
    line to the data (see :data:`LINE_NOISE_LEVELS`)."""
    return narrow < LINE_NOISE_LEVELS * noise and narrow < LINE_RATIO * wide


#: Noise floor (m) of :func:`path_in_plane` (noise-free simulations).
_PATH_NOISE_FLOOR_M = 1e-5


def turn_about(batch: PoseBatch, body_vector: FloatArray, world_axis: FloatArray) -> float:
    """How far (rad, 5th to 95th percentile) the body turns about ``world_axis``: the
    angle swept in the plane normal to it by ``body_vector`` (body axes; one that stays
    normal to the axis under the model's motion)."""
    e = batch.A @ (body_vector / max(float(np.linalg.norm(body_vector)), 1e-300))
    e0 = e[0]
    phi = np.unwrap(np.arctan2(e @ np.cross(world_axis, e0), e @ e0))
    lo, hi = np.percentile(phi, [5.0, 95.0])
    return float(hi - lo)


def normal_to(v: FloatArray) -> FloatArray:
    """A unit vector normal to ``v`` ``(3,)``."""
    u = np.cross(v, np.eye(3)[int(np.argmin(np.abs(v)))])
    out: FloatArray = u / np.linalg.norm(u)
    return out


def path_in_plane(points: FloatArray, normal: FloatArray) -> tuple[float, float, float]:
    """The wider and narrower extent (m, 5th to 95th percentile) of ``(n, 3)`` points
    projected on the plane with unit ``normal``, and the points' white noise (m, MAD of
    their third differences over sqrt(20), floored at 10 um)."""
    rel = points - points.mean(axis=0)
    flat = rel - np.outer(rel @ normal, normal)
    _, _, vt = np.linalg.svd(flat, full_matrices=False)
    lo, hi = np.percentile(flat @ vt[:2].T, [5.0, 95.0], axis=0)
    noise = white_noise_d3(points)
    return float(hi[0] - lo[0]), float(hi[1] - lo[1]), max(noise, _PATH_NOISE_FLOOR_M)


#: A constraint's residuals are noise when their robust spread is at most this many
#: times their white noise (third differences): on the kinematics matrix's simulated
#: segments (2 mm, 3 % gross outliers, 10-120 Hz) the true models' ratios stay below 1.5,
#: the smooth misfits that beat the true model's description length lie above 2.
MISFIT_RATIO = 2.0


def misfit_ratio(rows: FloatArray) -> float:
    """Robust spread (1.4826 MAD per column, RMS over columns) of ``(n, k)`` residual rows
    over their white noise (:func:`~cgi_infer.core.noise.white_noise_d3`): about 1 for
    white residuals, more for a smooth misfit (gross outliers count in neither)."""
    med = np.median(rows, axis=0)
    spread = 1.4826 * np.median(np.abs(rows - med), axis=0)
    white = white_noise_d3(rows)
    return float(np.sqrt(np.mean(spread**2)) / max(white, 1e-300))


def misfit_reason(rows: FloatArray, what: str) -> str | None:
    """Why residual ``rows`` (m) are not noise (:data:`MISFIT_RATIO`), or None."""
    ratio = misfit_ratio(rows)
    if ratio > MISFIT_RATIO:
        return (f"{what} are not noise (spread {ratio:.2f} times their white noise, "
                f"> {MISFIT_RATIO:g}): a smooth misfit")
    return None


def fixed_point_lstsq(batch: PoseBatch) -> tuple[FloatArray, FloatArray]:
    """Least-squares body point ``s`` and world point ``P`` with ``r + A s = P``.

    Solved through the 6 x 6 normal equations (minimum-norm where the motion leaves
    them singular, e.g. a hinge, whose every axis point is fixed).
    """
    n = len(batch)
    sum_a = batch.A.sum(axis=0)
    normal = np.zeros((6, 6))
    normal[:3, :3] = n * np.eye(3)
    normal[:3, 3:] = -sum_a.T
    normal[3:, :3] = -sum_a
    normal[3:, 3:] = n * np.eye(3)
    rhs = np.concatenate([-np.einsum("nji,nj->i", batch.A, batch.r), batch.r.sum(axis=0)])
    sol = np.linalg.lstsq(normal, rhs, rcond=1e-10)[0]
    return sol[:3], sol[3:]
