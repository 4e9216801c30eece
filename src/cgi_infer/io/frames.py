"""Force/torque sensor wrenches -> the wrench applied to the object (``docs/format.md``).

A wrench message holds force ``f`` and torque ``tau`` in the sensor's axes, torque about
the sensor origin. The sensor frame is given in its tracked body's frame by the mount
``(t_m, q_m)``; the body's pose ``(r_b, q_b)`` in the world comes from mocap (or is the
object's own pose for a sensor mounted rigidly on the object). Then

    A_s = A(q_b) A(q_m),   o_s = r_b + A(q_b) t_m                (sensor frame in world)
    f_obj = s A_s f,       n_obj = s (A_s tau + (o_s - r_obj) x A_s f)

with ``s`` the sensor's ``wrench_sign``: the force applied to the object in world axes
and its moment about the object's body origin ``r_obj``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cgi_infer.core.arrays import BoolArray, FloatArray, IntArray
from cgi_infer.core.rotations import cross3, matrices_from_quats_xyzw
from cgi_infer.io.config import SensorConfig
from cgi_infer.io.streams import PoseStream, WrenchStream
from cgi_infer.io.sync import (
    SyncOptions,
    bracket,
    gap_ns,
    interpolate_poses,
    lowpass_runs,
    steps_within,
)


def sensor_wrench_to_object(
    force_sensor: FloatArray,
    torque_sensor: FloatArray,
    body_position: FloatArray,
    body_quat_xyzw: FloatArray,
    mount_translation: FloatArray,
    mount_quat_xyzw: FloatArray,
    object_position: FloatArray,
    wrench_sign: int,
) -> tuple[FloatArray, FloatArray]:
    """The object wrench of sensor readings (see the module docstring).

    Args:
        force_sensor, torque_sensor: ``(n, 3)`` message force (N) and torque about the
            sensor origin (N m), sensor axes.
        body_position, body_quat_xyzw: ``(n, 3)``, ``(n, 4)`` pose of the body carrying
            the sensor, at the wrench stamps.
        mount_translation, mount_quat_xyzw: ``(3,)``, ``(4,)`` sensor frame in the body frame.
        object_position: ``(n, 3)`` object body origin in the world at the wrench stamps.
        wrench_sign: +1 or -1 (``docs/config.md``).

    Returns:
        ``force`` (n, 3) world axes and ``moment`` (n, 3) about the object origin, world axes.
    """
    a_body = matrices_from_quats_xyzw(body_quat_xyzw)
    a_sensor = a_body @ matrices_from_quats_xyzw(mount_quat_xyzw)
    origin = body_position + a_body @ np.asarray(mount_translation, dtype=np.float64)
    force = np.einsum("nij,nj->ni", a_sensor, force_sensor)
    torque = np.einsum("nij,nj->ni", a_sensor, torque_sensor)
    moment = torque + cross3(origin - object_position, force)
    return wrench_sign * force, wrench_sign * moment


@dataclass(frozen=True)
class SensorOnMocap:
    """One sensor's object wrench on the mocap stamps.

    ``force``, ``moment``: ``(m, 3)`` (zeros where invalid); ``reading``: ``(m, 6)`` the
    sensor's own message force and torque (sensor axes, sign not applied), filtered and
    resampled the same way; ``valid``: ``(m,)``;
    ``filtered``: whether the anti-alias low-pass was applied; ``wrench_valid``: how many
    of the sensor's own samples had both poses available.
    """

    force: FloatArray
    moment: FloatArray
    reading: FloatArray
    valid: BoolArray
    filtered: bool
    wrench_valid: int


def sensor_object_wrench_on_mocap(
    sensor: SensorConfig,
    wrench: WrenchStream,
    body: PoseStream | None,
    obj: PoseStream,
    t_mocap: IntArray,
    options: SyncOptions,
    cutoff_hz: float,
) -> SensorOnMocap:
    """Transform one cleaned wrench stream to the object and resample it to ``t_mocap``.

    Body and object poses are interpolated to the WRENCH stamps (``body`` None: the
    sensor is on the object, whose pose is used), the readings are transformed with
    :func:`sensor_wrench_to_object`, low-passed (together with the raw readings) at
    ``cutoff_hz`` (zero phase, per run of usable wrench samples) and linearly resampled
    onto the mocap stamps. A mocap stamp
    gets no value when it is not inside a run of usable wrench samples. Each stream's
    gaps are its own (:func:`~cgi_infer.io.sync.gap_ns`).
    """
    obj_gap = gap_ns(obj.t_ns, options)
    if body is None:
        obj_pos, obj_quat, ok_obj = interpolate_poses(obj, wrench.t_ns, obj_gap)
        body_pos, body_quat, ok_body = obj_pos, obj_quat, ok_obj
    else:
        # The moment transfer needs only the object's position at the wrench stamps.
        br_obj = bracket(obj.t_ns, wrench.t_ns, steps_within(obj.t_ns, obj_gap))
        obj_pos, ok_obj = br_obj.linear(obj.position), br_obj.valid
        body_pos, body_quat, ok_body = interpolate_poses(body, wrench.t_ns,
                                                         gap_ns(body.t_ns, options))
    usable = ok_obj & ok_body
    force, moment = sensor_wrench_to_object(
        wrench.force, wrench.torque, body_pos, body_quat,
        sensor.mount_translation, sensor.mount_quat_xyzw, obj_pos, sensor.wrench_sign,
    )
    values = np.concatenate([force, moment, wrench.force, wrench.torque], axis=1)
    values[~usable] = 0.0
    step_ok = steps_within(wrench.t_ns, gap_ns(wrench.t_ns, options)) & usable[:-1] & usable[1:]
    values, filtered = lowpass_runs(wrench.t_ns, values, step_ok, cutoff_hz)
    br = bracket(wrench.t_ns, t_mocap, step_ok, usable)
    resampled = br.linear(values)
    return SensorOnMocap(
        force=resampled[:, :3], moment=resampled[:, 3:6], reading=resampled[:, 6:],
        valid=br.valid,
        filtered=filtered, wrench_valid=int(usable.sum()),
    )
