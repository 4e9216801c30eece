"""The samples the inference core consumes: one rigid body on one time base."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cgi_infer.core.arrays import FloatArray, IntArray
from cgi_infer.core.errors import CoreError
from cgi_infer.core.rotations import check_finite, matrices_from_quats_xyzw


@dataclass(frozen=True)
class SensorReadings:
    """Each force/torque sensor's own reading on the samples' time base.

    The recognizer decides contact from what each sensor measures in its own frame
    (relative to its own idle bias), which the summed object wrench cannot show: the
    tongs' pinch cancels in the sum by design.

    Attributes:
        names: ``(k,)`` sensor names (config order).
        wrench: ``(k, n, 6)`` message force (N) and torque about the sensor origin (N m)
            in the sensor's own axes, as the message holds them (sign not applied),
            low-passed and resampled like the object wrench.
        separate: ``(k,)`` True for a sensor on a separately tracked body (a tongs arm,
            a hand-held tool), False for one mounted on the object itself (it always
            carries the object's weight, so its reading is no evidence of contact).
        rotation: ``(k, n, 3, 3)`` sensor axes in the world, ``A_s = A(q_body) A(q_mount)``.
        origin: ``(k, n, 3)`` sensor origin in the world (m).
        sign: ``(k,)`` each sensor's ``wrench_sign`` (+1: the message is the wrench
            applied to the object).
    """

    names: tuple[str, ...]
    wrench: FloatArray
    separate: tuple[bool, ...]
    rotation: FloatArray
    origin: FloatArray
    sign: tuple[int, ...]

    def __post_init__(self) -> None:
        k = len(self.names)
        if self.wrench.ndim != 3 or self.wrench.shape[0] != k or self.wrench.shape[2] != 6:
            raise CoreError(f"sensor wrench has shape {self.wrench.shape}, expected ({k}, n, 6)")
        n = self.wrench.shape[1]
        if len(self.separate) != k or len(self.sign) != k:
            raise CoreError(f"sensor flags and signs must have one entry per sensor ({k})")
        if self.rotation.shape != (k, n, 3, 3) or self.origin.shape != (k, n, 3):
            raise CoreError(
                f"sensor poses have shapes {self.rotation.shape} and {self.origin.shape}, "
                f"expected ({k}, {n}, 3, 3) and ({k}, {n}, 3)"
            )
        check_finite("sensor wrench", self.wrench.reshape(-1, 6))

    def select(self, index: NDArray[np.intp] | slice | NDArray[np.bool_]) -> SensorReadings:
        """The readings at sample ``index``."""
        return SensorReadings(self.names, self.wrench[:, index], self.separate,
                              self.rotation[:, index], self.origin[:, index], self.sign)


@dataclass(frozen=True)
class Samples:
    """n synchronised samples of the object's state and the wrench applied to it.

    Attributes (world frame unless said otherwise):
        t_ns: ``(n,)`` int64 header stamps, nanoseconds.
        position: ``(n, 3)`` body-origin positions r (m).
        quat_xyzw: ``(n, 4)`` unit quaternions, A(q) maps body to world.
        velocity: ``(n, 3)`` linear velocity of the body origin, dr/dt (m/s).
        angular_velocity: ``(n, 3)`` world-frame angular velocity omega (rad/s).
        force: ``(n, 3)`` force applied to the object by the tool (N), or None
            for a kinematics-only recording.
        moment: ``(n, 3)`` moment applied to the object by the tool about the body
            origin, world axes (N m), or None.
        sensors: each sensor's own reading (:class:`SensorReadings`), or None when the
            recording has no sensors or gives the object wrench directly (wide CSV).
    """

    t_ns: IntArray
    position: FloatArray
    quat_xyzw: FloatArray
    velocity: FloatArray
    angular_velocity: FloatArray
    force: FloatArray | None = None
    moment: FloatArray | None = None
    sensors: SensorReadings | None = None

    def __post_init__(self) -> None:
        n = self.t_ns.shape[0]
        shapes = {
            "position": (self.position, 3),
            "quat_xyzw": (self.quat_xyzw, 4),
            "velocity": (self.velocity, 3),
            "angular_velocity": (self.angular_velocity, 3),
        }
        if (self.force is None) != (self.moment is None):
            raise CoreError("force and moment must both be given or both be None")
        if self.force is not None and self.moment is not None:
            shapes["force"] = (self.force, 3)
            shapes["moment"] = (self.moment, 3)
        for name, (arr, width) in shapes.items():
            if arr.shape != (n, width):
                raise CoreError(f"{name} has shape {arr.shape}, expected ({n}, {width})")
            check_finite(name, arr)
        if self.sensors is not None and self.sensors.wrench.shape[1] != n:
            raise CoreError(
                f"sensor wrench has {self.sensors.wrench.shape[1]} samples, expected {n}"
            )

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def has_wrench(self) -> bool:
        """True when the samples carry force and moment."""
        return self.force is not None

    @property
    def rotation(self) -> FloatArray:
        """``(n, 3, 3)`` rotation matrices A(q)."""
        return matrices_from_quats_xyzw(self.quat_xyzw)

    def select(self, index: NDArray[np.intp] | slice | NDArray[np.bool_]) -> Samples:
        """The samples at ``index`` (an index array, boolean mask or slice)."""
        return Samples(
            t_ns=self.t_ns[index],
            position=self.position[index],
            quat_xyzw=self.quat_xyzw[index],
            velocity=self.velocity[index],
            angular_velocity=self.angular_velocity[index],
            force=None if self.force is None else self.force[index],
            moment=None if self.moment is None else self.moment[index],
            sensors=None if self.sensors is None else self.sensors.select(index),
        )
