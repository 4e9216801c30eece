"""Synthetic multi-interaction demonstrations: object, tool bodies and F/T sensor streams.

A demonstration chains constrained interactions (each a :func:`simulate_segment`) with
the periods between them:

* ``instrumented_tongs``: idle (tongs open, object at rest, the sensors read only noise
  and an optional constant bias) -> grasp -> interaction -> release -> idle -> free-space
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

Conventions (CONTRACT section 1): pose (r, q), q stored x, y, z, w, ``A(q)`` body ->
world; world-frame angular velocity; int64 ns stamps; the object wrench is applied TO
the object BY the tool about its body origin in world axes. Sensor messages are in the
sensor frame, moment about the sensor origin, sign per ``wrench_sign``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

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

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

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


@dataclass(frozen=True)
class SensorSetup:
    """A sensor's static description (the CONTRACT section 3 ``sensors`` entry)."""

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

    ``body`` is ``"object"`` or the tracked body the sensor is mounted on (e.g.
    ``"tongs_left"``), ``body_pose_topic`` None for ``body == "object"``; ``wrench_sign``
    +1: message = wrench the sensor applies to the object, -1: the reverse.
    """

    t_ns: IntArray
    force: FloatArray
    torque: FloatArray


@dataclass(frozen=True)
class TruthSegment:
    """A constrained interaction of a demonstration (CONTRACT section 6 entry).

    Attributes:
        start_ns: stamp of its first mocap sample.
        end_ns: stamp of its last mocap sample.
        constraint: constraint type.
        params: CONTRACT section 5 parameters.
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

    def config_dict(self) -> dict[str, Any]:
        """The CONTRACT section 3 tool config describing this setup (plain YAML types)."""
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
        """This demonstration's CONTRACT section 6 truth-file entry (times in float s)."""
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

    kind: str  # "idle", "free" or the constraint type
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
    return _Piece("free", position, quat, velocity, omega, force, moment)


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
                   noise: NoiseModel, ft_rate_hz: float, bias_n: float) -> SimulatedSensor:
    """The message stream of one sensor from its body's noise-free pose and the wrench
    (force ``force_w`` applied at ``point_w`` plus ``couple_w``, world) it applies to the
    object, all at the mocap stamps; interpolated to the F/T stamps."""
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
    if bias_n > 0.0:
        bias_dir = rng.normal(size=(2, 3))
        f_s = f_s + bias_n * bias_dir[0] / np.linalg.norm(bias_dir[0])
        n_s = n_s + 0.01 * bias_n * bias_dir[1] / np.linalg.norm(bias_dir[1])
    return SimulatedSensor(setup.name, setup.wrench_topic, setup.body, setup.body_pose_topic,
                           setup.mount_translation.copy(), setup.mount_quat_xyzw.copy(),
                           setup.wrench_sign, t_ft, f_s, n_s)


# ---------------------------------------------------------------------------------------
# public entry point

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
) -> SimulatedDemonstration:
    """Simulate a demonstration of the given interactions in order (see the module doc).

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
    """
    if tool not in TOOLS:
        raise CoreError(f"unknown tool {tool!r}; expected one of {', '.join(TOOLS)}")
    if len(interactions) == 0:
        raise CoreError("a demonstration needs at least one interaction")
    for c in interactions:
        if c not in CONSTRAINT_TYPES:
            raise CoreError(f"unknown constraint type {c!r}")
    if not (np.isfinite(ft_rate_hz) and ft_rate_hz > 0.0):
        raise CoreError(f"ft_rate_hz must be positive, got {ft_rate_hz}")
    rate = options.rate_hz
    gravity = (np.asarray(options.gravity_vector, dtype=np.float64) if options.gravity
               else np.zeros(3))
    mass = float(rng.uniform(*options.mass_range_kg))
    cd = rng.normal(size=3)
    com_body = _COM_OFFSET_M * rng.uniform(0.2, 1.0) * cd / np.linalg.norm(cd)
    tongs = tool == "instrumented_tongs"

    r = rng.normal(size=3)
    r = rng.uniform(0.35, 0.7) * r / np.linalg.norm(r)
    q = normalize_quats_xyzw(rng.normal(size=4))
    pieces: list[_Piece] = []

    def idle() -> None:
        pieces.append(_idle(_n_samples(rng.uniform(*idle_s), rate), r, q))

    for k, constraint in enumerate(interactions):
        if k > 0 or not tongs:
            r1, q1 = _next_pose(rng, r, q)
            if tongs:
                idle()
            pieces.append(_free(_n_samples(rng.uniform(*free_space_s), rate), rate, r, q, r1,
                                q1, mass, com_body, gravity))
            r, q = r1, pieces[-1].quat_xyzw[-1]
        if tongs:
            idle()
        if gentle:
            seg_opt = replace(options, reaction_force_n=float(rng.uniform(0.3, 0.5)),
                              reaction_moment_nm=0.01,
                              friction_force_n=min(options.friction_force_n, 0.1),
                              friction_moment_nm=min(options.friction_moment_nm, 0.003))
            n_int = _n_samples(1.5, rate)
        else:
            seg_opt = options
            n_int = _n_samples(rng.uniform(*interaction_s), rate)
        pieces.append(_interaction(constraint, n_int, rng, seg_opt, r, q, mass, com_body,
                                   gravity))
        r, q = pieces[-1].position[-1].copy(), pieces[-1].quat_xyzw[-1].copy()
    if tongs:
        idle()
    else:
        r1, q1 = _next_pose(rng, r, q)
        pieces.append(_free(_n_samples(rng.uniform(*free_space_s), rate), rate, r, q, r1, q1,
                            mass, com_body, gravity))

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
    truth = Samples(t_ns=t_ns, position=position, quat_xyzw=quat, velocity=cat("velocity"),
                    angular_velocity=cat("angular_velocity"), force=force, moment=moment)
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
    t_s = (t_ns - t_ns[0]).astype(np.float64) * 1e-9
    a_obj = matrices_from_quats_xyzw(quat)

    if not tongs:
        (setup,) = SABRE_SENSORS
        sensor = _sensor_stream(setup, t_ns, position, quat, force, position, moment, t_ft,
                                rng, noise, ft_rate_hz, sensor_bias_n)
        return SimulatedDemonstration(tool, t_ns, OBJECT_POSE_TOPICS[tool], obj_pos, obj_quat,
                                      {}, (sensor,), truth, segments, mass, com_body,
                                      np.zeros(n))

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
    bodies: dict[str, tuple[str, IntArray, FloatArray, FloatArray]] = {}
    sensors: list[SimulatedSensor] = []
    for setup in TONGS_SENSORS:
        s = setup.name
        shift_body = grip_body[s] + side[s] * _OPEN_SHIFT_M * opened[:, None] * np.array(
            [0.0, 1.0, 0.0])
        arm_pos = position + np.einsum("nij,nj->ni", a_obj, shift_body)
        turn = quats_xyzw_from_rotvecs(
            side[s] * _OPEN_ANGLE_RAD * opened[:, None] * np.array([1.0, 0.0, 0.0]))
        arm_quat = continuous_quats_xyzw(multiply_quats_xyzw(quat, turn))
        f_arm = np.where(grasped[:, None], arm_force[s], 0.0)
        c_arm = np.where(grasped[:, None], arm_couple[s], 0.0)
        sensors.append(_sensor_stream(setup, t_ns, arm_pos, arm_quat, f_arm, grip_w[s], c_arm,
                                      t_ft, rng, noise, ft_rate_hz, sensor_bias_n))
        noisy_pos, noisy_quat = _noisy_poses(rng, arm_pos, arm_quat, noise)
        assert setup.body_pose_topic is not None
        bodies[setup.body] = (setup.body_pose_topic, t_ns.copy(), noisy_pos, noisy_quat)
    return SimulatedDemonstration(tool, t_ns, OBJECT_POSE_TOPICS[tool], obj_pos, obj_quat,
                                  bodies, tuple(sensors), truth, segments, mass, com_body,
                                  pinch)
