"""Synchronisation of decoded streams: stamp checks, gaps, interpolation, filtering.

Everything works on columnar arrays and is vectorised over samples; the only Python
loops run over contiguous *runs* (a handful per recording), never over samples.

Conventions: stamps are int64 nanoseconds; quaternions are stored x, y, z, w; a
"step" is the interval between two consecutive stamps of a stream, and a *run* is a
maximal sequence of samples joined by acceptable steps (``step_ok``). Values are never
interpolated across a step that is not acceptable (a mocap gap longer than
``SyncOptions.max_gap_s``, or a sample that has no value).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from cgi_infer.core.rotations import (
    angular_velocities_from_quat_derivatives_xyzw,
    continuous_quats_xyzw,
    slerp_quats_xyzw,
)
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.streams import PoseStream, WrenchStream

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
IndexArray = NDArray[np.intp]

STAMP_MODES = ("repair", "reject")
_NS = 1e-9  # seconds per nanosecond
_LOWPASS_ORDER = 4  # Butterworth order (applied forwards and backwards: zero phase)


@dataclass(frozen=True)
class SyncOptions:
    """How streams are cleaned and synchronised (the ``sync:`` section of a tool config).

    Attributes:
        max_gap_s: a mocap (or wrench) step longer than this (s) is a gap; nothing is
            interpolated across it and the samples on either side belong to different runs.
        wrench_lowpass_hz: cutoff (Hz) of the zero-phase Butterworth anti-aliasing filter
            applied to the wrench streams before they are resampled onto the mocap stamps;
            None = 0.4 x the mocap rate. Not applied when it is at or above 0.45 x the
            wrench stream's own rate (nothing to remove).
        velocity_window_s: length (s) of the Savitzky-Golay window used to differentiate
            positions and quaternions; runs shorter than the window are excluded.
        velocity_polyorder: polynomial order of the Savitzky-Golay fit (>= 1).
        stamps: "repair" (stable sort, drop duplicate stamps, counted in the summary) or
            "reject" (a non-monotonic or duplicate stamp is an error).
        tare_s: subtract each sensor's mean reading over the first ``tare_s`` seconds of
            its stream (in the sensor frame) — for recordings that start unloaded, e.g.
            tongs open, and sensors that were not tared before recording. 0 = off.
    """

    max_gap_s: float = 0.05
    wrench_lowpass_hz: float | None = None
    velocity_window_s: float = 0.1
    velocity_polyorder: int = 2
    stamps: str = "repair"
    tare_s: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.tare_s) and self.tare_s >= 0):
            raise ValueError(f"tare_s: must be zero or a positive number (got {self.tare_s})")
        if not (np.isfinite(self.max_gap_s) and self.max_gap_s > 0):
            raise ValueError(f"max_gap_s: must be a positive number (got {self.max_gap_s})")
        cutoff = self.wrench_lowpass_hz
        if cutoff is not None and not (np.isfinite(cutoff) and cutoff > 0):
            raise ValueError(f"wrench_lowpass_hz: must be positive or null (got {cutoff})")
        if not (np.isfinite(self.velocity_window_s) and self.velocity_window_s > 0):
            raise ValueError(
                f"velocity_window_s: must be a positive number (got {self.velocity_window_s})"
            )
        if self.velocity_polyorder < 1:
            raise ValueError(f"velocity_polyorder: must be >= 1 (got {self.velocity_polyorder})")
        if self.stamps not in STAMP_MODES:
            raise ValueError(f"stamps: must be 'repair' or 'reject' (got {self.stamps!r})")

    @property
    def max_gap_ns(self) -> int:
        """``max_gap_s`` in integer nanoseconds."""
        return round(self.max_gap_s * 1e9)


@dataclass(frozen=True)
class StampRepair:
    """The outcome of :func:`repair_stamps`.

    ``order`` indexes the original arrays: ``t_ns[order]`` is strictly increasing.
    ``reordered`` counts the steps that went backwards in the original order;
    ``duplicates`` the samples dropped because their stamp repeated an earlier one.
    """

    order: IndexArray
    reordered: int
    duplicates: int


def _where(file: str, topic: str) -> str:
    return f"{file}: {topic}"


def stamp_text(t_ns: int) -> str:
    """A stamp as exact decimal seconds, e.g. ``1700000000.050000000 s``."""
    t = int(t_ns)
    sign = "-" if t < 0 else ""
    sec, frac = divmod(abs(t), 1_000_000_000)
    return f"{sign}{sec}.{frac:09d} s"


def repair_stamps(t_ns: IntArray, mode: str, file: str, topic: str) -> StampRepair:
    """Check that ``t_ns`` (n,) is strictly increasing; repair or reject it.

    ``mode`` "repair": stable sort, then keep the first sample of each repeated stamp.
    ``mode`` "reject": raise :class:`RecordingError` (naming ``file`` and ``topic``, the
    first offending index and its time) on any backwards or repeated stamp.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    steps = np.diff(t)
    backwards = np.flatnonzero(steps < 0)
    repeated = np.flatnonzero(steps == 0)
    if mode == "reject" and (backwards.size or repeated.size):
        bad = int(min(backwards[0] if backwards.size else t.size,
                      repeated[0] if repeated.size else t.size)) + 1
        kind = "non-monotonic" if backwards.size and backwards[0] + 1 == bad else "duplicate"
        raise RecordingError(
            f"{_where(file, topic)}: {kind} stamp at index {bad} (t = {stamp_text(t[bad])}); "
            f"{backwards.size} backwards and {repeated.size} repeated steps "
            "(set sync.stamps: repair to sort them)"
        )
    order = np.argsort(t, kind="stable")
    keep = np.ones(order.size, dtype=bool)
    keep[1:] = np.diff(t[order]) != 0
    return StampRepair(
        order=order[keep], reordered=int(backwards.size), duplicates=int(order.size - keep.sum())
    )


def check_finite_rows(
    t_ns: IntArray, fields: dict[str, FloatArray], file: str, topic: str
) -> None:
    """Raise :class:`RecordingError` at the first sample where any field is NaN or inf.

    ``fields``: name -> ``(n, k)`` arrays in message order. The message names the file,
    topic, field, the message index and its stamp.
    """
    for name, values in fields.items():
        bad = ~np.all(np.isfinite(values), axis=1)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise RecordingError(
                f"{_where(file, topic)}: non-finite {name} at message {i} "
                f"(t = {stamp_text(t_ns[i])})"
            )


def clean_pose_stream(stream: PoseStream, mode: str, file: str) -> tuple[PoseStream, StampRepair]:
    """Validate and tidy a pose stream.

    Rejects non-finite fields and all-zero quaternions (:class:`RecordingError` naming
    the topic and the first bad message), repairs or rejects the stamps, normalises the
    quaternions and makes their signs continuous (neighbours have a positive dot).
    """
    check_finite_rows(
        stream.t_ns, {"position": stream.position, "orientation": stream.quat_xyzw},
        file, stream.topic,
    )
    norm = np.linalg.norm(stream.quat_xyzw, axis=1)
    zero = norm < 1e-12
    if np.any(zero):
        i = int(np.argmax(zero))
        raise RecordingError(
            f"{_where(file, stream.topic)}: zero-length quaternion at message {i} "
            f"(t = {stamp_text(stream.t_ns[i])})"
        )
    rep = repair_stamps(stream.t_ns, mode, file, stream.topic)
    quat = stream.quat_xyzw[rep.order] / norm[rep.order, None]
    cleaned = PoseStream(
        topic=stream.topic,
        t_ns=np.asarray(stream.t_ns, dtype=np.int64)[rep.order],
        position=np.asarray(stream.position, dtype=np.float64)[rep.order],
        quat_xyzw=continuous_quats_xyzw(quat),
        frame_id=stream.frame_id,
        child_frame_id=stream.child_frame_id,
    )
    return cleaned, rep


def clean_wrench_stream(
    stream: WrenchStream, mode: str, file: str
) -> tuple[WrenchStream, StampRepair]:
    """Reject non-finite wrenches, repair or reject the stamps (see :func:`repair_stamps`)."""
    check_finite_rows(
        stream.t_ns, {"force": stream.force, "torque": stream.torque}, file, stream.topic
    )
    rep = repair_stamps(stream.t_ns, mode, file, stream.topic)
    cleaned = WrenchStream(
        topic=stream.topic,
        t_ns=np.asarray(stream.t_ns, dtype=np.int64)[rep.order],
        force=np.asarray(stream.force, dtype=np.float64)[rep.order],
        torque=np.asarray(stream.torque, dtype=np.float64)[rep.order],
        frame_id=stream.frame_id,
    )
    return cleaned, rep


def steps_within(t_ns: IntArray, max_gap_ns: int) -> BoolArray:
    """``(n-1,)``: True where the step ``t[i+1] - t[i]`` is at most ``max_gap_ns``."""
    return np.diff(np.asarray(t_ns, dtype=np.int64)) <= max_gap_ns


def run_ids(step_ok: BoolArray) -> IndexArray:
    """``(n,)`` run number of each sample given the ``(n-1,)`` acceptable steps."""
    ids = np.zeros(step_ok.size + 1, dtype=np.intp)
    ids[1:] = np.cumsum(~step_ok)
    return ids


def run_bounds(step_ok: BoolArray) -> tuple[IndexArray, IndexArray]:
    """``(starts, stops)`` of the runs (stop exclusive) given the ``(n-1,)`` acceptable steps."""
    breaks = np.flatnonzero(~step_ok) + 1
    starts = np.concatenate(([0], breaks)).astype(np.intp)
    stops = np.concatenate((breaks, [step_ok.size + 1])).astype(np.intp)
    return starts, stops


def median_rate_hz(t_ns: IntArray) -> float | None:
    """The median sample rate (Hz) of a stream, None with fewer than two samples."""
    steps = np.diff(np.asarray(t_ns, dtype=np.int64))
    steps = steps[steps > 0]
    if steps.size == 0:
        return None
    return 1.0 / (float(np.median(steps)) * _NS)


@dataclass(frozen=True)
class Bracket:
    """Where query stamps fall in a source stream (see :func:`bracket`).

    ``lower`` (m,) index of the source sample at or before each query, ``fraction`` (m,)
    in [0, 1] towards ``lower + 1``, ``valid`` (m,) whether the query has a value.
    """

    lower: IndexArray
    fraction: FloatArray
    valid: BoolArray

    def linear(self, values: FloatArray) -> FloatArray:
        """Linear interpolation of ``(n, k)`` source values at the queries -> ``(m, k)``.

        Exact at the source stamps (fraction 0 or 1). Invalid queries hold zeros.
        """
        if values.shape[0] < 2:
            out = np.zeros((self.lower.size, values.shape[1]))
            out[self.valid] = values[0]
            return out
        f = self.fraction[:, None]
        out = (1.0 - f) * values[self.lower] + f * values[self.lower + 1]
        out[~self.valid] = 0.0
        return out


def bracket(
    t_src: IntArray, t_query: IntArray, step_ok: BoolArray, sample_ok: BoolArray | None = None
) -> Bracket:
    """Locate ``t_query`` (m,) in the strictly increasing ``t_src`` (n,).

    A query has a value when it lies inside ``[t_src[0], t_src[-1]]`` and either hits a
    source stamp exactly (of a sample with ``sample_ok`` (n,) True; default all) or lies
    inside a step with ``step_ok`` (n-1,) True.
    """
    t_src = np.asarray(t_src, dtype=np.int64)
    t_query = np.asarray(t_query, dtype=np.int64)
    n = t_src.size
    ok = np.ones(n, dtype=bool) if sample_ok is None else sample_ok
    if n < 2:
        valid = (t_query == t_src[0]) & ok[0] if n == 1 else np.zeros(t_query.size, dtype=bool)
        return Bracket(np.zeros(t_query.size, dtype=np.intp), np.zeros(t_query.size), valid)
    lower = np.clip(np.searchsorted(t_src, t_query, side="right") - 1, 0, n - 2).astype(np.intp)
    t0 = t_src[lower]
    t1 = t_src[lower + 1]
    fraction = np.clip((t_query - t0).astype(np.float64) / (t1 - t0).astype(np.float64), 0, 1)
    inside = (t_query >= t_src[0]) & (t_query <= t_src[-1])
    exact = ((t_query == t0) & ok[lower]) | ((t_query == t1) & ok[lower + 1])
    valid = inside & (step_ok[lower] | exact)
    return Bracket(lower, fraction, valid)


def interpolate_poses(
    stream: PoseStream, t_query: IntArray, max_gap_ns: int
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Poses of a cleaned stream at ``t_query`` (m,): linear position, slerp rotation.

    Returns ``position`` (m, 3), ``quat_xyzw`` (m, 4) and ``valid`` (m,). Queries outside
    the stream or inside a gap longer than ``max_gap_ns`` are invalid (identity pose).
    """
    br = bracket(stream.t_ns, t_query, steps_within(stream.t_ns, max_gap_ns))
    position = br.linear(stream.position)
    quat = np.zeros((t_query.size, 4))
    quat[:, 3] = 1.0
    if len(stream) >= 2:
        q = slerp_quats_xyzw(
            stream.quat_xyzw[br.lower], stream.quat_xyzw[br.lower + 1], br.fraction
        )
        quat[br.valid] = q[br.valid]
    elif len(stream) == 1:
        quat[br.valid] = stream.quat_xyzw[0]
    return position, quat, br.valid


def lowpass_runs(
    t_ns: IntArray, values: FloatArray, step_ok: BoolArray, cutoff_hz: float
) -> tuple[FloatArray, bool]:
    """Zero-phase Butterworth low-pass of ``(n, k)`` values, run by run.

    The sample rate is the stream's median rate. Returns the filtered values and whether
    a filter was applied (False when the cutoff is at or above 0.45 x the rate, where the
    stream holds nothing to remove). Short runs use a shortened edge padding.
    """
    rate = median_rate_hz(t_ns)
    if rate is None or cutoff_hz >= 0.45 * rate:
        return values.copy(), False
    sos = signal.butter(_LOWPASS_ORDER, cutoff_hz, btype="low", fs=rate, output="sos")
    default_pad = 3 * (2 * len(sos) + 1)
    out = values.copy()
    starts, stops = run_bounds(step_ok)
    for start, stop in zip(starts, stops, strict=True):
        if stop - start < 2:
            continue
        pad = min(default_pad, int(stop - start) - 1)
        out[start:stop] = signal.sosfiltfilt(sos, values[start:stop], axis=0, padlen=pad)
    return out, True


def savgol_window(t_ns: IntArray, window_s: float, polyorder: int) -> int:
    """The odd Savitzky-Golay window length (samples) spanning ``window_s`` at the median rate."""
    rate = median_rate_hz(t_ns) or 1.0
    half = max(round(0.5 * window_s * rate), 1)
    length = 2 * half + 1
    minimum = polyorder + 1 + polyorder % 2  # odd and longer than the polynomial order
    return max(length, minimum)


def savgol_derivatives(
    t_ns: IntArray,
    values: FloatArray,
    step_ok: BoolArray,
    window: int,
    polyorder: int,
    chunk: int = 8192,
) -> tuple[FloatArray, BoolArray]:
    """Smoothing first derivatives of ``(n, k)`` values (per second), run by run.

    The Savitzky-Golay estimate, generalised to the true stamps: at each sample a
    polynomial of degree ``polyorder`` is fitted by least squares to the ``window``
    samples of its run centred on it (shifted inwards at the run ends, like
    ``scipy.signal.savgol_filter(mode="interp")``), and its slope at the sample's own
    stamp is returned. With uniform stamps this is exactly Savitzky-Golay; frames dropped
    inside a run (a step under ``max_gap_s``) are handled correctly.

    Returns ``derivative`` (n, k) and ``valid`` (n,): False for samples in runs shorter
    than ``window`` (their derivative is zero).
    """
    t = np.asarray(t_ns, dtype=np.int64)
    n = t.size
    deriv = np.zeros(values.shape)
    starts, stops = run_bounds(step_ok) if n else (np.zeros(0, np.intp), np.zeros(0, np.intp))
    ids = run_ids(step_ok) if n else np.zeros(0, np.intp)
    lengths = stops - starts
    valid = lengths[ids] >= window if n else np.zeros(0, dtype=bool)
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        return deriv, valid
    half = window // 2
    first = np.clip(idx - half, starts[ids[idx]], stops[ids[idx]] - window)
    offsets = np.arange(window)
    scale = float(np.median(np.diff(t))) * half * _NS
    powers = np.arange(polyorder + 1)
    for c0 in range(0, idx.size, chunk):
        centre = idx[c0:c0 + chunk]
        win = first[c0:c0 + chunk, None] + offsets  # (m, w)
        tau = (t[win] - t[centre, None]).astype(np.float64) * _NS / scale
        vander = tau[..., None] ** powers  # (m, w, p+1)
        gram = np.einsum("mwi,mwj->mij", vander, vander)
        # Row 1 of (V^T V)^-1 V^T: the weights giving the slope at tau = 0.
        coeffs = np.linalg.solve(gram, np.swapaxes(vander, 1, 2))  # (m, p+1, w)
        deriv[centre] = np.einsum("mw,mwk->mk", coeffs[:, 1, :], values[win]) / scale
    return deriv, valid


def pose_velocities(
    stream: PoseStream, options: SyncOptions
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Linear and world angular velocities of a cleaned (sign-continuous) pose stream.

    ``v = dr/dt`` and ``omega = 2 E(q) qdot`` with both derivatives from
    :func:`savgol_derivatives` over the runs split at gaps longer than ``max_gap_s``.
    Returns ``velocity`` (n, 3), ``angular_velocity`` (n, 3) and ``valid`` (n,).
    """
    step_ok = steps_within(stream.t_ns, options.max_gap_ns)
    window = savgol_window(stream.t_ns, options.velocity_window_s, options.velocity_polyorder)
    columns = np.concatenate([stream.position, stream.quat_xyzw], axis=1)
    deriv, valid = savgol_derivatives(
        stream.t_ns, columns, step_ok, window, options.velocity_polyorder
    )
    omega = angular_velocities_from_quat_derivatives_xyzw(stream.quat_xyzw, deriv[:, 3:])
    return deriv[:, :3], omega, valid
