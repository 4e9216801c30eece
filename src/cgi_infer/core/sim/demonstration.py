"""Synthetic multi-interaction demonstrations: object, tool bodies and F/T sensor streams.

A demonstration chains constrained interactions (each a :func:`simulate_segment`) with
the periods between them:

* ``instrumented_tongs``: idle (tongs open, object at rest, the sensors read only noise
  and an optional bias) -> grasp -> interaction -> release -> idle -> free-space
  carry to the next mechanism (the tongs carry the weight, plus the inertia) -> idle ->
  next interaction ... The two arms are tracked separately; while grasping each holds the
  object rigidly at a grip point (arm pose = object pose o grip transform) and while idle
  it opens smoothly. The total object wrench is shared between the arms with a smooth
  time-varying share plus an internal pinch along the line between the grip points
  (equal and opposite, so it cancels in the sum).
* ``constraint_sabre``: a rigid tool with one sensor on the object itself (``body:
  object``); free-space motion between interactions, the sensor always carries the
  weight of the object distal to it. Its message has ``wrench_sign -1`` (the wrench the
  object applies to the sensor).

One object (mass m, centre of mass c) is used throughout: the wrench of each interaction
is rebuilt as ``carried + friction - gravity`` from the segment simulator's parts with the
demonstration's own m and c. Free-space transit is minimum jerk in position with slerp
in orientation (about a fixed body axis) from the end pose of one interaction to the
start pose of the next, so poses are continuous and the object starts and ends at rest.
Free-space wrench: ``f = m (a_c - g)``, ``n = (A c) x f + I alpha`` (I = m k^2 isotropic).

Options of :func:`simulate_demonstration`, all off by default (the default output is that
of the original simulator, bit for bit), for the situations of real recording sessions:

* ``free_arms`` (tongs): while open, each arm leaves the object (minimum jerk) for a
  random pose 10-20 cm from its grip point, turns by 30-90 deg, wanders, and returns to
  its grip pose by the end of the idle period;
* ``sensor_bias_axis`` / ``sensor_drift_n_per_min``: untared per-axis sensor bias and a
  linear drift of it;
* ``carry=False`` (tongs): no free-space carry, the object rests where an interaction left
  it and the next one starts there;
* ``inertia``: ``m a_c`` and its moment plus ``I alpha`` in the interaction wrench too;
* ``dropout_rate_hz``: mocap frames lost in every pose stream (``pose_keep``; the writers
  in ``io.demonstrations`` leave them out).

:func:`simulate_session` chains many interactions with all of these into a long session.

Conventions (docs/format.md, Conventions): pose (r, q), q stored x, y, z, w, ``A(q)`` body ->
world; world-frame angular velocity; int64 ns stamps; the object wrench is applied TO
the object BY the tool about its body origin in world axes. Sensor messages are in the
sensor frame, moment about the sensor origin, sign per ``wrench_sign``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from cgi_infer.core.arrays import BoolArray, FloatArray, IntArray
from cgi_infer.core.constraint_types import PAPER_CONSTRAINT_TYPES
from cgi_infer.core.errors import CoreError
from cgi_infer.core.rotations import (
    conjugate_quats_xyzw,
    continuous_quats_xyzw,
    matrices_from_quats_xyzw,
    multiply_quats_xyzw,
    normalize_quats_xyzw,
    quats_xyzw_from_rotvecs,
    rotvecs_from_quats_xyzw,
    slerp_quats_xyzw,
)
from cgi_infer.core.samples import Samples
from cgi_infer.core.sim.segments import (
    CONSTRAINT_TYPES,
    NoiseModel,
    SimulationOptions,
    simulate_segment,
)
from cgi_infer.core.thresholds import PAPER_THRESHOLDS

__all__ = [
    "OBJECT_POSE_TOPICS",
    "SABRE_SENSORS",
    "TONGS_SENSORS",
    "TOOLS",
    "SensorSetup",
    "SimulatedDemonstration",
    "SimulatedSensor",
    "TruthSegment",
    "simulate_demonstration",
    "simulate_session",
]

TOOLS: tuple[str, ...] = ("instrumented_tongs", "constraint_sabre")

# Tool geometry (the shipped configs use the same numbers).
_GRIP_HALF_WIDTH_M = 0.03  # grip points at +-y of the object frame
_OPEN_SHIFT_M = 0.025  # each arm moves this far outward when open
_OPEN_ANGLE_RAD = np.deg2rad(12.0)  # and turns this far about the object x axis
_OPEN_RAMP_S = 0.25  # opening / closing time at the ends of an idle period
_GYRATION_M = 0.04  # radius of gyration of the object (isotropic inertia)
_COM_OFFSET_M = 0.04
_FT_CUTOFF_HZ = 30.0  # the low-pass after which F/T noise equals the NoiseModel s.d.
# Free arms (free_arms=True): excursion while the tongs are open.
_ARM_AWAY_M = (0.10, 0.20)  # distance of the away pose from the grip point
_ARM_TURN_RAD = (float(np.deg2rad(30.0)), float(np.deg2rad(90.0)))  # turn while away
_ARM_RAMP_S = 0.6  # longest leave / return time
_ARM_RAMP_FRACTION = 0.4  # ... and at most this fraction of the idle period each
_ARM_SPEED_MPS = 1.0  # peak speed of a ramp (longer excursions are scaled down)
_ARM_SPIN_RADPS = 6.0  # peak angular speed of a ramp
_ARM_WANDER_FREQ_HZ = (0.2, 1.0)
# simulate_session period ranges (s).
_SESSION_INTERACTION_S = (1.5, 4.0)
_SESSION_RELEASE_S = (0.5, 3.0)
_SESSION_LEAD_S = (1.0, 2.0)


@dataclass(frozen=True)
class SensorSetup:
    """A sensor's static description (a config's ``sensors`` entry, docs/format.md)."""

    name: str
    wrench_topic: str
    body: str
    body_pose_topic: str | None
    mount_translation: FloatArray
    mount_quat_xyzw: FloatArray
    wrench_sign: int


TONGS_SENSORS: tuple[SensorSetup, ...] = (
    SensorSetup("left", "/ft/left/wrench", "tongs_left", "/mocap/tongs_left/pose",
                np.array([0.0, 0.02, 0.15]), np.array([0.0, 0.0, 0.0, 1.0]), 1),
    SensorSetup("right", "/ft/right/wrench", "tongs_right", "/mocap/tongs_right/pose",
                np.array([0.0, -0.02, 0.15]), np.array([1.0, 0.0, 0.0, 0.0]), 1),
)
SABRE_SENSORS: tuple[SensorSetup, ...] = (
    SensorSetup("sabre", "/ft/sabre/wrench", "object", None,
                np.array([0.0, 0.0, 0.05]), np.array([0.0, 0.0, 0.0, 1.0]), -1),
)
OBJECT_POSE_TOPICS: dict[str, str] = {
    "instrumented_tongs": "/mocap/object/pose",
    "constraint_sabre": "/mocap/sabre/pose",
}


@dataclass(frozen=True)
class SimulatedSensor(SensorSetup):
    """One force/torque sensor stream of a demonstration: its :class:`SensorSetup` plus

    Attributes:
        t_ns: ``(m,)`` int64 stamps at the F/T rate.
        force: ``(m, 3)`` message force in the sensor frame (N).
        torque: ``(m, 3)`` message torque in the sensor frame about the sensor origin (N m).
        bias_force, bias_torque: ``(3,)`` the constant (untared) bias in the message, sensor
            frame (N, N m), zeros when unbiased.
        drift_force, drift_torque: ``(3,)`` the linear drift of that bias, sensor frame
            (N/s, N m/s): the message bias at stamp ``t`` is
            ``bias + drift * (t - t_ns[0]) * 1e-9``.

    ``body`` is ``"object"`` or the tracked body the sensor is mounted on (e.g.
    ``"tongs_left"``), ``body_pose_topic`` None for ``body == "object"``; ``wrench_sign``
    +1: message = wrench the sensor applies to the object, -1: the reverse.
    """

    t_ns: IntArray
    force: FloatArray
    torque: FloatArray
    bias_force: FloatArray = field(default_factory=lambda: np.zeros(3))
    bias_torque: FloatArray = field(default_factory=lambda: np.zeros(3))
    drift_force: FloatArray = field(default_factory=lambda: np.zeros(3))
    drift_torque: FloatArray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class TruthSegment:
    """A constrained interaction of a demonstration (a truth-file entry, docs/format.md).

    Attributes:
        start_ns: stamp of its first mocap sample.
        end_ns: stamp of its last mocap sample.
        constraint: constraint type.
        params: the report's parameters (docs/format.md).
        start_index, end_index: ``[start, end)`` into the demonstration's mocap samples.
    """

    start_ns: int
    end_ns: int
    constraint: str
    params: dict[str, list[float] | float]
    start_index: int = 0
    end_index: int = 0


@dataclass(frozen=True)
class SimulatedDemonstration:
    """A whole synthetic recording: mocap of object and tool bodies, F/T streams, truth.

    Attributes:
        tool: ``"instrumented_tongs"`` or ``"constraint_sabre"``.
        t_ns: ``(n,)`` int64 mocap stamps (all bodies share them).
        object_pose_topic: the object's pose topic.
        object_position: ``(n, 3)`` noisy mocap positions of the object (m).
        object_quat_xyzw: ``(n, 4)`` noisy mocap orientations of the object.
        bodies: tracked tool bodies: name -> (pose topic, t_ns (n,), position (n, 3),
            quat_xyzw (n, 4)), noisy (the tongs arms; empty for the sabre).
        sensors: the F/T streams.
        truth: noise-free object samples with the total applied object wrench.
        segments: the constrained interactions in time order.
        mass_kg: the object's mass; com_body: ``(3,)`` its centre of mass (m).
        pinch: ``(n,)`` internal pinch force of the tongs (N), zeros for the sabre.
        pose_keep: ``(n,)`` bool, False where the mocap lost the frame (a dropout of every
            pose stream: object and tool bodies alike). The fields above stay on the full
            time base; writers drop those frames (``io.demonstrations``). Default (and
            when given empty): all True.
    """

    tool: str
    t_ns: IntArray
    object_pose_topic: str
    object_position: FloatArray
    object_quat_xyzw: FloatArray
    bodies: dict[str, tuple[str, IntArray, FloatArray, FloatArray]]
    sensors: tuple[SimulatedSensor, ...]
    truth: Samples
    segments: tuple[TruthSegment, ...]
    mass_kg: float = 0.0
    com_body: FloatArray = field(default_factory=lambda: np.zeros(3))
    pinch: FloatArray = field(default_factory=lambda: np.zeros(0))
    pose_keep: BoolArray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def __post_init__(self) -> None:
        n = self.t_ns.shape[0]
        keep = np.asarray(self.pose_keep, dtype=bool)
        if keep.size == 0:
            keep = np.ones(n, dtype=bool)
        if keep.shape != (n,):
            raise CoreError(f"pose_keep has shape {keep.shape}, expected ({n},)")
        object.__setattr__(self, "pose_keep", keep)

    def config_dict(self) -> dict[str, Any]:
        """The tool config describing this setup (docs/format.md; plain YAML types)."""
        sensors = [
            {
                "name": s.name,
                "wrench_topic": s.wrench_topic,
                "body_pose_topic": "object" if s.body == "object" else s.body_pose_topic,
                "mount": {
                    "translation": [float(x) for x in s.mount_translation],
                    "rotation": [float(x) for x in s.mount_quat_xyzw],
                },
                "wrench_sign": int(s.wrench_sign),
            }
            for s in self.sensors
        ]
        thresholds = {
            name: {"position": th.position, "force": th.force, "moment": th.moment}
            for name, th in PAPER_THRESHOLDS.items()
        }
        return {
            "tool": self.tool,
            "object_pose_topic": self.object_pose_topic,
            "sensors": sensors,
            "thresholds": thresholds,
        }

    def truth_entry(self, file: str, config: str) -> dict[str, Any]:
        """This demonstration's truth-file entry (docs/format.md; times in float s)."""
        return {
            "file": file,
            "config": config,
            "tool": self.tool,
            "segments": [
                {"start": s.start_ns * 1e-9, "end": s.end_ns * 1e-9, "type": s.constraint,
                 "params": s.params}
                for s in self.segments
            ],
        }


# ---------------------------------------------------------------------------------------
# pieces of the timeline


@dataclass
class _Piece:
    """``(k, ...)`` noise-free object kinematics and wrench of one period."""

    kind: str  # "idle", "transit" (a carry between interactions) or the constraint type
    position: FloatArray
    quat_xyzw: FloatArray
    velocity: FloatArray
    angular_velocity: FloatArray
    force: FloatArray
    moment: FloatArray
    params: dict[str, list[float] | float] = field(default_factory=dict)


def _n_samples(duration_s: float, rate_hz: float) -> int:
    return max(3, round(duration_s * rate_hz))


def _weight_support(quat_xyzw: FloatArray, mass: float, com_body: FloatArray,
                    gravity: FloatArray, accel_com: FloatArray | None = None,
                    ang_acc: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Tool wrench carrying the free object: ``f = m (a_c - g)``, ``n = (A c) x f + I alpha``."""
    n = quat_xyzw.shape[0]
    com_world = np.einsum("nij,j->ni", matrices_from_quats_xyzw(quat_xyzw), com_body)
    acc = np.zeros((n, 3)) if accel_com is None else accel_com
    force = mass * (acc - gravity[None, :])
    moment = np.cross(com_world, force)
    if ang_acc is not None:
        moment = moment + mass * _GYRATION_M**2 * ang_acc
    return force, moment


def _idle(n: int, r: FloatArray, q: FloatArray) -> _Piece:
    z = np.zeros((n, 3))
    return _Piece("idle", np.tile(r, (n, 1)), np.tile(q, (n, 1)), z, z.copy(), z.copy(),
                  z.copy())


def _free(n: int, rate_hz: float, r0: FloatArray, q0: FloatArray, r1: FloatArray,
          q1: FloatArray, mass: float, com_body: FloatArray,
          gravity: FloatArray) -> _Piece:
    """Minimum-jerk transit (r0, q0) -> (r1, q1) over n samples, with its carry wrench."""
    duration = (n - 1) / rate_hz
    tau = np.arange(n) / (n - 1)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / duration
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / duration**2
    dr = r1 - r0
    position = r0[None, :] + s[:, None] * dr[None, :]
    velocity = ds[:, None] * dr[None, :]
    accel = dds[:, None] * dr[None, :]
    q1c = q1 if float(np.dot(q0, q1)) >= 0.0 else -q1
    quat = slerp_quats_xyzw(np.tile(q0, (n, 1)), np.tile(q1c, (n, 1)), s)
    quat[0], quat[-1] = q0, q1c
    phi_body = rotvecs_from_quats_xyzw(multiply_quats_xyzw(conjugate_quats_xyzw(q0), q1c))
    axis_world = matrices_from_quats_xyzw(q0) @ phi_body  # fixed in the world too
    omega = ds[:, None] * axis_world[None, :]
    alpha = dds[:, None] * axis_world[None, :]
    com_world = np.einsum("nij,j->ni", matrices_from_quats_xyzw(quat), com_body)
    acc_com = accel + np.cross(alpha, com_world) + np.cross(omega, np.cross(omega, com_world))
    force, moment = _weight_support(quat, mass, com_body, gravity, acc_com, alpha)
    # "transit", not "free": a carry between interactions is no interaction of the free
    # (null) model's type and gets no truth segment.
    return _Piece("transit", position, quat, velocity, omega, force, moment)


def _next_pose(rng: np.random.Generator, r: FloatArray, q: FloatArray) -> tuple[FloatArray,
                                                                              FloatArray]:
    """A start pose for the next mechanism: 0.2-0.4 m away, turned by up to 40 degrees."""
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    r1 = r + rng.uniform(0.2, 0.4) * d
    norm = float(np.linalg.norm(r1))
    if norm > 1.0:  # stay in a ~1 m workspace around the origin
        r1 = r1 * (0.8 / norm)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    dq = quats_xyzw_from_rotvecs(rng.uniform(0.1, np.deg2rad(40.0)) * axis)
    q1 = normalize_quats_xyzw(multiply_quats_xyzw(dq, q))
    return r1, q1


def _interaction(constraint: str, n: int, rng: np.random.Generator, opt: SimulationOptions,
                 r: FloatArray, q: FloatArray, mass: float, com_body: FloatArray,
                 gravity: FloatArray) -> _Piece:
    """One constrained segment starting at (r, q); its wrench rebuilt with this object."""
    seg_opt = replace(opt, duration_s=n / opt.rate_hz, noise=NoiseModel.none(),
                      mass_range_kg=(mass, mass))
    seg = simulate_segment(constraint, rng, seg_opt, start_pose=(r, q))
    tr = seg.truth
    if len(tr) != n:
        raise CoreError(f"segment simulator returned {len(tr)} samples, expected {n}")
    fr_f = np.zeros((n, 3)) if seg.friction_force is None else seg.friction_force
    fr_m = np.zeros((n, 3)) if seg.friction_moment is None else seg.friction_moment
    w_f, w_m = _weight_support(tr.quat_xyzw, mass, com_body, gravity)
    return _Piece(constraint, tr.position, tr.quat_xyzw, tr.velocity, tr.angular_velocity,
                  seg.carried_force + fr_f + w_f, seg.carried_moment + fr_m + w_m,
                  dict(seg.params))


def _smooth_profile(rng: np.random.Generator, t_s: FloatArray, lo: float, hi: float) -> FloatArray:
    """``(n,)`` smooth random signal in [lo, hi] (two slow sinusoids)."""
    f = rng.uniform(0.05, 0.4, size=2)
    phi = rng.uniform(0.0, 2.0 * np.pi, size=2)
    a = rng.uniform(0.3, 1.0, size=2)
    s = np.sin(2 * np.pi * f[None, :] * t_s[:, None] + phi[None, :]) @ a / a.sum()
    out: FloatArray = lo + (hi - lo) * 0.5 * (1.0 + s)
    return out


def _noisy_poses(rng: np.random.Generator, position: FloatArray, quat: FloatArray,
                 noise: NoiseModel) -> tuple[FloatArray, FloatArray]:
    n = position.shape[0]
    pos = position + noise.position_m * rng.normal(size=(n, 3))
    dq = quats_xyzw_from_rotvecs(noise.orientation_rad * rng.normal(size=(n, 3)))
    q = continuous_quats_xyzw(normalize_quats_xyzw(multiply_quats_xyzw(dq, quat)))
    return pos, q


def _interp_rows(t_src: IntArray, values: FloatArray, t_dst: IntArray) -> FloatArray:
    """Linear interpolation of ``(n, k)`` rows at stamps ``t_dst`` (clamped at the ends)."""
    idx = np.clip(np.searchsorted(t_src, t_dst, side="right") - 1, 0, t_src.shape[0] - 2)
    span = (t_src[idx + 1] - t_src[idx]).astype(np.float64)
    frac = np.clip((t_dst - t_src[idx]).astype(np.float64) / span, 0.0, 1.0)
    out: FloatArray = values[idx] + frac[:, None] * (values[idx + 1] - values[idx])
    return out


def _interp_quats(t_src: IntArray, quat: FloatArray, t_dst: IntArray) -> FloatArray:
    idx = np.clip(np.searchsorted(t_src, t_dst, side="right") - 1, 0, t_src.shape[0] - 2)
    span = (t_src[idx + 1] - t_src[idx]).astype(np.float64)
    frac = np.clip((t_dst - t_src[idx]).astype(np.float64) / span, 0.0, 1.0)
    return slerp_quats_xyzw(quat[idx], quat[idx + 1], frac)


def _sensor_stream(setup: SensorSetup, t_ns: IntArray, body_pos: FloatArray,
                   body_quat: FloatArray, force_w: FloatArray, point_w: FloatArray,
                   couple_w: FloatArray, t_ft: IntArray, rng: np.random.Generator,
                   noise: NoiseModel, ft_rate_hz: float, bias_n: float,
                   bias_axis: tuple[float, float] | None = None,
                   drift_n_per_min: float = 0.0) -> SimulatedSensor:
    """The message stream of one sensor from its body's noise-free pose and the wrench
    (force ``force_w`` applied at ``point_w`` plus ``couple_w``, world) it applies to the
    object, all at the mocap stamps; interpolated to the F/T stamps.

    On top: white noise, a constant bias (``bias_n`` in a random direction and/or
    per-axis uniform in +-``bias_axis`` = (N, N m)) and a linear drift of
    ``drift_n_per_min`` N/min (torque 0.01 m times it), random directions, sensor frame.
    Random numbers for the bias_axis / drift terms are only drawn when they are on."""
    a_body = matrices_from_quats_xyzw(body_quat)
    origin = body_pos + np.einsum("nij,j->ni", a_body, setup.mount_translation)
    sensor_quat = continuous_quats_xyzw(
        multiply_quats_xyzw(body_quat, np.broadcast_to(setup.mount_quat_xyzw, body_quat.shape)))
    moment_about_sensor = couple_w + np.cross(point_w - origin, force_w)
    f_i = _interp_rows(t_ns, force_w, t_ft)
    n_i = _interp_rows(t_ns, moment_about_sensor, t_ft)
    a_s = matrices_from_quats_xyzw(_interp_quats(t_ns, sensor_quat, t_ft))
    f_s = setup.wrench_sign * np.einsum("nji,nj->ni", a_s, f_i)
    n_s = setup.wrench_sign * np.einsum("nji,nj->ni", a_s, n_i)
    m = t_ft.shape[0]
    scale = np.sqrt(ft_rate_hz / (2.0 * _FT_CUTOFF_HZ))
    f_s = f_s + scale * noise.force_n * rng.normal(size=(m, 3))
    n_s = n_s + scale * noise.moment_nm * rng.normal(size=(m, 3))
    bias_f, bias_t = np.zeros(3), np.zeros(3)
    drift_f, drift_t = np.zeros(3), np.zeros(3)
    if bias_n > 0.0:
        bias_dir = rng.normal(size=(2, 3))
        bias_f = bias_n * bias_dir[0] / np.linalg.norm(bias_dir[0])
        bias_t = 0.01 * bias_n * bias_dir[1] / np.linalg.norm(bias_dir[1])
        f_s = f_s + bias_f
        n_s = n_s + bias_t
    if bias_axis is not None:
        axis_f = bias_axis[0] * rng.uniform(-1.0, 1.0, size=3)
        axis_t = bias_axis[1] * rng.uniform(-1.0, 1.0, size=3)
        f_s, n_s = f_s + axis_f, n_s + axis_t
        bias_f, bias_t = bias_f + axis_f, bias_t + axis_t
    if drift_n_per_min > 0.0:
        drift_dir = rng.normal(size=(2, 3))
        drift_dir /= np.linalg.norm(drift_dir, axis=1, keepdims=True)
        drift_f = (drift_n_per_min / 60.0) * drift_dir[0]
        drift_t = (0.01 * drift_n_per_min / 60.0) * drift_dir[1]
        elapsed = (t_ft - t_ft[0]).astype(np.float64) * 1e-9
        f_s = f_s + elapsed[:, None] * drift_f[None, :]
        n_s = n_s + elapsed[:, None] * drift_t[None, :]
    return SimulatedSensor(setup.name, setup.wrench_topic, setup.body, setup.body_pose_topic,
                           setup.mount_translation.copy(), setup.mount_quat_xyzw.copy(),
                           setup.wrench_sign, t_ft, f_s, n_s, bias_f, bias_t, drift_f,
                           drift_t)


# ---------------------------------------------------------------------------------------
# free arms, dropouts, session durations


def _min_jerk(x: FloatArray) -> FloatArray:
    """The minimum-jerk profile ``10 x^3 - 15 x^4 + 6 x^5`` of ``x`` in [0, 1]."""
    out: FloatArray = x**3 * (10.0 - 15.0 * x + 6.0 * x**2)
    return out


def _unit_rows(v: FloatArray) -> FloatArray:
    out: FloatArray = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return out


def _wander(rng: np.random.Generator, t_s: FloatArray, k: int) -> FloatArray:
    """``(n, k)`` smooth zero-mean random signals in [-1, 1] (two sinusoids each)."""
    f = rng.uniform(*_ARM_WANDER_FREQ_HZ, size=(k, 2))
    phi = rng.uniform(0.0, 2.0 * np.pi, size=(k, 2))
    a = rng.uniform(0.3, 1.0, size=(k, 2))
    arg = 2.0 * np.pi * f[None, :, :] * t_s[:, None, None] + phi[None, :, :]
    out: FloatArray = np.einsum("nki,ki->nk", np.sin(arg), a) / a.sum(axis=1)[None, :]
    return out


def _arm_excursion(rng: np.random.Generator, k: int, rate_hz: float,
                   outward: FloatArray) -> tuple[FloatArray, FloatArray]:
    """A free arm's excursion over an idle period of ``k`` samples, relative to its grip pose.

    Returns ``offset (k, 3)`` (m, world) and ``rotvec (k, 3)`` (rad, world): the arm is at
    ``grip + offset`` turned by ``exp(rotvec)`` (left-multiplied). Both are exactly zero at
    the first and last sample: a minimum-jerk ramp of ``min(0.6 s, 0.4 T)`` leaves towards a
    pose 10-20 cm away (in the half space of ``outward``) turned by 30-90 deg about a random
    axis, a smooth wander (10 % of the distance, 20 % of the angle) rides on top, and a
    mirrored ramp returns. The distance and angle are scaled down so the ramps' peak speeds
    stay below 1 m/s and 6 rad/s (short idle periods get smaller excursions).
    """
    tt = np.arange(k, dtype=np.float64) / rate_hz
    duration = float(tt[-1])
    ramp = max(1e-9, min(_ARM_RAMP_S, _ARM_RAMP_FRACTION * duration))
    env = _min_jerk(np.clip(np.minimum(tt, duration - tt) / ramp, 0.0, 1.0))
    env[0] = env[-1] = 0.0
    away = rng.normal(size=3)
    away /= np.linalg.norm(away)
    if float(np.dot(away, outward)) < 0.0:
        away = -away
    dist = min(float(rng.uniform(*_ARM_AWAY_M)), _ARM_SPEED_MPS * ramp / 1.875)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = min(float(rng.uniform(*_ARM_TURN_RAD)), _ARM_SPIN_RADPS * ramp / 1.875)
    w = _wander(rng, tt, 6)
    offset = env[:, None] * (dist * away[None, :] + 0.1 * dist * w[:, :3])
    rotvec = env[:, None] * (angle * axis[None, :] + 0.2 * angle * w[:, 3:])
    return offset, rotvec


def _dropout_mask(rng: np.random.Generator, n: int, rate_hz: float, dropout_rate_hz: float,
                  dropout_max_s: float) -> BoolArray:
    """``(n,)`` bool keep-mask of mocap frames under random dropouts.

    Poisson dropouts (``dropout_rate_hz`` per second of recording, uniform in time) each
    lose 1 to ``floor(dropout_max_s * rate_hz)`` (at least 1) consecutive frames; where
    dropouts overlap, frames are kept so that no run of lost frames is longer than that.
    The first and last frames are always kept. No random numbers are drawn at rate 0.
    """
    keep = np.ones(n, dtype=bool)
    if dropout_rate_hz <= 0.0 or n < 3:
        return keep
    max_frames = max(1, int(np.floor(dropout_max_s * rate_hz + 1e-9)))
    count = int(rng.poisson(dropout_rate_hz * (n - 1) / rate_hz))
    starts = rng.integers(1, n - 1, size=count)
    stops = np.minimum(starts + rng.integers(1, max_frames + 1, size=count), n - 1)
    delta = np.zeros(n + 1, dtype=np.int64)
    np.add.at(delta, starts, 1)
    np.add.at(delta, stops, -1)
    lost = np.cumsum(delta[:n]) > 0
    # split runs longer than max_frames: keep every (max_frames + 1)-th frame of a run
    idx = np.arange(n)
    run_start = np.maximum.accumulate(np.where(lost & ~np.concatenate(([False], lost[:-1])),
                                               idx, 0))
    lost &= (idx - run_start) % (max_frames + 1) != max_frames
    lost[0] = lost[-1] = False
    out: BoolArray = ~lost
    return out


def _fit_durations(draws: FloatArray, lo: FloatArray, hi: FloatArray,
                   total: float) -> FloatArray:
    """Durations ``(k,)`` summing to ``total``: each draw is moved towards its upper (or
    lower) bound by the same fraction of its room, so all stay in ``[lo, hi]``; when
    ``total`` is out of ``[sum lo, sum hi]`` the bounds themselves are scaled."""
    s = float(draws.sum())
    if total >= s:
        if total >= float(hi.sum()):
            out: FloatArray = hi * (total / float(hi.sum()))
            return out
        room = float((hi - draws).sum())
        lam = (total - s) / room if room > 0.0 else 0.0
        out = draws + lam * (hi - draws)
        return out
    if total <= float(lo.sum()):
        out = lo * (total / float(lo.sum()))
        return out
    room = float((draws - lo).sum())
    lam = (s - total) / room if room > 0.0 else 0.0
    out = draws - lam * (draws - lo)
    return out


def _session_order(rng: np.random.Generator, types: Sequence[str], n: int) -> list[str]:
    """``n`` constraint types: consecutive random permutations of ``types`` (each cycle
    covers all), no type twice in a row across a cycle boundary when avoidable."""
    order: list[str] = []
    while len(order) < n:
        cycle = [types[i] for i in rng.permutation(len(types))]
        if order and len(cycle) > 1 and cycle[0] == order[-1]:
            cycle[0], cycle[-1] = cycle[-1], cycle[0]
        order.extend(cycle)
    return order[:n]


# ---------------------------------------------------------------------------------------
# public entry points

_DEFAULT_OPTIONS = SimulationOptions()


def simulate_demonstration(
    interactions: Sequence[str],
    rng: np.random.Generator,
    *,
    tool: str = "instrumented_tongs",
    options: SimulationOptions = _DEFAULT_OPTIONS,
    ft_rate_hz: float = 1000.0,
    idle_s: tuple[float, float] = (1.0, 2.0),
    free_space_s: tuple[float, float] = (1.5, 3.0),
    interaction_s: tuple[float, float] = (3.0, 6.0),
    gentle: bool = False,
    sensor_bias_n: float = 0.0,
    sensor_bias_axis: tuple[float, float] | None = None,
    sensor_drift_n_per_min: float = 0.0,
    free_arms: bool = False,
    carry: bool = True,
    inertia: bool = False,
    dropout_rate_hz: float = 0.0,
    dropout_max_s: float = 0.03,
    chain: bool = False,
) -> SimulatedDemonstration:
    """Simulate a demonstration of the given interactions in order (see the module doc).

    With every option from ``sensor_bias_axis`` on at its default the result (and the
    generator's consumption) is that of the original simulator, bit for bit.

    Args:
        interactions: constraint types, one per interaction (at least one).
        rng: the only source of randomness.
        tool: ``"instrumented_tongs"`` or ``"constraint_sabre"``.
        options: mocap rate, start stamp, noise (mocap and, scaled to ``ft_rate_hz``, the
            F/T streams), gravity, mass range and wrench scales of the interactions
            (``duration_s`` is ignored; durations come from the ranges below).
        ft_rate_hz: rate of the F/T streams (interpolated from the mocap time base).
        idle_s, free_space_s, interaction_s: uniform duration ranges (s) of the periods.
        gentle: 1.5 s interactions with small reaction forces (0.3-0.5 N).
        sensor_bias_n: a constant bias of this magnitude (random direction; torque
            bias 0.01 m times it) on every sensor's message, in the sensor frame.
        sensor_bias_axis: ``(force N, torque N m)`` bounds of an untared per-axis bias:
            each sensor gets a constant bias uniform in +-bound on each of its own axes
            (added to the ``sensor_bias_n`` one). None: none.
        sensor_drift_n_per_min: each sensor's force bias drifts linearly at this rate
            (N/min, random direction; torque drift 0.01 m times it, N m/min) from the first
            F/T stamp on.
        free_arms: tongs only: while open (idle) each arm leaves the object (minimum jerk)
            for a pose 10-20 cm from its grip point, turned by 30-90 deg about a random
            axis with some smooth wandering, and is back at its grip pose at the idle
            period's first and last sample (short periods get smaller excursions); the
            sensors then read only bias + drift + noise. False: the arms just open by
            25 mm / 12 deg.
        carry: tongs only: False drops the free-space carry between interactions: after a
            release the object rests (one idle period of ``idle_s``, tongs open) where the
            interaction left it and the next interaction starts from that pose.
        inertia: add the object's inertia to the interaction wrench: ``m a_c`` to the
            force and ``(A c) x m a_c + I alpha`` (``I = m k^2``, k = 4 cm) to the moment,
            ``a_c`` / ``alpha`` from ``np.gradient`` of the noise-free velocity / angular
            velocity over the stamps of each interaction. (Free-space transit always has
            it.)
        dropout_rate_hz: random mocap dropouts per second (Poisson), shared by every pose
            stream (``SimulatedDemonstration.pose_keep``); each loses 1 to
            ``floor(dropout_max_s * rate)`` consecutive frames, never the first or last.
        dropout_max_s: the longest dropout (s).
        chain: the interactions back to back without letting go: no release, idle or
            free-space period between them; each starts at the pose where the previous
            one left the object (pose continuous, at rest), its constraint placed to pass
            through it (:func:`simulate_segment`'s ``start_pose``: a pen tip's fixed point
            at the tip's current position, a hinge through the current pose, ...). The
            truth has one segment per interaction, each starting with the sample after
            the previous one's last. Idle / free-space periods only at the two ends.
    """
    if tool not in TOOLS:
        raise CoreError(f"unknown tool {tool!r}; expected one of {', '.join(TOOLS)}")
    if len(interactions) == 0:
        raise CoreError("a demonstration needs at least one interaction")
    for c in interactions:
        if c not in CONSTRAINT_TYPES:
            raise CoreError(f"unknown constraint type {c!r}")
    rate = options.rate_hz

    def draw(kind: str) -> int:
        if kind == "idle":
            return _n_samples(rng.uniform(*idle_s), rate)
        if kind == "free":
            return _n_samples(rng.uniform(*free_space_s), rate)
        return _n_samples(1.5, rate) if gentle else _n_samples(rng.uniform(*interaction_s),
                                                               rate)

    return _simulate(
        interactions, rng, draw, tool=tool, options=options, ft_rate_hz=ft_rate_hz,
        gentle=gentle, sensor_bias_n=sensor_bias_n, sensor_bias_axis=sensor_bias_axis,
        sensor_drift_n_per_min=sensor_drift_n_per_min, free_arms=free_arms, carry=carry,
        inertia=inertia, dropout_rate_hz=dropout_rate_hz, dropout_max_s=dropout_max_s,
        chain=chain)


def simulate_session(
    rng: np.random.Generator,
    *,
    duration_s: float = 600.0,
    n_interactions: int = 90,
    tool: str = "instrumented_tongs",
    rate_hz: float = 120.0,
    ft_rate_hz: float = 1000.0,
    options: SimulationOptions | None = None,
    types: Sequence[str] = PAPER_CONSTRAINT_TYPES,
    gentle: bool = False,
    sensor_bias_axis: tuple[float, float] | None = (0.04, 0.002),
    sensor_drift_n_per_min: float = 0.03,
    dropout_rate_hz: float = 0.0,
    dropout_max_s: float = 0.03,
) -> SimulatedDemonstration:
    """A long recording session: ``n_interactions`` interactions, about ``duration_s`` long.

    The interactions cycle through ``types`` (default: the paper's six), each cycle in a fresh
    random order. Tongs: lead-in idle (1-2 s), then interactions of 1.5-4 s separated by
    releases (idle, tongs open) of 0.5-3 s, then a lead-out idle (1-2 s); free arms while
    open, no carry (each interaction starts where the previous one left the object), the
    object's inertia in the interaction wrench, untared per-axis sensor bias and a slow
    drift (see :func:`simulate_demonstration` for all of these). Sabre: the same with
    free-space transits (weight and inertia carried) in place of the releases and leads.

    The random durations are fitted to sum to ``duration_s`` (each moved towards its upper
    or lower bound by a common fraction of its room, so they stay in range when the total
    is feasible; otherwise the bounds are scaled). Each interaction spans at least its
    duration in stamps; the recording is ``duration_s`` long up to about one mocap period
    per period.

    Args:
        rng: the only source of randomness.
        duration_s: target length of the recording (s).
        n_interactions: number of interactions (at least one).
        tool: ``"instrumented_tongs"`` or ``"constraint_sabre"``.
        rate_hz: mocap rate (Hz); overrides ``options.rate_hz``.
        ft_rate_hz: F/T rate (Hz).
        options: noise, gravity, mass range, wrench scales, start stamp (default
            :class:`SimulationOptions`).
        types: the constraint types cycled through.
        gentle: small reaction forces (0.3-0.5 N) in every interaction (durations as
            above).
        sensor_bias_axis: per-axis bias bounds ``(N, N m)``, None for none.
        sensor_drift_n_per_min: bias drift (N/min).
        dropout_rate_hz, dropout_max_s: mocap dropouts (see :func:`simulate_demonstration`).
    """
    if tool not in TOOLS:
        raise CoreError(f"unknown tool {tool!r}; expected one of {', '.join(TOOLS)}")
    if n_interactions < 1:
        raise CoreError(f"a session needs at least one interaction, got {n_interactions}")
    if not (np.isfinite(duration_s) and duration_s > 0.0):
        raise CoreError(f"duration_s must be positive, got {duration_s}")
    if len(types) == 0:
        raise CoreError("a session needs at least one constraint type")
    for c in types:
        if c not in CONSTRAINT_TYPES:
            raise CoreError(f"unknown constraint type {c!r}")
    opts = replace(_DEFAULT_OPTIONS if options is None else options, rate_hz=rate_hz)
    if not (np.isfinite(rate_hz) and rate_hz > 0.0):
        raise CoreError(f"rate_hz must be positive, got {rate_hz}")
    tongs = tool == "instrumented_tongs"
    order = _session_order(rng, list(types), n_interactions)
    n_gaps = n_interactions - 1
    lo = np.concatenate([[_SESSION_LEAD_S[0]], np.full(n_interactions, _SESSION_INTERACTION_S[0]),
                         np.full(n_gaps, _SESSION_RELEASE_S[0]), [_SESSION_LEAD_S[0]]])
    hi = np.concatenate([[_SESSION_LEAD_S[1]], np.full(n_interactions, _SESSION_INTERACTION_S[1]),
                         np.full(n_gaps, _SESSION_RELEASE_S[1]), [_SESSION_LEAD_S[1]]])
    dur = _fit_durations(rng.uniform(lo, hi), lo, hi, float(duration_s))
    interaction_n = [int(np.ceil(d * rate_hz - 1e-9)) + 1 for d in dur[1: 1 + n_interactions]]
    gaps = [dur[0], *dur[1 + n_interactions: 1 + n_interactions + n_gaps], dur[-1]]
    gap_n = [_n_samples(float(d), rate_hz) for d in gaps]
    queues = {"interaction": iter(interaction_n), ("idle" if tongs else "free"): iter(gap_n)}

    def take(kind: str) -> int:
        return next(queues[kind])

    return _simulate(
        order, rng, take, tool=tool, options=opts, ft_rate_hz=ft_rate_hz, gentle=gentle,
        sensor_bias_n=0.0, sensor_bias_axis=sensor_bias_axis,
        sensor_drift_n_per_min=sensor_drift_n_per_min, free_arms=tongs, carry=not tongs,
        inertia=True, dropout_rate_hz=dropout_rate_hz, dropout_max_s=dropout_max_s)


def _check_options(ft_rate_hz: float, sensor_bias_n: float,
                   sensor_bias_axis: tuple[float, float] | None, sensor_drift_n_per_min: float,
                   dropout_rate_hz: float, dropout_max_s: float) -> None:
    if not (np.isfinite(ft_rate_hz) and ft_rate_hz > 0.0):
        raise CoreError(f"ft_rate_hz must be positive, got {ft_rate_hz}")
    checks: list[tuple[str, float]] = [("sensor_bias_n", sensor_bias_n),
                                       ("sensor_drift_n_per_min", sensor_drift_n_per_min),
                                       ("dropout_rate_hz", dropout_rate_hz)]
    if sensor_bias_axis is not None:
        if len(sensor_bias_axis) != 2:
            raise CoreError("sensor_bias_axis must be (force N, torque N m)")
        checks += [("sensor_bias_axis", float(b)) for b in sensor_bias_axis]
    for name, value in checks:
        if not (np.isfinite(value) and value >= 0.0):
            raise CoreError(f"{name} must be finite and >= 0, got {value}")
    if not (np.isfinite(dropout_max_s) and dropout_max_s > 0.0):
        raise CoreError(f"dropout_max_s must be positive, got {dropout_max_s}")


def _simulate(
    interactions: Sequence[str],
    rng: np.random.Generator,
    n_samples: Callable[[str], int],
    *,
    tool: str,
    options: SimulationOptions,
    ft_rate_hz: float,
    gentle: bool,
    sensor_bias_n: float,
    sensor_bias_axis: tuple[float, float] | None,
    sensor_drift_n_per_min: float,
    free_arms: bool,
    carry: bool,
    inertia: bool,
    dropout_rate_hz: float,
    dropout_max_s: float,
    chain: bool = False,
) -> SimulatedDemonstration:
    """The simulator behind :func:`simulate_demonstration` and :func:`simulate_session`.

    ``n_samples(kind)`` gives the sample count of the next ``"idle"``, ``"free"`` or
    ``"interaction"`` period, called in timeline order (it may draw from ``rng``).
    ``chain``: no period between the interactions (see :func:`simulate_demonstration`).
    """
    if tool not in TOOLS:
        raise CoreError(f"unknown tool {tool!r}; expected one of {', '.join(TOOLS)}")
    _check_options(ft_rate_hz, sensor_bias_n, sensor_bias_axis, sensor_drift_n_per_min,
                   dropout_rate_hz, dropout_max_s)
    tongs = tool == "instrumented_tongs"
    if not tongs and (free_arms or not carry):
        raise CoreError("free_arms and carry=False need the instrumented_tongs (the sabre "
                        "never lets go of the object)")
    rate = options.rate_hz
    gravity = (np.asarray(options.gravity_vector, dtype=np.float64) if options.gravity
               else np.zeros(3))
    mass = float(rng.uniform(*options.mass_range_kg))
    cd = rng.normal(size=3)
    com_body = _COM_OFFSET_M * rng.uniform(0.2, 1.0) * cd / np.linalg.norm(cd)

    r = rng.normal(size=3)
    r = rng.uniform(0.35, 0.7) * r / np.linalg.norm(r)
    q = normalize_quats_xyzw(rng.normal(size=4))
    pieces: list[_Piece] = []

    def idle() -> None:
        pieces.append(_idle(n_samples("idle"), r, q))

    for k, constraint in enumerate(interactions):
        linked = chain and k > 0  # back to back: it starts where the last one stopped
        if not linked and (not tongs or (k > 0 and carry)):
            r1, q1 = _next_pose(rng, r, q)
            if tongs:
                idle()
            pieces.append(_free(n_samples("free"), rate, r, q, r1, q1, mass, com_body,
                                gravity))
            r, q = r1, pieces[-1].quat_xyzw[-1]
        if tongs and not linked:
            idle()
        if gentle:
            seg_opt = replace(options, reaction_force_n=float(rng.uniform(0.3, 0.5)),
                              reaction_moment_nm=0.01,
                              friction_force_n=min(options.friction_force_n, 0.1),
                              friction_moment_nm=min(options.friction_moment_nm, 0.003))
        else:
            seg_opt = options
        n_int = n_samples("interaction")
        pieces.append(_interaction(constraint, n_int, rng, seg_opt, r, q, mass, com_body,
                                   gravity))
        r, q = pieces[-1].position[-1].copy(), pieces[-1].quat_xyzw[-1].copy()
    if tongs:
        idle()
    else:
        r1, q1 = _next_pose(rng, r, q)
        pieces.append(_free(n_samples("free"), rate, r, q, r1, q1, mass, com_body, gravity))

    sizes = np.array([p.position.shape[0] for p in pieces])
    edges = np.concatenate(([0], np.cumsum(sizes)))
    n = int(edges[-1])
    t_ns = (np.int64(options.start_ns)
            + np.round(np.arange(n) * (1e9 / rate)).astype(np.int64)).astype(np.int64)

    def cat(name: str) -> FloatArray:
        out: FloatArray = np.concatenate([getattr(p, name) for p in pieces], axis=0)
        return out

    position, quat = cat("position"), continuous_quats_xyzw(cat("quat_xyzw"))
    force, moment = cat("force"), cat("moment")
    velocity, angular_velocity = cat("velocity"), cat("angular_velocity")
    t_s = (t_ns - t_ns[0]).astype(np.float64) * 1e-9
    if inertia:
        for i, p in enumerate(pieces):
            if p.kind not in CONSTRAINT_TYPES:
                continue
            sl = slice(int(edges[i]), int(edges[i + 1]))
            acc = np.gradient(velocity[sl], t_s[sl], axis=0)
            alpha = np.gradient(angular_velocity[sl], t_s[sl], axis=0)
            omega = angular_velocity[sl]
            com_w = np.einsum("nij,j->ni", matrices_from_quats_xyzw(quat[sl]), com_body)
            acc_com = acc + np.cross(alpha, com_w) + np.cross(omega, np.cross(omega, com_w))
            f_in = mass * acc_com
            force[sl] += f_in
            moment[sl] += np.cross(com_w, f_in) + mass * _GYRATION_M**2 * alpha
    truth = Samples(t_ns=t_ns, position=position, quat_xyzw=quat, velocity=velocity,
                    angular_velocity=angular_velocity, force=force, moment=moment)
    segments = tuple(
        TruthSegment(int(t_ns[edges[i]]), int(t_ns[edges[i + 1] - 1]), p.kind, p.params,
                     int(edges[i]), int(edges[i + 1]))
        for i, p in enumerate(pieces) if p.kind in CONSTRAINT_TYPES
    )
    noise = options.noise
    obj_pos, obj_quat = _noisy_poses(rng, position, quat, noise)
    n_ft = int(np.floor(float(t_ns[-1] - t_ns[0]) * 1e-9 * ft_rate_hz + 1e-6)) + 1
    t_ft = (np.int64(options.start_ns) + np.round(np.arange(n_ft) * (1e9 / ft_rate_hz))
            .astype(np.int64)).astype(np.int64)
    t_ft = t_ft[t_ft <= t_ns[-1]]
    a_obj = matrices_from_quats_xyzw(quat)
    bias = (sensor_bias_n, sensor_bias_axis, sensor_drift_n_per_min)

    if not tongs:
        (setup,) = SABRE_SENSORS
        sensor = _sensor_stream(setup, t_ns, position, quat, force, position, moment, t_ft,
                                rng, noise, ft_rate_hz, *bias)
        keep = _dropout_mask(rng, n, rate, dropout_rate_hz, dropout_max_s)
        return SimulatedDemonstration(tool, t_ns, OBJECT_POSE_TOPICS[tool], obj_pos, obj_quat,
                                      {}, (sensor,), truth, segments, mass, com_body,
                                      np.zeros(n), keep)

    # Tongs: grasped outside idle; open fraction ramps at the ends of each idle period.
    opened = np.zeros(n)
    for i, p in enumerate(pieces):
        if p.kind != "idle":
            continue
        k = int(sizes[i])
        tt = np.arange(k) / rate
        ramp = max(1e-9, min(_OPEN_RAMP_S, 0.3 * tt[-1]))
        up = np.clip(tt / ramp, 0.0, 1.0)
        down = np.clip((tt[-1] - tt) / ramp, 0.0, 1.0)
        x = np.minimum(up, down)
        opened[edges[i]: edges[i + 1]] = x**3 * (10.0 - 15.0 * x + 6.0 * x**2)
        opened[edges[i]] = opened[edges[i + 1] - 1] = 0.0
    grasped = np.ones(n, dtype=bool)
    for i, p in enumerate(pieces):
        if p.kind == "idle":
            grasped[edges[i]: edges[i + 1]] = False
    share = _smooth_profile(rng, t_s, 0.3, 0.7)
    pinch = np.where(grasped, _smooth_profile(rng, t_s, 5.0, 20.0), 0.0)
    grip_body = {"left": np.array([0.0, _GRIP_HALF_WIDTH_M, 0.0]),
                 "right": np.array([0.0, -_GRIP_HALF_WIDTH_M, 0.0])}
    side = {"left": 1.0, "right": -1.0}
    grip_w = {s: position + np.einsum("nij,j->ni", a_obj, g) for s, g in grip_body.items()}
    line = grip_w["left"] - grip_w["right"]
    u = line / np.linalg.norm(line, axis=1, keepdims=True)
    f_left_share = share[:, None] * force
    f_right_share = (1.0 - share)[:, None] * force
    rest = (moment - np.cross(grip_w["left"] - position, f_left_share)
            - np.cross(grip_w["right"] - position, f_right_share))
    arm_force = {"left": f_left_share - pinch[:, None] * u,
                 "right": f_right_share + pinch[:, None] * u}
    arm_couple = {"left": share[:, None] * rest, "right": (1.0 - share)[:, None] * rest}
    arm_poses: dict[str, tuple[FloatArray, FloatArray]] = {}
    if free_arms:
        for s in ("left", "right"):
            arm_pos = grip_w[s].copy()
            arm_quat = quat.copy()
            for i, p in enumerate(pieces):
                if p.kind != "idle":
                    continue
                a, b = int(edges[i]), int(edges[i + 1])
                offset, rotvec = _arm_excursion(rng, b - a, rate, side[s] * a_obj[a][:, 1])
                arm_pos[a:b] += offset
                arm_quat[a:b] = multiply_quats_xyzw(quats_xyzw_from_rotvecs(rotvec),
                                                    quat[a:b])
            arm_poses[s] = (arm_pos, continuous_quats_xyzw(normalize_quats_xyzw(arm_quat)))
    bodies: dict[str, tuple[str, IntArray, FloatArray, FloatArray]] = {}
    sensors: list[SimulatedSensor] = []
    for setup in TONGS_SENSORS:
        s = setup.name
        if free_arms:
            arm_pos, arm_quat = arm_poses[s]
        else:
            shift_body = grip_body[s] + side[s] * _OPEN_SHIFT_M * opened[:, None] * np.array(
                [0.0, 1.0, 0.0])
            arm_pos = position + np.einsum("nij,nj->ni", a_obj, shift_body)
            turn = quats_xyzw_from_rotvecs(
                side[s] * _OPEN_ANGLE_RAD * opened[:, None] * np.array([1.0, 0.0, 0.0]))
            arm_quat = continuous_quats_xyzw(multiply_quats_xyzw(quat, turn))
        f_arm = np.where(grasped[:, None], arm_force[s], 0.0)
        c_arm = np.where(grasped[:, None], arm_couple[s], 0.0)
        sensors.append(_sensor_stream(setup, t_ns, arm_pos, arm_quat, f_arm, grip_w[s], c_arm,
                                      t_ft, rng, noise, ft_rate_hz, *bias))
        noisy_pos, noisy_quat = _noisy_poses(rng, arm_pos, arm_quat, noise)
        assert setup.body_pose_topic is not None
        bodies[setup.body] = (setup.body_pose_topic, t_ns.copy(), noisy_pos, noisy_quat)
    keep = _dropout_mask(rng, n, rate, dropout_rate_hz, dropout_max_s)
    return SimulatedDemonstration(tool, t_ns, OBJECT_POSE_TOPICS[tool], obj_pos, obj_quat,
                                  bodies, tuple(sensors), truth, segments, mass, com_body,
                                  pinch, keep)
