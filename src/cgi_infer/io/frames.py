"""Force/torque sensor wrenches -> the wrench applied to the object (``docs/format.md``).

A wrench message holds force ``f`` and torque ``tau`` in the sensor's axes, torque about
the sensor origin. The sensor frame is given in its tracked body's frame by the mount
``(t_m, q_m)``; the body's pose ``(r_b, q_b)`` in the world comes from mocap (or is the
object's own pose for a sensor mounted rigidly on the object). Then

    A_s = A(q_b) A(q_m),   o_s = r_b + A(q_b) t_m                (sensor frame in world)
    f_obj = s A_s f,       n_obj = s (A_s tau + (o_s - r_obj) x A_s f)

with ``s`` the sensor's ``wrench_sign``: the force applied to the object in world axes
and its moment about the object's body origin ``r_obj``.

The stage (:func:`sensors_on_mocap`) works on whole arrays stored as component rows
(``(3, n)`` vectors, ``(4, n)`` quaternions): the poses are interpolated to the wrench
stamps (each distinct bracket once, whatever the number of sensors sharing it), the
readings moved to the object in blocks of samples, low-passed at the wrench rate and
resampled onto the mocap stamps. Sensors that share wrench stamps and usable samples are
summed before the filter (it is linear), so the object wrench is filtered once for them.
A long recording goes through these steps in time blocks of the mocap stamps
(:func:`sync_blocks`), each with the wrench samples that bracket its stamps and an overlap
for the filter's edge transient (:func:`edge_margin`): its peak memory is a block's.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property
from itertools import pairwise

import numpy as np

from cgi_infer.core.arrays import BoolArray, FloatArray, IntArray
from cgi_infer.core.rotations import matrices_from_quat_rows_xyzw, matrices_from_quats_xyzw
from cgi_infer.core.samples import SensorReadings
from cgi_infer.io.config import SensorConfig
from cgi_infer.io.streams import WrenchStream
from cgi_infer.io.sync import (
    Bracket,
    PoseTrack,
    bracket,
    bracket_valid,
    filtfilt_rows,
    lowpass_sos,
    steps_within,
)

_BLOCK = 1 << 15  # wrench samples per block of the transfer (bounded temporaries)


def _rotate_rows(a: FloatArray, v: FloatArray) -> FloatArray:
    """``A v`` for ``(3, 3, b)`` matrix entries and ``(3, b)`` (or ``(3,)``) vector rows."""
    out: FloatArray = np.einsum("ijb,jb->ib" if v.ndim == 2 else "ijb,j->ib", a, v)
    return out


def _cross_rows(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a x b`` of ``(3, b)`` vector rows."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def object_wrench_rows(
    force_sensor: FloatArray,
    torque_sensor: FloatArray,
    body_position: FloatArray,
    body_quat_xyzw: FloatArray,
    mount_translation: FloatArray,
    mount_quat_xyzw: FloatArray,
    object_position: FloatArray,
    wrench_sign: int,
) -> tuple[FloatArray, FloatArray]:
    """The object wrench of sensor readings (module docstring), over component rows.

    Args:
        force_sensor, torque_sensor: ``(3, n)`` message force (N) and torque about the
            sensor origin (N m), sensor axes.
        body_position, body_quat_xyzw: ``(3, n)``, ``(4, n)`` pose of the body carrying
            the sensor, at the wrench stamps.
        mount_translation, mount_quat_xyzw: ``(3,)``, ``(4,)`` sensor frame in the body frame.
        object_position: ``(3, n)`` object body origin in the world at the wrench stamps.
        wrench_sign: +1 or -1 (``docs/config.md``).

    Returns:
        ``force`` (3, n) world axes and ``moment`` (3, n) about the object origin, world axes.
    """
    a_body = matrices_from_quat_rows_xyzw(body_quat_xyzw)
    # s A(q_m): the sign (+-1, exact) rides on the mount; s n = s A_s tau + lever x s A_s f.
    mount = wrench_sign * matrices_from_quats_xyzw(np.asarray(mount_quat_xyzw, np.float64))
    force = _rotate_rows(a_body, mount @ force_sensor)  # A(q_b) (s A(q_m) f) = s A_s f
    torque = _rotate_rows(a_body, mount @ torque_sensor)
    offset = np.asarray(mount_translation, dtype=np.float64)
    lever = body_position + _rotate_rows(a_body, offset) - object_position  # o_s - r_obj
    moment = torque + _cross_rows(lever, force)
    return force, moment


@dataclass(frozen=True, eq=False)
class WrenchTrack:
    """A cleaned (and tared) wrench stream with its gap threshold (ns) and median rate."""

    stream: WrenchStream
    gap_ns: int
    rate_hz: float | None

    @cached_property
    def step_ok(self) -> BoolArray:
        """``(n-1,)`` the steps that are not gaps."""
        return steps_within(self.stream.t_ns, self.gap_ns)

    def reading_rows(self, usable: BoolArray, span: slice = slice(None)) -> FloatArray:
        """``(6, k)`` the message force and torque rows of the samples ``span`` (default
        all), zero where not ``usable`` (``(n,)``, of the whole stream)."""
        force, torque = self.stream.force[span], self.stream.torque[span]
        rows = np.empty((6, force.shape[0]))
        rows[:3] = force.T
        rows[3:] = torque.T
        np.copyto(rows, 0.0, where=~usable[span])
        return rows


@dataclass(frozen=True)
class SensorWrenches:
    """The stage's output on the mocap stamps ``(m,)``.

    ``force``, ``moment``: ``(m, 3)`` the object wrench summed over the sensors (zeros
    where a sensor has no value); ``reading``: ``(k, m, 6)`` each sensor's own message
    force and torque (sensor axes, sign not applied), filtered and resampled the same way;
    ``valid``: ``(k, m)`` where each sensor has a value; ``filtered``: per sensor whether
    the anti-alias low-pass was applied; ``usable``: per sensor how many of its own samples
    had both poses available.
    """

    force: FloatArray
    moment: FloatArray
    reading: FloatArray
    valid: BoolArray
    filtered: tuple[bool, ...]
    usable: tuple[int, ...]


def _same_stamps(a: IntArray, b: IntArray) -> bool:
    return a is b or (a.shape == b.shape and bool(np.array_equal(a, b)))


@dataclass(frozen=True, eq=False)
class SensorGroup:
    """Sensors whose object wrenches are summed and filtered together: the same wrench
    stamps and the same usable samples, hence the same runs.

    ``stamps``: the first member's wrench track (the others' stamps equal its);
    ``members``: the sensors (config indices); ``usable`` (n,): the wrench samples with
    the object's and every member's body pose; ``object_frames`` and ``body_frames``: the
    pose track whose stamps (and gap) locate the object's pose and each member's carrying
    body's pose at the wrench stamps — one track per distinct stamp array, so a member
    whose body is ``object_frames`` shares the object's bracket (:meth:`brackets`).
    """

    stamps: WrenchTrack
    members: tuple[int, ...]
    usable: BoolArray
    object_frames: PoseTrack
    body_frames: tuple[PoseTrack, ...]

    @cached_property
    def step_ok(self) -> BoolArray:
        """``(n-1,)`` the steps inside runs of usable wrench samples."""
        return self.stamps.step_ok & self.usable[:-1] & self.usable[1:]

    def brackets(
        self, span: slice = slice(None), windows: dict[int, PoseTrack] | None = None
    ) -> tuple[Bracket, tuple[Bracket, ...]]:
        """Where the object's pose and each member's body pose fall at the wrench stamps
        ``span`` (default all): each distinct pose track's bracket once. ``windows``:
        per pose track (by ``id``), the window of it to locate the stamps in."""
        t_w = self.stamps.stream.t_ns[span]
        windows = windows or {}
        done: dict[int, Bracket] = {}
        for frames in (self.object_frames, *self.body_frames):
            if id(frames) not in done:
                done[id(frames)] = windows.get(id(frames), frames).bracket(t_w)
        return done[id(self.object_frames)], tuple(done[id(f)] for f in self.body_frames)


def group_sensors(
    wrenches: Sequence[WrenchTrack], bodies: Sequence[PoseTrack | None], obj: PoseTrack
) -> list[SensorGroup]:
    """Where the poses are available at the wrench stamps, and which sensors go together.

    Each distinct (pose stamps, wrench stamps) pair is located once: sensors on one
    wrench clock share the object's, and bodies tracked in the same frames (same stamps
    and gap, e.g. every rigid body of one OptiTrack stream) share one. ``bodies[i]``
    None: sensor ``i`` is on the object. A sensor's usable samples have both poses
    (:func:`~cgi_infer.io.sync.bracket`). Only the masks of usable samples are kept
    here; the brackets themselves are computed block by block (:meth:`SensorGroup.brackets`).
    """
    valid: dict[tuple[int, int], BoolArray] = {}
    clocks: list[WrenchTrack] = []  # one track per distinct wrench stamp array

    def clock(w: WrenchTrack) -> WrenchTrack:
        for c in clocks:
            if c is w or (c.gap_ns == w.gap_ns and _same_stamps(c.stream.t_ns, w.stream.t_ns)):
                return c
        clocks.append(w)
        return w

    frames: list[PoseTrack] = [obj]  # one track per distinct pose stamp array (and gap)

    def canonical(track: PoseTrack) -> PoseTrack:
        for f in frames:
            if f is track or (f.gap_ns == track.gap_ns
                              and _same_stamps(f.stream.t_ns, track.stream.t_ns)):
                return f
        frames.append(track)
        return track

    def valid_at(track: PoseTrack, w: WrenchTrack) -> BoolArray:
        key = (id(track), id(w))
        if key not in valid:
            valid[key] = bracket_valid(track.stream.t_ns, w.stream.t_ns, track.step_ok)
        return valid[key]

    groups: list[SensorGroup] = []
    for i, (wrench, body) in enumerate(zip(wrenches, bodies, strict=True)):
        w = clock(wrench)
        body_frames = obj if body is None else canonical(body)
        obj_ok = valid_at(obj, w)
        usable = obj_ok if body_frames is obj else obj_ok & valid_at(body_frames, w)
        for j, g in enumerate(groups):
            if g.stamps is w and np.array_equal(g.usable, usable):
                groups[j] = SensorGroup(w, (*g.members, i), g.usable, obj,
                                        (*g.body_frames, body_frames))
                break
        else:
            groups.append(SensorGroup(w, (i,), usable, obj, (body_frames,)))
    return groups


def group_object_wrench(
    group: SensorGroup,
    sensors: Sequence[SensorConfig],
    wrenches: Sequence[WrenchTrack],
    bodies: Sequence[PoseTrack | None],
    obj: PoseTrack,
    threads: int = 1,
    span: slice = slice(None),
) -> FloatArray:
    """``(6, k)`` the group's object force and moment rows summed over its members at its
    wrench stamps ``span`` (a slice of steps 1; default all; zero where not usable),
    block by block of samples (``threads`` > 1: the blocks in that many threads).

    A member's lever ``o_s - r_obj`` comes from the interpolated position difference
    ``r_b - r_obj`` when its body shares the object's bracket (one interpolation).
    """
    total = len(group.stamps.stream)
    first, stop, _ = span.indices(total)
    n = max(stop - first, 0)
    out = np.zeros((6, n))
    windows: dict[int, PoseTrack] = {}
    if 0 < n < total:  # a block: the poses that bracket its stamps only (bounded caches)
        t_w = group.stamps.stream.t_ns
        for i, frames in zip(group.members, group.body_frames, strict=True):
            for track, like in ((obj, group.object_frames), (bodies[i] or obj, frames)):
                if id(track) not in windows:
                    windows[id(track)] = track.window(int(t_w[first]), int(t_w[stop - 1]))
                if id(like) not in windows:
                    windows[id(like)] = like.window(int(t_w[first]), int(t_w[stop - 1]))
    object_at, body_ats = group.brackets(slice(first, first + n), windows)
    usable = group.usable[first:first + n]
    obj = windows.get(id(obj), obj)
    members = []
    for i, body_at in zip(group.members, body_ats, strict=True):
        carrier = bodies[i]
        # a sensor on the object is carried by it
        body = obj if carrier is None else windows.get(id(carrier), carrier)
        # r_b - r_obj at the pose stamps, when both are interpolated alike (None: apart).
        relative = (np.zeros((3, 1)) if body is obj else
                    body.position_rows - obj.position_rows if body_at is object_at
                    else None)
        members.append((i, body, body_at, relative))
    need_obj = any(relative is None for *_, relative in members)

    def transfer(c0: int) -> None:
        block = slice(c0, min(c0 + _BLOCK, n))
        source = slice(first + c0, first + min(c0 + _BLOCK, n))  # in the whole stream
        keep = usable[block]
        obj_pos = obj.position_at(object_at[block]) if need_obj else np.zeros((3, 1))
        for i, body, body_at, relative in members:
            sensor, stream = sensors[i], wrenches[i].stream
            part = body_at[block]
            if relative is None:
                base, origin = body.position_at(part), obj_pos
            else:
                base = relative if relative.shape[1] == 1 else part.linear_rows(relative)
                origin = np.zeros((3, 1))
            force, moment = object_wrench_rows(
                stream.force[source].T, stream.torque[source].T, base,
                body.quat_rows_at(part), sensor.mount_translation, sensor.mount_quat_xyzw,
                origin, sensor.wrench_sign)
            np.add(out[:3, block], force, out=out[:3, block], where=keep)
            np.add(out[3:, block], moment, out=out[3:, block], where=keep)

    starts = range(0, n, _BLOCK)
    if threads > 1 and len(starts) > 1:  # numpy releases the GIL on these block arrays
        with ThreadPoolExecutor(max_workers=threads) as pool:
            list(pool.map(transfer, starts))
    else:
        for c0 in starts:
            transfer(c0)
    return out


def filter_resample(
    rows: FloatArray, sos: FloatArray | None, step_ok: BoolArray, to_mocap: Bracket,
    owned: bool = False,
) -> FloatArray:
    """``(k, n)`` rows at the wrench stamps, low-passed (``sos``; None: not) per run of
    ``step_ok`` and linearly resampled at the queries of ``to_mocap`` -> ``(k, m)``.
    ``owned``: the rows are a temporary the filter may overwrite."""
    if sos is not None:
        rows = filtfilt_rows(sos, rows, step_ok, in_place=owned)
    return to_mocap.linear_rows(rows)


#: Wrench samples of each stream per synchronisation block (4.4 minutes at 1 kHz): a
#: longer recording is brought onto the mocap stamps block by block of those stamps
#: (:func:`sensors_on_mocap`), so its 1 kHz temporaries are bounded by a block, not by
#: the recording; a recording whose every wrench stream is at most this long is one
#: block (the whole-array computation, bit for bit).
SYNC_BLOCK_SAMPLES = 1 << 18
#: The zero-phase filter's transient at a block's cut edge decays to this fraction of
#: its size before it reaches the block's own samples (:func:`edge_margin`).
EDGE_DECAY = 1e-20


def edge_margin(sos: FloatArray | None) -> int:
    """Wrench samples of overlap a block needs on either side so that the filter's
    transient from a cut edge has decayed by :data:`EDGE_DECAY`: 1.1 x ``ln(EDGE_DECAY)
    / ln(r)`` for ``r`` the largest pole radius of ``sos`` (the slowest mode of the
    impulse response decays as ``r^k``; the tenth more covers the modes' weights, a
    little above the response's peak), plus the filter's order; 0 without a filter
    (linear resampling needs no neighbours beyond the bracketing pair)."""
    if sos is None:
        return 0
    radius = max(float(np.max(np.abs(np.roots(section[3:])))) for section in sos)
    if not radius < 1.0:  # not a stable filter: no finite margin, one block
        return 1 << 62
    order = 2 * int(sos.shape[0])
    if radius == 0.0:
        return order
    return int(np.ceil(1.1 * np.log(EDGE_DECAY) / np.log(radius))) + order


def sync_blocks(t_mocap: IntArray, stamps: Sequence[IntArray],
                block_samples: int = SYNC_BLOCK_SAMPLES) -> list[tuple[int, int]]:
    """``[(m0, m1), ...]``: the mocap sample ranges of the synchronisation blocks, which
    partition ``t_mocap`` (m,). One block when every wrench stream of ``stamps`` has at
    most ``block_samples`` samples; else ``ceil(n / block_samples)`` blocks for ``n``
    the longest stream's length, cut at the mocap stamps where that stream's samples
    are split evenly (so each block holds about ``n / blocks`` of them)."""
    m = int(np.asarray(t_mocap).size)
    longest = max(stamps, key=len, default=np.zeros(0, dtype=np.int64))
    count = -(-len(longest) // max(int(block_samples), 1))
    if count <= 1 or m < 2:
        return [(0, m)]
    cuts = np.asarray(longest)[(np.arange(1, count) * len(longest)) // count]
    edges = np.unique(np.concatenate(([0], np.searchsorted(t_mocap, cuts), [m])))
    return [(int(a), int(b)) for a, b in pairwise(edges.tolist())]


#: A filter job of a block: the group, the sensor (None: the group's object wrench), its
#: wrench samples, the block's mocap samples and the rows (None: the sensor's readings).
_Job = tuple[SensorGroup, int | None, slice, int, int, FloatArray | None]


def sensors_on_mocap(
    sensors: Sequence[SensorConfig],
    wrenches: Sequence[WrenchTrack],
    bodies: Sequence[PoseTrack | None],
    obj: PoseTrack,
    t_mocap: IntArray,
    cutoff_hz: float,
    threads: int = 1,
    block_samples: int = SYNC_BLOCK_SAMPLES,
) -> SensorWrenches:
    """Move every sensor's cleaned wrench stream to the object and onto ``t_mocap``.

    ``wrenches[i]`` and ``bodies[i]`` belong to ``sensors[i]`` (at least one; ``bodies[i]``
    None: the sensor is on the object, whose pose is used). Body and object poses are
    interpolated to the WRENCH stamps (:func:`group_sensors`), the readings transformed
    (:func:`group_object_wrench`), low-passed at ``cutoff_hz`` together with the raw
    readings (zero phase, per run of usable wrench samples;
    :func:`~cgi_infer.io.sync.lowpass_sos` says when at all) and linearly resampled onto
    the mocap stamps (:func:`filter_resample`). A mocap stamp gets no value from a sensor
    when it is not inside a run of that sensor's usable wrench samples. Each stream's gaps
    are its own. ``threads`` > 1 moves the blocks of samples and filters the groups' and
    sensors' rows in that many threads.

    In time blocks (:func:`sync_blocks`, ``block_samples``): each block of mocap stamps
    takes the wrench samples that bracket them plus :func:`edge_margin` samples either
    side (the filter runs over them; what a run cut at the overlap's edge gets wrong has
    decayed by :data:`EDGE_DECAY` where the block's stamps are), so the result is the
    whole-array one to rounding, and exactly it for a recording of one block.
    """
    groups = group_sensors(wrenches, bodies, obj)
    group_of = {i: g for g in groups for i in g.members}
    t_mocap = np.asarray(t_mocap, dtype=np.int64)
    to_mocap = {id(g): bracket(g.stamps.stream.t_ns, t_mocap, g.step_ok, g.usable)
                for g in groups}
    sos = {id(g): lowpass_sos(g.stamps.rate_hz, cutoff_hz) for g in groups}
    margin = {id(g): edge_margin(sos[id(g)]) for g in groups}
    blocks = sync_blocks(t_mocap, [g.stamps.stream.t_ns for g in groups], block_samples)
    m = t_mocap.size
    total = np.zeros((6, m))
    reading = np.zeros((len(sensors), m, 6))

    def span_of(g: SensorGroup, m0: int, m1: int) -> slice:
        """The wrench samples block ``m0:m1`` needs: those bracketing its stamps and the
        filter's margin either side (all of them for one block)."""
        n = len(g.stamps.stream)
        if len(blocks) == 1:
            return slice(0, n)
        lower = to_mocap[id(g)].lower
        return slice(max(int(lower[m0]) - margin[id(g)], 0),
                     min(int(lower[m1 - 1]) + 2 + margin[id(g)], n))

    def run(job: _Job) -> FloatArray:
        """Filter and resample a group's object wrench (None) or a sensor's readings."""
        g, i, span, m0, m1, values = job
        if values is None:
            assert i is not None
            values = wrenches[i].reading_rows(g.usable, span)
        br = to_mocap[id(g)][m0:m1]
        local = Bracket(br.lower - span.start, br.fraction, br.valid)
        step_ok = g.step_ok[span.start:max(span.stop - 1, span.start)]
        return filter_resample(values, sos[id(g)], step_ok, local, owned=True)

    pool = (ThreadPoolExecutor(max_workers=min(threads, len(groups) + len(sensors)))
            if threads > 1 else None)
    try:
        for m0, m1 in blocks:
            spans = {id(g): span_of(g, m0, m1) for g in groups}
            jobs: list[_Job] = [(g, None, spans[id(g)], m0, m1,
                                  group_object_wrench(g, sensors, wrenches, bodies, obj,
                                                      threads, spans[id(g)]))
                                 for g in groups]
            jobs += [(group_of[i], i, spans[id(group_of[i])], m0, m1, None)
                     for i in range(len(sensors))]
            done = (list(pool.map(run, jobs)) if pool is not None
                    else [run(job) for job in jobs])
            del jobs
            for resampled in done[:len(groups)]:
                total[:, m0:m1] += resampled
            for i, resampled in enumerate(done[len(groups):]):
                reading[i, m0:m1] = resampled.T
            del done
    finally:
        if pool is not None:
            pool.shutdown()
    return SensorWrenches(
        force=total[:3].T.copy(), moment=total[3:].T.copy(),
        reading=reading,
        valid=np.stack([to_mocap[id(group_of[i])].valid for i in range(len(sensors))]),
        filtered=tuple(sos[id(group_of[i])] is not None for i in range(len(sensors))),
        usable=tuple(int(np.count_nonzero(group_of[i].usable)) for i in range(len(sensors))),
    )


def sensor_readings(
    sensors: Sequence[SensorConfig],
    bodies: Sequence[PoseTrack | None],
    obj: PoseTrack,
    separate: Sequence[bool],
    wrenches: SensorWrenches,
) -> SensorReadings:
    """Each sensor's own reading and its frame in the world on the object's stamps."""
    t_ns = obj.stream.t_ns
    rotations, origins = [], []
    for sensor, body in zip(sensors, bodies, strict=True):
        if body is None:
            pos, quat = obj.stream.position, obj.stream.quat_xyzw
        else:
            br = body.bracket(t_ns)
            pos = body.position_at(br).T
            quat = np.zeros((t_ns.size, 4))
            quat[:, 3] = 1.0  # identity where the body has no pose (those samples are dropped)
            quat[br.valid] = body.quat_rows_at(br).T[br.valid]
        a_body = matrices_from_quats_xyzw(quat)
        rotations.append(a_body @ matrices_from_quats_xyzw(sensor.mount_quat_xyzw))
        t_m = np.asarray(sensor.mount_translation, dtype=np.float64)
        origins.append(pos + (a_body[:, :, 0] * t_m[0] + a_body[:, :, 1] * t_m[1]
                              + a_body[:, :, 2] * t_m[2]))
    return SensorReadings(
        names=tuple(s.name for s in sensors),
        wrench=wrenches.reading,
        separate=tuple(separate),
        rotation=np.stack(rotations),
        origin=np.stack(origins),
        sign=tuple(int(s.wrench_sign) for s in sensors),
    )
