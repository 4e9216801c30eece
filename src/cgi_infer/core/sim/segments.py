"""Synthetic demonstrations of single constrained segments, the ground truth of the tests.

Each constraint type is simulated from first principles, independently of
the inference code: the motion is generated from the constraint's free coordinates
(smooth random functions of time with exact analytic derivatives) and the wrench the
tool applies is assembled quasi-statically from

* a *carried* wrench, a smooth random element of the constraint's reaction space (the
  wrenches the constraint can balance; they do no work on any admissible motion),
* a *friction balance*, the wrench the tool spends on overcoming friction: a force of
  magnitude ``friction_force_n`` along the body-origin velocity and a moment of magnitude
  ``friction_moment_nm`` along the angular velocity, with the smooth ramp
  ``F v / sqrt(|v|^2 + v0^2)`` (zero at rest),
* minus the gravity wrench of the object (force ``m g`` at the centre of mass, so the
  moment about the body origin is ``(A c) x m g``).

Conventions (docs/format.md, Conventions): pose (r, q), r the body origin in the world (m),
quaternions stored x, y, z, w, ``A(q)`` maps body vectors to world vectors; angular
velocity is world-frame, ``dA/dt = skew(omega) A``; time stamps are int64 nanoseconds;
wrenches are applied TO the object BY the tool, moment about the body origin, world axes.

The unilateral contacts (``point_on_plane``, ``planar``) report ``plane_normal_world`` as
the *outward* normal (pointing from the surface towards the object side); the tool
presses the object into the surface, so the carried force has a negative component
along that normal.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.constraint_types import CONSTRAINT_TYPES as CONSTRAINT_TYPES
from cgi_infer.core.errors import CoreError
from cgi_infer.core.rotations import (
    continuous_quats_xyzw,
    matrices_from_quats_xyzw,
    multiply_quats_xyzw,
    normalize_quats_xyzw,
    quats_xyzw_from_rotvecs,
    right_jacobians_so3,
    rotvecs_from_quats_xyzw,
)
from cgi_infer.core.samples import Samples

DOF: dict[str, int] = {
    "fixed_point": 3,
    "point_on_plane": 5,
    "concentric_cylinder": 2,
    "planar": 3,
    "prismatic": 1,
    "axial_rotation": 1,
    "point_on_line": 4,
    "screw": 1,
    "free": 6,
    "rigid": 0,
}

# Geometry ranges (m, rad).
_WORKSPACE_RADIUS_M = (0.35, 0.85)  # distance of the start pose from the world origin
_CONTACT_OFFSET_M = (0.02, 0.15)  # body origin to the contact / axis point
_HINGE_RADIUS_M = (0.05, 0.25)  # body origin to the hinge axis
_COM_OFFSET_M = 0.05  # max distance of the centre of mass from the body origin
_AXIS_CLEARANCE = np.cos(np.deg2rad(20.0))  # "generic" directions stay 20 deg off the axes
_NEAR_AXIS_TILT = np.deg2rad(4.0)  # near-vertical / near-horizontal tilt bound
_POINT_ON_PLANE_CONE = np.deg2rad(20.0)  # object side: offset within this cone of the normal

# Motion amplitudes: ("range", lo, hi) = peak-to-peak; ("peak", lo, hi) = max |u|.
_DEG = np.pi / 180.0
_FREQ_HZ = (0.15, 0.8)  # sinusoid frequencies of the free coordinates
_WRENCH_FREQ_HZ = (0.1, 0.6)  # sinusoid frequencies of the carried wrench coordinates
_N_SINUSOIDS = 3


@dataclass(frozen=True)
class NoiseModel:
    """Gaussian measurement noise, standard deviations per axis.

    Attributes:
        position_m: mocap position noise (m).
        orientation_rad: mocap orientation noise, a world-frame rotation vector (rad)
            applied as ``q_noisy = exp(delta) * q``.
        velocity_mps: noise on ``Samples.velocity`` (differentiation error, m/s).
        angular_velocity_radps: noise on ``Samples.angular_velocity`` (rad/s).
        force_n: force/torque sensor force noise after low-pass (N).
        moment_nm: force/torque sensor moment noise after low-pass (N m).
    """

    position_m: float = 1e-4
    orientation_rad: float = 5e-4
    velocity_mps: float = 1e-3
    angular_velocity_radps: float = 5e-3
    force_n: float = 0.005
    moment_nm: float = 2e-4

    @classmethod
    def none(cls) -> NoiseModel:
        """No noise at all: ``samples`` equals ``truth``."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SimulationOptions:
    """How a segment is simulated.

    Attributes:
        rate_hz: sample rate; stamps are ``start_ns + round(i * 1e9 / rate_hz)``.
        duration_s: segment length; ``round(duration_s * rate_hz)`` samples.
        noise: measurement noise on the returned ``samples``.
        gravity: include the object's weight in the applied wrench.
        gravity_vector: gravitational acceleration in the world (m/s^2).
        mass_range_kg: the object's mass is uniform in this range.
        reaction_force_n: scale of the constraint-carried forces (N).
        reaction_moment_nm: scale of the constraint-carried moments (N m).
        friction_force_n: friction force magnitude while moving (N).
        friction_moment_nm: friction moment magnitude while rotating (N m).
        start_ns: stamp of the first sample (int ns).
        friction_ramp_speed_mps: speed v0 of the smooth friction ramp (m/s).
        friction_ramp_angular_speed_radps: angular speed w0 of the moment ramp (rad/s).
    """

    rate_hz: float = 120.0
    duration_s: float = 6.0
    noise: NoiseModel = field(default_factory=NoiseModel)
    gravity: bool = True
    gravity_vector: tuple[float, float, float] = (0.0, 0.0, -9.81)
    mass_range_kg: tuple[float, float] = (0.02, 0.3)
    reaction_force_n: float = 3.0
    reaction_moment_nm: float = 0.15
    friction_force_n: float = 0.3
    friction_moment_nm: float = 0.01
    start_ns: int = 1_700_000_000_000_000_000
    friction_ramp_speed_mps: float = 0.01
    friction_ramp_angular_speed_radps: float = 0.05


@dataclass(frozen=True)
class SimulatedSegment:
    """One simulated constrained segment.

    Attributes:
        constraint: the constraint type (one of :data:`CONSTRAINT_TYPES`).
        params: the report's parameters of that type (docs/format.md) (lists of floats / float).
        truth: noise-free poses, exact velocities and the exact applied wrench.
        samples: ``truth`` with :class:`NoiseModel` noise on every field.
        mass_kg: the object's mass.
        com_body: ``(3,)`` centre of mass in the body frame (m).
        carried_force: ``(n, 3)`` the part of the applied force the constraint balances.
        carried_moment: ``(n, 3)`` its moment, about the body origin, world axes.
        friction_force: ``(n, 3)`` the force spent on friction (along +v), or None.
        friction_moment: ``(n, 3)`` the moment spent on friction (along +omega), or None.
        gravity_force: ``(n, 3)`` the gravity force on the object ``m g``, or None.
        gravity_moment: ``(n, 3)`` its moment about the body origin, or None.

    ``truth.force = carried_force + friction_force - gravity_force`` and likewise for
    the moment.
    """

    constraint: str
    params: dict[str, list[float] | float]
    truth: Samples
    samples: Samples
    mass_kg: float
    com_body: FloatArray
    carried_force: FloatArray
    carried_moment: FloatArray
    friction_force: FloatArray | None = None
    friction_moment: FloatArray | None = None
    gravity_force: FloatArray | None = None
    gravity_moment: FloatArray | None = None


@dataclass(frozen=True)
class _Motion:
    """Noise-free kinematics and the carried wrench of one segment, ``(n, ...)`` arrays."""

    params: dict[str, list[float] | float]
    position: FloatArray
    quat_xyzw: FloatArray
    velocity: FloatArray
    angular_velocity: FloatArray
    carried_force: FloatArray
    carried_moment: FloatArray


# ---------------------------------------------------------------------------------------
# Random geometry


def _unit(v: FloatArray) -> FloatArray:
    out: FloatArray = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return out


def _random_unit_vector(rng: np.random.Generator) -> FloatArray:
    """A direction uniform on the sphere, ``(3,)``."""
    return _unit(rng.normal(size=3))


def random_direction(rng: np.random.Generator) -> FloatArray:
    """A random unit axis/normal ``(3,)``: 60 % generic (>= 20 deg from every coordinate
    axis), 20 % near vertical, 20 % near horizontal (within 4 deg); random sign."""
    kind = rng.uniform()
    if kind < 0.6:
        while True:
            d = _random_unit_vector(rng)
            if np.max(np.abs(d)) < _AXIS_CLEARANCE:
                return d
    tilt = rng.uniform(0.0, _NEAR_AXIS_TILT)
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    sign = 1.0 if rng.uniform() < 0.5 else -1.0
    if kind < 0.8:  # near vertical
        d = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth),
                      np.cos(tilt)])
    else:  # near horizontal: elevation within +-tilt, any heading
        elevation = tilt * (1.0 if rng.uniform() < 0.5 else -1.0)
        d = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                      np.sin(elevation)])
    result: FloatArray = sign * d
    return result


def _perpendicular_basis(axis: FloatArray, rng: np.random.Generator) -> tuple[FloatArray,
                                                                              FloatArray]:
    """Two unit vectors ``e1, e2`` with ``(e1, e2, axis)`` right-handed orthonormal,
    randomly rotated about ``axis``."""
    helper = np.eye(3)[int(np.argmin(np.abs(axis)))]
    u = _unit(np.cross(axis, helper))
    w = np.cross(axis, u)
    phi = rng.uniform(0.0, 2.0 * np.pi)
    e1 = np.cos(phi) * u + np.sin(phi) * w
    e2 = np.cross(axis, e1)
    return e1, e2


def _random_quat_xyzw(rng: np.random.Generator) -> FloatArray:
    """A rotation uniform on SO(3), ``(4,)`` with w >= 0."""
    q = _unit(rng.normal(size=4))
    out: FloatArray = q if q[3] >= 0.0 else -q
    return out


def _foot_from_origin(point: FloatArray, axis: FloatArray) -> FloatArray:
    """The point of the line ``{point + s axis}`` closest to the world origin."""
    out: FloatArray = point - np.dot(point, axis) * axis
    return out


def _floats(v: FloatArray) -> list[float]:
    return [float(x) for x in v]


# ---------------------------------------------------------------------------------------
# Smooth random signals with exact derivatives


def _min_jerk(tau: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Minimum-jerk profile ``10 t^3 - 15 t^4 + 6 t^5`` and its d/dtau on [0, 1]."""
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2
    return s, ds


def _free_coordinates(
    rng: np.random.Generator,
    t_s: FloatArray,
    duration_s: float,
    amplitudes: FloatArray,
    kind: Literal["range", "peak"],
) -> tuple[FloatArray, FloatArray]:
    """Smooth human-like coordinates ``u (n, k)`` and their exact derivatives ``du/dt``.

    ``u_j = sin^2(pi tau) * sum_i a_i sin(2 pi f_i t + phi_i) + c * minjerk(tau)``,
    ``tau = t / duration``: zero with zero velocity at the start, at rest at the end.
    Each column is then scaled so its peak-to-peak range (``kind="range"``) or its
    largest magnitude (``kind="peak"``) over the samples equals ``amplitudes[j]``.
    """
    k = amplitudes.shape[0]
    a = rng.uniform(0.3, 1.0, size=(k, _N_SINUSOIDS))
    f = rng.uniform(*_FREQ_HZ, size=(k, _N_SINUSOIDS))
    phi = rng.uniform(0.0, 2.0 * np.pi, size=(k, _N_SINUSOIDS))
    drift = rng.uniform(-0.6, 0.6, size=k) * a.sum(axis=1)

    tau = t_s / duration_s
    env = np.sin(np.pi * tau) ** 2  # (n,)
    denv = np.pi * np.sin(2.0 * np.pi * tau) / duration_s
    arg = 2.0 * np.pi * f[None, :, :] * t_s[:, None, None] + phi[None, :, :]  # (n, k, K)
    osc = np.einsum("nki,ki->nk", np.sin(arg), a)
    dosc = np.einsum("nki,ki->nk", np.cos(arg), a * 2.0 * np.pi * f)
    mj, dmj = _min_jerk(tau)
    u = env[:, None] * osc + drift[None, :] * mj[:, None]
    du = denv[:, None] * osc + env[:, None] * dosc + drift[None, :] * (dmj / duration_s)[:, None]

    size = u.max(axis=0) - u.min(axis=0) if kind == "range" else np.abs(u).max(axis=0)
    scale = amplitudes / np.maximum(size, 1e-300)
    return u * scale, du * scale


def _bounded_signals(rng: np.random.Generator, t_s: FloatArray, k: int) -> FloatArray:
    """``(n, k)`` smooth random signals with values in [-1, 1] (offset plus sinusoids)."""
    offset = rng.uniform(-1.0, 1.0, size=k)
    a = rng.uniform(0.2, 1.0, size=(k, 2))
    f = rng.uniform(*_WRENCH_FREQ_HZ, size=(k, 2))
    phi = rng.uniform(0.0, 2.0 * np.pi, size=(k, 2))
    arg = 2.0 * np.pi * f[None, :, :] * t_s[:, None, None] + phi[None, :, :]
    s = offset[None, :] + np.einsum("nki,ki->nk", np.sin(arg), a)
    out: FloatArray = s / (np.abs(offset) + a.sum(axis=1))[None, :]
    return out


def _rotations_about(axis: FloatArray, angle: FloatArray, q0: FloatArray) -> FloatArray:
    """Quaternions ``exp(angle axis) * q0``: ``(3,), (n,), (4,) -> (n, 4)``."""
    q_rel = quats_xyzw_from_rotvecs(angle[:, None] * axis[None, :])
    return multiply_quats_xyzw(q_rel, np.broadcast_to(q0, q_rel.shape))


def _tilted(u: FloatArray, du: FloatArray, q0: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Orientation ``exp(skew(u)) A0`` (u a world rotation vector) and its world omega.

    ``omega = J_l(u) du`` with the left Jacobian ``J_l(u) = J_r(-u)``.
    """
    q_rel = quats_xyzw_from_rotvecs(u)
    q = multiply_quats_xyzw(q_rel, np.broadcast_to(q0, q_rel.shape))
    omega = np.einsum("nij,nj->ni", right_jacobians_so3(-u), du)
    return q, omega


# ---------------------------------------------------------------------------------------
# The constraint types. Each gets the start pose (r0, q0), the time base and returns
# the kinematics (free coordinates zero at t = 0, so the object starts at (r0, q0)) and
# the carried wrench.


def _fixed_point(rng: np.random.Generator, t: FloatArray, duration: float, r0: FloatArray,
                 q0: FloatArray, opt: SimulationOptions) -> _Motion:
    a0 = matrices_from_quats_xyzw(q0)
    offset_world = rng.uniform(*_CONTACT_OFFSET_M) * _random_unit_vector(rng)
    point = r0 + offset_world
    s_body = a0.T @ offset_world
    amp = rng.uniform(25.0, 40.0, size=3) * _DEG
    u, du = _free_coordinates(rng, t, duration, amp, "peak")
    q, omega = _tilted(u, du, q0)
    lever = np.einsum("nij,j->ni", matrices_from_quats_xyzw(q), s_body)  # A s = P - r
    position = point[None, :] - lever
    velocity = -np.cross(omega, lever)
    force = opt.reaction_force_n * _bounded_signals(rng, t, 3)
    moment = np.cross(lever, force)
    params: dict[str, list[float] | float] = {"point_world": _floats(point),
                                              "point_body": _floats(s_body)}
    return _Motion(params, position, q, velocity, omega, force, moment)


def _point_on_plane(rng: np.random.Generator, t: FloatArray, duration: float, r0: FloatArray,
                    q0: FloatArray, opt: SimulationOptions) -> _Motion:
    a0 = matrices_from_quats_xyzw(q0)
    normal = random_direction(rng)  # outward: the object is on this side
    e1, e2 = _perpendicular_basis(normal, rng)
    cone = rng.uniform(0.0, _POINT_ON_PLANE_CONE)
    heading = rng.uniform(0.0, 2.0 * np.pi)
    up = np.cos(cone) * normal + np.sin(cone) * (np.cos(heading) * e1 + np.sin(heading) * e2)
    contact0 = r0 - rng.uniform(*_CONTACT_OFFSET_M) * up
    s_body = a0.T @ (contact0 - r0)
    offset = float(np.dot(normal, contact0))

    amp_tilt = rng.uniform(20.0, 35.0, size=3) * _DEG
    u, du = _free_coordinates(rng, t, duration, amp_tilt, "peak")
    amp_slide = rng.uniform(0.05, 0.15, size=2)
    x, dx = _free_coordinates(rng, t, duration, amp_slide, "range")
    q, omega = _tilted(u, du, q0)
    basis = np.stack([e1, e2])  # (2, 3)
    contact = contact0[None, :] + x @ basis
    contact_velocity = dx @ basis
    lever = np.einsum("nij,j->ni", matrices_from_quats_xyzw(q), s_body)  # c - r
    position = contact - lever
    velocity = contact_velocity - np.cross(omega, lever)

    pressing = opt.reaction_force_n * (1.0 + 0.5 * _bounded_signals(rng, t, 1)[:, 0])
    force = -pressing[:, None] * normal[None, :]
    moment = np.cross(lever, force)
    params: dict[str, list[float] | float] = {"plane_normal_world": _floats(normal),
                                              "plane_offset": offset,
                                              "point_body": _floats(s_body)}
    return _Motion(params, position, q, velocity, omega, force, moment)


def _concentric_cylinder(rng: np.random.Generator, t: FloatArray, duration: float,
                         r0: FloatArray, q0: FloatArray, opt: SimulationOptions) -> _Motion:
    a0 = matrices_from_quats_xyzw(q0)
    axis = random_direction(rng)
    e1, e2 = _perpendicular_basis(axis, rng)
    offset_world = rng.uniform(*_CONTACT_OFFSET_M) * e1  # r0 -> s*, perpendicular to axis
    s_star0 = r0 + offset_world
    s_body = a0.T @ offset_world

    amp = np.array([rng.uniform(40.0, 120.0) * _DEG, rng.uniform(0.05, 0.15)])
    c, dc = _free_coordinates(rng, t, duration, amp, "range")
    theta, dtheta, x, dx = c[:, 0], dc[:, 0], c[:, 1], dc[:, 1]
    q = _rotations_about(axis, theta, q0)
    omega = dtheta[:, None] * axis[None, :]
    s_star = s_star0[None, :] + x[:, None] * axis[None, :]
    lever = np.einsum("nij,j->ni", matrices_from_quats_xyzw(q), s_body)  # s* - r
    position = s_star - lever
    velocity = dx[:, None] * axis[None, :] - np.cross(omega, lever)

    w = _bounded_signals(rng, t, 4)
    basis = np.stack([e1, e2])
    force = opt.reaction_force_n * (w[:, :2] @ basis)
    moment = np.cross(lever, force) + opt.reaction_moment_nm * (w[:, 2:] @ basis)
    params: dict[str, list[float] | float] = {
        "axis_direction_world": _floats(axis),
        "axis_point_world": _floats(_foot_from_origin(s_star0, axis)),
        "point_body": _floats(s_body),
    }
    return _Motion(params, position, q, velocity, omega, force, moment)


def _planar(rng: np.random.Generator, t: FloatArray, duration: float, r0: FloatArray,
            q0: FloatArray, opt: SimulationOptions) -> _Motion:
    a0 = matrices_from_quats_xyzw(q0)
    normal = random_direction(rng)  # outward
    e1, e2 = _perpendicular_basis(normal, rng)
    amp = np.concatenate([rng.uniform(0.10, 0.25, size=2), [rng.uniform(30.0, 90.0) * _DEG]])
    c, dc = _free_coordinates(rng, t, duration, amp, "range")
    basis = np.stack([e1, e2])
    position = r0[None, :] + c[:, :2] @ basis
    velocity = dc[:, :2] @ basis
    q = _rotations_about(normal, c[:, 2], q0)
    omega = dc[:, 2:3] * normal[None, :]

    w = _bounded_signals(rng, t, 3)
    pressing = opt.reaction_force_n * (1.0 + 0.5 * w[:, 0])
    force = -pressing[:, None] * normal[None, :]
    moment = opt.reaction_moment_nm * (w[:, 1:] @ basis)
    params: dict[str, list[float] | float] = {"plane_normal_world": _floats(normal),
                                              "plane_offset": float(np.dot(normal, r0)),
                                              "normal_body": _floats(a0.T @ normal)}
    return _Motion(params, position, q, velocity, omega, force, moment)


def _prismatic(rng: np.random.Generator, t: FloatArray, duration: float, r0: FloatArray,
               q0: FloatArray, opt: SimulationOptions) -> _Motion:
    axis = random_direction(rng)
    e1, e2 = _perpendicular_basis(axis, rng)
    x, dx = _free_coordinates(rng, t, duration, np.array([rng.uniform(0.08, 0.25)]), "range")
    n = t.shape[0]
    position = r0[None, :] + x[:, 0:1] * axis[None, :]
    velocity = dx[:, 0:1] * axis[None, :]
    q = np.broadcast_to(q0, (n, 4)).copy()
    omega = np.zeros((n, 3))

    w = _bounded_signals(rng, t, 5)
    force = opt.reaction_force_n * (w[:, :2] @ np.stack([e1, e2]))
    moment = opt.reaction_moment_nm * w[:, 2:]
    params: dict[str, list[float] | float] = {
        "axis_direction_world": _floats(axis),
        "axis_point_world": _floats(_foot_from_origin(r0, axis)),
    }
    return _Motion(params, position, q, velocity, omega, force, moment)


def _axial_rotation(rng: np.random.Generator, t: FloatArray, duration: float, r0: FloatArray,
                    q0: FloatArray, opt: SimulationOptions) -> _Motion:
    axis = random_direction(rng)
    e1, e2 = _perpendicular_basis(axis, rng)
    radius = rng.uniform(*_HINGE_RADIUS_M)
    centre = r0 + radius * e1  # the axis point closest to the body origin
    theta, dtheta = _free_coordinates(rng, t, duration,
                                      np.array([rng.uniform(30.0, 90.0) * _DEG]), "range")
    q = _rotations_about(axis, theta[:, 0], q0)
    q_rel = quats_xyzw_from_rotvecs(theta[:, 0:1] * axis[None, :])
    arm = np.einsum("nij,j->ni", matrices_from_quats_xyzw(q_rel), r0 - centre)  # r - centre
    position = centre[None, :] + arm
    omega = dtheta[:, 0:1] * axis[None, :]
    velocity = np.cross(omega, arm)

    w = _bounded_signals(rng, t, 5)
    force = opt.reaction_force_n * w[:, :3]
    moment = np.cross(-arm, force) + opt.reaction_moment_nm * (w[:, 3:] @ np.stack([e1, e2]))
    params: dict[str, list[float] | float] = {
        "axis_direction_world": _floats(axis),
        "axis_point_world": _floats(_foot_from_origin(centre, axis)),
        "radius": float(radius),
    }
    return _Motion(params, position, q, velocity, omega, force, moment)


def _point_on_line(rng: np.random.Generator, t: FloatArray, duration: float, r0: FloatArray,
                   q0: FloatArray, opt: SimulationOptions) -> _Motion:
    """A body point (a tip, a bead) slides along a world line while the body tilts
    freely about it; the line carries two forces normal to it at the point."""
    a0 = matrices_from_quats_xyzw(q0)
    direction = random_direction(rng)
    e1, e2 = _perpendicular_basis(direction, rng)
    contact0 = r0 + rng.uniform(*_CONTACT_OFFSET_M) * _random_unit_vector(rng)
    s_body = a0.T @ (contact0 - r0)

    amp_tilt = rng.uniform(20.0, 35.0, size=3) * _DEG
    u, du = _free_coordinates(rng, t, duration, amp_tilt, "peak")
    x, dx = _free_coordinates(rng, t, duration, np.array([rng.uniform(0.08, 0.2)]), "range")
    q, omega = _tilted(u, du, q0)
    contact = contact0[None, :] + x[:, 0:1] * direction[None, :]
    lever = np.einsum("nij,j->ni", matrices_from_quats_xyzw(q), s_body)  # s* - r
    position = contact - lever
    velocity = dx[:, 0:1] * direction[None, :] - np.cross(omega, lever)

    w = _bounded_signals(rng, t, 2)
    force = opt.reaction_force_n * (w @ np.stack([e1, e2]))
    moment = np.cross(lever, force)
    params: dict[str, list[float] | float] = {
        "line_direction_world": _floats(direction),
        "line_point_world": _floats(_foot_from_origin(contact0, direction)),
        "point_body": _floats(s_body),
    }
    return _Motion(params, position, q, velocity, omega, force, moment)


def _screw(rng: np.random.Generator, t: FloatArray, duration: float, r0: FloatArray,
           q0: FloatArray, opt: SimulationOptions) -> _Motion:
    """A screw (a vice's spindle, a cap) turned steadily one way about its axis by half
    a turn to two turns (with a wobble of 10-30 degrees), advancing along it by the
    pitch times the turn (lead 3-10 mm per turn, 30 % left-handed); it carries every
    wrench that does no work on that twist."""
    axis = random_direction(rng)
    e1, e2 = _perpendicular_basis(axis, rng)
    radius = rng.uniform(*_HINGE_RADIUS_M)
    centre = r0 + radius * e1  # s* at the start: the axis point closest to the body origin
    lead = rng.uniform(0.003, 0.010) * (1.0 if rng.uniform() < 0.7 else -1.0)
    pitch = lead / (2.0 * np.pi)
    # one steady turn (minimum jerk) with a hand's wobble on it: a screw is driven one way
    total = rng.uniform(180.0, 720.0) * _DEG * (1.0 if rng.uniform() < 0.5 else -1.0)
    s, ds = _min_jerk(t / duration)
    wobble, dwobble = _free_coordinates(rng, t, duration,
                                        np.array([rng.uniform(10.0, 30.0) * _DEG]), "range")
    theta = total * s[:, None] + wobble
    dtheta = total * (ds / duration)[:, None] + dwobble
    q = _rotations_about(axis, theta[:, 0], q0)
    q_rel = quats_xyzw_from_rotvecs(theta[:, 0:1] * axis[None, :])
    arm = np.einsum("nij,j->ni", matrices_from_quats_xyzw(q_rel), r0 - centre)  # r - s*
    s_star = centre[None, :] + pitch * theta[:, 0:1] * axis[None, :]
    position = s_star + arm
    omega = dtheta[:, 0:1] * axis[None, :]
    velocity = pitch * omega + np.cross(omega, arm)

    w = _bounded_signals(rng, t, 5)
    force = opt.reaction_force_n * w[:, :3]
    # about s*: moments normal to the axis, and -p times the axial force about it
    moment_s = (opt.reaction_moment_nm * (w[:, 3:] @ np.stack([e1, e2]))
                - pitch * (force @ axis)[:, None] * axis[None, :])
    moment = moment_s + np.cross(-arm, force)
    params: dict[str, list[float] | float] = {
        "axis_direction_world": _floats(axis),
        "axis_point_world": _floats(_foot_from_origin(centre, axis)),
        "pitch_m_per_rad": float(pitch),
    }
    return _Motion(params, position, q, velocity, omega, force, moment)


def _free(rng: np.random.Generator, t: FloatArray, duration: float, r0: FloatArray,
          q0: FloatArray, opt: SimulationOptions) -> _Motion:
    """The object carried by the tongs through the air: a smooth random 6-DOF path (the
    body origin moves 10-30 cm along each world axis, the body tilts by 20-60 degrees
    about each); nothing else touches it, so the tool's wrench is only what holds up its
    weight (no carried wrench and no friction; the simulator is quasi-static: no
    inertia)."""
    n = t.shape[0]
    x, dx = _free_coordinates(rng, t, duration, rng.uniform(0.10, 0.30, size=3), "range")
    u, du = _free_coordinates(rng, t, duration, rng.uniform(20.0, 60.0, size=3) * _DEG,
                              "peak")
    q, omega = _tilted(u, du, q0)
    zeros = np.zeros((n, 3))
    return _Motion({}, r0[None, :] + x, q, dx, omega, zeros, zeros.copy())


def _rigid(rng: np.random.Generator, t: FloatArray, duration: float, r0: FloatArray,
           q0: FloatArray, opt: SimulationOptions) -> _Motion:
    """The object pressed against a fixture: the pose stays at the start pose (mocap
    noise only); the tool pushes with a smooth random force and moment (up to
    ``reaction_force_n`` and ``reaction_moment_nm`` per axis), all carried by the
    fixture (the reaction of a rigid hold spans every wrench)."""
    n = t.shape[0]
    w = _bounded_signals(rng, t, 6)
    force = opt.reaction_force_n * w[:, :3]
    moment = opt.reaction_moment_nm * w[:, 3:]
    params: dict[str, list[float] | float] = {
        "position_world": _floats(r0),
        "rotation_vector_world": _floats(rotvecs_from_quats_xyzw(q0[None, :])[0]),
    }
    return _Motion(params, np.broadcast_to(r0, (n, 3)).copy(),
                   np.broadcast_to(q0, (n, 4)).copy(), np.zeros((n, 3)), np.zeros((n, 3)),
                   force, moment)


_BUILDERS = {
    "fixed_point": _fixed_point,
    "point_on_plane": _point_on_plane,
    "concentric_cylinder": _concentric_cylinder,
    "planar": _planar,
    "prismatic": _prismatic,
    "axial_rotation": _axial_rotation,
    "point_on_line": _point_on_line,
    "screw": _screw,
    "free": _free,
    "rigid": _rigid,
}


# ---------------------------------------------------------------------------------------
# Public entry point


def time_base_ns(options: SimulationOptions) -> NDArray[np.int64]:
    """The segment's stamps ``(n,)`` int64: ``start_ns + round(i * 1e9 / rate_hz)``."""
    if not (np.isfinite(options.rate_hz) and options.rate_hz > 0.0):
        raise CoreError(f"simulation rate_hz must be positive, got {options.rate_hz}")
    if not (np.isfinite(options.duration_s) and options.duration_s > 0.0):
        raise CoreError(f"simulation duration_s must be positive, got {options.duration_s}")
    n = round(options.duration_s * options.rate_hz)
    if n < 3:
        raise CoreError(f"simulation needs at least 3 samples, got {n} "
                        f"(duration_s={options.duration_s}, rate_hz={options.rate_hz})")
    steps = np.round(np.arange(n, dtype=np.float64) * (1e9 / options.rate_hz)).astype(np.int64)
    out: NDArray[np.int64] = np.int64(options.start_ns) + steps
    return out


def friction_balance(velocity: FloatArray, angular_velocity: FloatArray,
                     options: SimulationOptions) -> tuple[FloatArray, FloatArray]:
    """The wrench the tool spends on friction: ``(n, 3), (n, 3) -> force (n, 3), moment (n, 3)``.

    ``F v / sqrt(|v|^2 + v0^2)`` and ``M omega / sqrt(|omega|^2 + w0^2)``: along +v and
    +omega, magnitude tending to F / M when moving, smoothly zero at rest.
    """
    v0 = options.friction_ramp_speed_mps
    w0 = options.friction_ramp_angular_speed_radps
    speed = np.sqrt(np.einsum("ni,ni->n", velocity, velocity) + v0 * v0)
    spin = np.sqrt(np.einsum("ni,ni->n", angular_velocity, angular_velocity) + w0 * w0)
    force = options.friction_force_n * velocity / np.maximum(speed, 1e-300)[:, None]
    moment = options.friction_moment_nm * angular_velocity / np.maximum(spin, 1e-300)[:, None]
    return force, moment


def _noisy(truth: Samples, force: FloatArray, moment: FloatArray, rng: np.random.Generator,
           noise: NoiseModel) -> Samples:
    """``truth`` (whose wrench is ``force``, ``moment``) with Gaussian noise on every field;
    quaternions renormalised and sign-continuous."""
    n = len(truth)
    dq = quats_xyzw_from_rotvecs(noise.orientation_rad * rng.normal(size=(n, 3)))
    quat = continuous_quats_xyzw(normalize_quats_xyzw(multiply_quats_xyzw(dq, truth.quat_xyzw)))
    return Samples(
        t_ns=truth.t_ns.copy(),
        position=truth.position + noise.position_m * rng.normal(size=(n, 3)),
        quat_xyzw=quat,
        velocity=truth.velocity + noise.velocity_mps * rng.normal(size=(n, 3)),
        angular_velocity=truth.angular_velocity
        + noise.angular_velocity_radps * rng.normal(size=(n, 3)),
        force=force + noise.force_n * rng.normal(size=(n, 3)),
        moment=moment + noise.moment_nm * rng.normal(size=(n, 3)),
    )


_DEFAULT_OPTIONS = SimulationOptions()


def simulate_segment(
    constraint: str,
    rng: np.random.Generator,
    options: SimulationOptions = _DEFAULT_OPTIONS,
    *,
    start_pose: tuple[FloatArray, FloatArray] | None = None,
) -> SimulatedSegment:
    """Simulate one segment of ``constraint`` (see the module docstring for the physics).

    Args:
        constraint: one of :data:`CONSTRAINT_TYPES`.
        rng: the only source of randomness (same generator state -> identical result).
        options: rate, duration, noise, gravity and wrench scales.
        start_pose: ``(position (3,), quat_xyzw (4,))``; when given, the constraint is
            placed so the object starts exactly at that pose; otherwise the start pose is
            random, 0.35-0.85 m from the world origin, random orientation.

    Returns:
        A :class:`SimulatedSegment` with ``round(duration_s * rate_hz)`` samples; the
        object starts and ends at rest.
    """
    builder = _BUILDERS.get(constraint)
    if builder is None:
        raise CoreError(f"unknown constraint type {constraint!r}; "
                        f"expected one of {', '.join(CONSTRAINT_TYPES)}")
    t_ns = time_base_ns(options)
    t_s = (t_ns - t_ns[0]).astype(np.float64) * 1e-9
    duration = float(t_s[-1])

    if start_pose is None:
        r0 = rng.uniform(*_WORKSPACE_RADIUS_M) * _random_unit_vector(rng)
        q0 = _random_quat_xyzw(rng)
    else:
        r0 = np.asarray(start_pose[0], dtype=np.float64).reshape(-1)
        q0 = np.asarray(start_pose[1], dtype=np.float64).reshape(-1)
        if r0.shape != (3,) or q0.shape != (4,):
            raise CoreError(f"start_pose must be (position (3,), quat_xyzw (4,)), got shapes "
                            f"{r0.shape} and {q0.shape}")
        if not (np.all(np.isfinite(r0)) and np.all(np.isfinite(q0))):
            raise CoreError("start_pose holds NaN or infinite values")
        q0 = normalize_quats_xyzw(q0)

    mass = float(rng.uniform(*options.mass_range_kg))
    com_body = _COM_OFFSET_M * rng.uniform(0.0, 1.0) ** (1.0 / 3.0) * _random_unit_vector(rng)

    motion = builder(rng, t_s, duration, r0, q0, options)
    quat = continuous_quats_xyzw(normalize_quats_xyzw(motion.quat_xyzw))
    if start_pose is not None and np.dot(quat[0], q0) < 0.0:
        quat = -quat  # keep the caller's sign at the start (continuity of chained segments)

    fr_force, fr_moment = friction_balance(motion.velocity, motion.angular_velocity, options)
    if constraint == "free":  # no contact, no friction
        fr_force, fr_moment = np.zeros_like(fr_force), np.zeros_like(fr_moment)
    n = t_ns.shape[0]
    if options.gravity:
        g_force = mass * np.broadcast_to(np.asarray(options.gravity_vector, dtype=np.float64),
                                         (n, 3)).copy()
        com_world = np.einsum("nij,j->ni", matrices_from_quats_xyzw(quat), com_body)
        g_moment = np.cross(com_world, g_force)
    else:
        g_force = np.zeros((n, 3))
        g_moment = np.zeros((n, 3))

    force = motion.carried_force + fr_force - g_force
    moment = motion.carried_moment + fr_moment - g_moment
    truth = Samples(t_ns=t_ns, position=motion.position, quat_xyzw=quat,
                    velocity=motion.velocity, angular_velocity=motion.angular_velocity,
                    force=force, moment=moment)
    samples = _noisy(truth, force, moment, rng, options.noise)
    return SimulatedSegment(
        constraint=constraint,
        params=motion.params,
        truth=truth,
        samples=samples,
        mass_kg=mass,
        com_body=com_body,
        carried_force=motion.carried_force,
        carried_moment=motion.carried_moment,
        friction_force=fr_force,
        friction_moment=fr_moment,
        gravity_force=g_force,
        gravity_moment=g_moment,
    )
