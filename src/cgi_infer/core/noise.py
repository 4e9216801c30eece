"""The recording's own noise, and the thresholds derived from it (``thresholds: auto``,
a departure: the paper hand-sets its Table 3 per tool).

The white noise of the mocap position (m per axis) and orientation (rad per axis) comes
from the third differences of the pose stream (robust s.d. over sqrt(20): smooth motion
cancels, single outliers do not count), and that of the object force (N) and moment
(N m) from the third differences of the object wrench on the same time base: what the
criteria see.

A model's position criterion at a sample is the norm of its k_p position errors (the
distance of the point it measures — the body origin, or a body point s* at a lever
|s_bar| from it — from where the constraint allows it) and, with
``kinematic_orientation``, its k_o forbidden angles times L. Under the noise each
position error has the variance ``s_p^2 + |s_bar|^2 s_o^2`` (the orientation noise
moves s* by the lever times the angle) and each angle term ``(L s_o)^2``, so the
criterion's square is a weighted sum of chi-squares, approximated by c chi2(nu) with
Satterthwaite's c = sum w^2 / sum w and nu = (sum w)^2 / sum w^2 (exact when the weights
are equal): the threshold is ``sqrt(c chi2(1 - rate, nu))`` with the stated false
rejection ``rate`` per sample (:data:`AUTO_FALSE_REJECTION`).

Force and moment thresholds are derived per sample (:func:`wrench_noise_sources`,
:func:`wrench_thresholds_from_moments`). A model's force and moment errors are linear in
the applied wrench, ``e_i = F_i (I - B_i (W B_i)^+ W) w_i`` (the reaction's columns B_i,
with ``friction: joint`` the two friction columns among them, the moment weighting W and
the sequential friction removal F_i), so the wrench's noise, written as a linear map S_i
of independent unit sources, gives the errors the covariance ``C_i = E_i E_i^T`` with
``E_i = F_i W^-1 P_i W S_i`` (``cgi_infer.core.forces.wrench_criteria``). Its force and
moment blocks have as many nonzero eigenvalues as the residual has dimensions (3 less the
reaction's and the friction's there: a ball joint's force none, its moment three, a
hinge's none once its friction moment is fitted), and each squared error is a weighted
sum of chi-squares: the threshold is its ``1 - rate`` quantile by Satterthwaite's
approximation (exact when the weights are equal; 0 where the reaction takes every
dimension). The sources: the sensed force and moment (from each sensor's quiet periods,
:func:`quiet_wrench_noise`, transferred to the object with the lever arms and the
orientation noise times each sensor's force, the tongs' pinch; else the third differences
of the object wrench), the orientation noise turning the wrench against the reaction
(``s_o |f|``), the position noise of the point the constraint acts on (the moment arm,
with the lever times the orientation noise), and the friction's direction, removed along
the measured velocity (``|f . v_hat| s_v / |v|`` across the motion). The systematic terms
the paper's wrench model leaves out are handled where measured to dominate: the friction
that sequential removal leaves (``thresholds: auto`` fits it jointly, see
docs/config.md) and, in the joint fit, a friction larger than the applied wrench
(dropped: it is a fit exploiting a friction direction the reaction nearly spans).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from cgi_infer.core.arrays import BoolArray, FloatArray
from cgi_infer.core.rotations import rotvecs_from_matrices, skew
from cgi_infer.core.samples import Samples
from cgi_infer.core.thresholds import Thresholds

if TYPE_CHECKING:  # the models import this module's white-noise estimate
    from cgi_infer.core.models import ConstraintModel

#: Stated false rejection rate per sample of the derived position thresholds.
AUTO_FALSE_REJECTION = 1e-4
#: Floor (m) of the position noise (noise-free simulations).
_POSITION_FLOOR_M = 1e-6
#: Fewest samples for an estimate.
MIN_SAMPLES = 8


def white_noise_d3(values: FloatArray) -> float:
    """White-noise s.d. per column of ``(n, c)`` ``values`` (RMS over columns): the
    robust s.d. (MAD) of the third differences over sqrt(20), their variance ratio."""
    if values.shape[0] < MIN_SAMPLES:
        return 0.0
    return _robust_sd_d3(np.diff(values, 3, axis=0))


def _robust_sd_d3(d3: FloatArray) -> float:
    """The white-noise s.d. (RMS over columns) behind third differences ``(m, c)``: their
    robust s.d. (MAD) over sqrt(20), their variance ratio."""
    mad = np.median(np.abs(d3 - np.median(d3, axis=0)), axis=0)
    return float(np.sqrt(np.mean((1.4826 * mad) ** 2 / 20.0)))


def position_noise_m(samples: Samples) -> float:
    """White position noise of the body origin (m per axis, :func:`white_noise_d3`)."""
    return white_noise_d3(samples.position)


def rotation_noise_rad(samples: Samples) -> float:
    """White orientation noise (rad per axis): :func:`white_noise_d3` of the rotation
    vectors relative to the chordal mean orientation."""
    if len(samples) < MIN_SAMPLES:
        return 0.0
    mats = samples.rotation
    u, _, vt = np.linalg.svd(mats.mean(axis=0))
    ref = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    return white_noise_d3(rotvecs_from_matrices(mats @ ref.T))


@dataclass(frozen=True)
class NoiseLevels:
    """White noise per axis: mocap position (m) and orientation (rad), object force (N)
    and moment (N m; None without wrenches), and the samples it came from."""

    position_m: float
    orientation_rad: float
    force_n: float | None
    moment_nm: float | None
    n_samples: int
    velocity_mps: float = 0.0
    angular_velocity_radps: float = 0.0
    #: Where the force and moment noise came from: "third_differences" (of the object
    #: wrench), "quiet_periods" (of each sensor, :func:`quiet_wrench_noise`) or "none".
    wrench_source: str = "third_differences"

    def to_report(self) -> dict[str, float | int | str | None]:
        return {"position_m": self.position_m, "orientation_rad": self.orientation_rad,
                "velocity_mps": self.velocity_mps,
                "angular_velocity_radps": self.angular_velocity_radps,
                "force_n": self.force_n, "moment_nm": self.moment_nm,
                "wrench_source": self.wrench_source, "n_samples": self.n_samples}


def estimate_noise(samples: Samples) -> NoiseLevels | None:
    """The white noise of ``samples`` (see the module docstring); None with fewer than
    :data:`MIN_SAMPLES` samples."""
    n = len(samples)
    if n < MIN_SAMPLES:
        return None
    force = None if samples.force is None else white_noise_d3(samples.force)
    moment = None if samples.moment is None else white_noise_d3(samples.moment)
    return NoiseLevels(position_m=max(position_noise_m(samples), _POSITION_FLOOR_M),
                       orientation_rad=rotation_noise_rad(samples), force_n=force,
                       moment_nm=moment,
                       n_samples=n, velocity_mps=white_noise_d3(samples.velocity),
                       angular_velocity_radps=white_noise_d3(samples.angular_velocity))


def noise_lever(model: ConstraintModel, alpha: FloatArray) -> float:
    """The lever (m) of ``model``'s body point the derived thresholds grant orientation
    noise for: its distance from the body origin, at most ``MAX_LEVER_M`` (a point
    farther is one the motion does not place, no hand-held object's contact: the noise
    of a point 40 m away would let a pen tip pass an eraser's moments)."""
    from cgi_infer.core.models.base import MAX_LEVER_M

    return min(model.criterion_lever(alpha), MAX_LEVER_M)


def auto_position_threshold(
    model: ConstraintModel, alpha: FloatArray, noise: NoiseLevels, length: float,
    kinematic_orientation: bool, rate: float = AUTO_FALSE_REJECTION,
) -> float:
    """The position threshold (m) of ``model`` fitted as ``alpha`` under ``noise``: the
    criterion's ``1 - rate`` quantile (see the module docstring)."""
    kp, ko = model.criterion_dimensions()
    if not kinematic_orientation:
        ko = 0
    lever = noise_lever(model, alpha)
    var_p = noise.position_m**2 + (lever * noise.orientation_rad) ** 2
    var_o = (length * noise.orientation_rad) ** 2
    weights = np.array([var_p] * kp + [var_o] * ko) if kp + ko else np.array([var_p])
    scale = float(np.sum(weights**2) / np.sum(weights))
    dof = float(np.sum(weights) ** 2 / np.sum(weights**2))
    return float(np.sqrt(scale * chi2_quantile(np.asarray(dof), rate)))


def with_auto_position(thresholds: Thresholds, position_m: float) -> Thresholds:
    """``thresholds`` with the derived position threshold."""
    return Thresholds(position=position_m, force=thresholds.force, moment=thresholds.moment)


def chi2_quantile(dof: FloatArray, rate: float) -> FloatArray:
    """``chi2.ppf(1 - rate, dof)`` elementwise (dof > 0): ``2 P^-1(dof / 2, 1 - rate)``,
    P the regularised lower incomplete gamma."""
    from scipy.special import gammaincinv  # here: scipy.stats costs a second to import

    out: FloatArray = 2.0 * gammaincinv(0.5 * dof, 1.0 - rate)
    return out


def wrench_noise_sources(noise: NoiseLevels, force: FloatArray, moment: FloatArray,
                         lever: float) -> FloatArray:
    """The noise of each sample's object wrench as a linear map ``(n, 6, 12)`` of twelve
    independent unit-variance sources (see the module docstring):

    * the sensed force and moment, white at ``noise.force_n`` and ``noise.moment_nm``
      per axis;
    * the orientation noise ``s_o``: the wrench is compared with a reaction evaluated at
      the measured orientation, so it is turned by ``dtheta`` against it, ``dtheta x f``
      and ``dtheta x n`` (``s_o |f|`` across the force);
    * the position noise of the point the constraint acts on, ``s_p`` and, for a body
      point at ``lever`` (m) from the origin, ``lever s_o`` (the position criterion's
      variance): the moment arm errs by ``dr``, the moment by ``dr x f``.
    """
    n = force.shape[0]
    s_f = 0.0 if noise.force_n is None else noise.force_n
    s_m = 0.0 if noise.moment_nm is None else noise.moment_nm
    s_o = noise.orientation_rad
    s_r = float(np.hypot(noise.position_m, lever * s_o))
    out = np.zeros((n, 6, 12))
    eye = np.eye(3)
    out[:, :3, :3] = s_f * eye
    out[:, 3:, 3:6] = s_m * eye
    sf = skew(force)
    out[:, :3, 6:9] = -s_o * sf
    out[:, 3:, 6:9] = -s_o * skew(moment)
    out[:, 3:, 9:12] = s_r * sf
    return out


def wrench_thresholds_from_moments(moments: FloatArray, rate: float = AUTO_FALSE_REJECTION,
                                   ) -> tuple[FloatArray, FloatArray]:
    """Per-sample force (N) and moment (N m) thresholds ``(n,)`` each from the error
    covariances' traces ``moments`` ``(n, 4)`` (``WrenchCriteria.noise_moments``): the
    squared error is ``sum_j w_j chi2(1)`` with ``w_j`` the covariance's eigenvalues,
    approximated by ``c chi2(nu)`` (Satterthwaite: ``c = tr C^2 / tr C``,
    ``nu = (tr C)^2 / tr C^2``, exact when the nonzero eigenvalues are equal; ``nu`` is
    the residual's dimension, 3 less the reaction's and the friction's there), and the
    threshold is its ``1 - rate`` quantile. A dimension the reaction takes entirely
    (a ball joint's force) gets 0."""
    out = []
    for tr, tr2 in ((moments[:, 0], moments[:, 1]), (moments[:, 2], moments[:, 3])):
        live = (tr > 0.0) & (tr2 > 0.0)
        safe_tr = np.where(live, tr, 1.0)
        safe_tr2 = np.where(live, tr2, 1.0)
        scale = safe_tr2 / safe_tr
        dof = np.clip(safe_tr**2 / safe_tr2, 1e-3, 3.0)
        out.append(np.where(live, np.sqrt(scale * chi2_quantile(dof, rate)), 0.0))
    return out[0], out[1]


#: Relative rounding floor of the derived force and moment thresholds: a residual
#: dimension the reaction takes entirely is zero to rounding, not exactly.
_ROUNDING = 1e-9


def rounding_floor(force: FloatArray, moment: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The force (N) and moment (N m) floors ``(n,)``: the rounding of the sample's force
    and moment magnitudes."""
    return (_ROUNDING * np.linalg.norm(force, axis=1),
            _ROUNDING * np.linalg.norm(moment, axis=1))


@dataclass(frozen=True)
class QuietNoise:
    """The object wrench's white noise (per axis) from the sensors' quiet periods: the
    sensed part ``force_n`` (N) and ``moment_nm`` (N m), the orientation noise's gains
    ``force_per_rad`` (N/rad) and ``moment_per_rad`` (N m/rad) that :meth:`at` adds in
    quadrature, and the idle third differences per sensor it came from."""

    force_n: float
    moment_nm: float
    force_per_rad: float
    moment_per_rad: float
    n_idle: tuple[int, ...]

    def at(self, orientation_rad: float) -> tuple[float, float]:
        """Force (N) and moment (N m) noise per axis at the orientation noise (rad)."""
        return (float(np.hypot(self.force_n, self.force_per_rad * orientation_rad)),
                float(np.hypot(self.moment_nm, self.moment_per_rad * orientation_rad)))


def _idle_d3(values: FloatArray, idle: BoolArray) -> FloatArray:
    """Third differences ``(m, c)`` of ``values`` ``(n, c)`` whose four samples are idle."""
    d3 = np.diff(values, 3, axis=0)
    ok = idle[:-3] & idle[1:-2] & idle[2:-1] & idle[3:]
    out: FloatArray = d3[ok]
    return out


def quiet_wrench_noise(samples: Samples, idle: BoolArray) -> QuietNoise | None:
    """The object wrench's white noise from each sensor's idle samples ``idle`` ``(k, n)``
    (:class:`~cgi_infer.core.sensor_bias.SensorBias`), None when a sensor has fewer than
    :data:`MIN_SAMPLES` idle third differences (no quiet period) or the samples carry no
    sensor readings.

    Per sensor, the white noise of its force ``s_f`` and torque ``s_t`` (own axes, third
    differences within idle runs), transferred to the object origin and summed over the
    sensors (independent): per axis ``s_F^2 = sum (s_f^2 + (2/3) s_o^2 |f|^2)`` and
    ``s_N^2 = sum (s_t^2 + (2/3) |d|^2 s_f^2 + (2/3) s_o^2 |tau_o|^2)``, with ``d`` the
    sensor's lever to the object origin, ``f`` its force (the tongs' pinch, which cancels
    in the sum, is turned by each arm's own orientation noise ``s_o``), ``tau_o`` its
    moment about the object origin (medians over the recording, from at most about
    20 000 samples; ``2/3`` the share of a cross product's variance per axis); ``s_o``
    is the segment's (:meth:`QuietNoise.at`)."""
    sensors = samples.sensors
    if sensors is None or idle.shape[0] != len(sensors.names):
        return None
    var_f = var_n = gain_f = gain_n = 0.0
    counts = []
    every = slice(None, None, max(1, len(samples) // 20_000))
    for k in range(len(sensors.names)):
        d3 = _idle_d3(sensors.wrench[k], idle[k])
        counts.append(int(d3.shape[0]))
        if d3.shape[0] < MIN_SAMPLES:
            return None
        s_f = _robust_sd_d3(d3[:, :3])
        s_t = _robust_sd_d3(d3[:, 3:])
        rot = sensors.rotation[k, every]
        f_w = np.einsum("nij,nj->ni", rot, sensors.wrench[k, every, :3])
        lever = sensors.origin[k, every] - samples.position[every]
        tau_o = (np.einsum("nij,nj->ni", rot, sensors.wrench[k, every, 3:])
                 + np.cross(lever, f_w))
        d2 = float(np.median(np.sum(lever**2, axis=1)))
        var_f += s_f**2
        var_n += s_t**2 + (2.0 / 3.0) * d2 * s_f**2
        gain_f += (2.0 / 3.0) * float(np.median(np.sum(f_w**2, axis=1)))
        gain_n += (2.0 / 3.0) * float(np.median(np.sum(tau_o**2, axis=1)))
    return QuietNoise(force_n=float(np.sqrt(var_f)), moment_nm=float(np.sqrt(var_n)),
                      force_per_rad=float(np.sqrt(gain_f)),
                      moment_per_rad=float(np.sqrt(gain_n)), n_idle=tuple(counts))


def with_wrench_noise(noise: NoiseLevels, quiet: QuietNoise | None) -> NoiseLevels:
    """``noise`` with the force and moment noise of ``quiet`` at its orientation noise
    (None: no wrench noise, the config's force and moment thresholds apply)."""
    from dataclasses import replace

    if quiet is None:
        return replace(noise, force_n=None, moment_nm=None, wrench_source="none")
    force, moment = quiet.at(noise.orientation_rad)
    return replace(noise, force_n=force, moment_nm=moment, wrench_source="quiet_periods")
