"""Synchronisation of decoded streams: stamp checks, gaps, interpolation, filtering.

Everything works on columnar arrays and is vectorised over samples; the only Python
loops run over contiguous *runs* (a handful per recording), fixed-size blocks of samples
or rows (bounded temporaries) and the few terms of a formula, never over samples.

Conventions: stamps are int64 nanoseconds; quaternions are stored x, y, z, w; a
"step" is the interval between two consecutive stamps of a stream, and a *run* is a
maximal sequence of samples joined by acceptable steps (``step_ok``). Values are never
interpolated across a step that is not acceptable (a gap: a step longer than
:func:`gap_ns` of its stream, or a sample that has no value).

Gaps are relative to each stream's own rate: by default a step is a gap when it is longer
than ``max(MIN_GAP_S, GAP_FACTOR x the stream's median step)`` (``SyncOptions.max_gap_s``
overrides this with one absolute threshold for every stream).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from cgi_infer.core.arrays import BoolArray, FloatArray, IntArray
from cgi_infer.core.rotations import (
    angular_velocities_from_quat_derivatives_xyzw,
    continuous_quats_xyzw,
)
from cgi_infer.errors import show
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.streams import PoseStream, WrenchStream

IndexArray = NDArray[np.intp]

STAMP_MODES = ("repair", "reject")
_NS = 1e-9  # seconds per nanosecond
_LOWPASS_ORDER = 4  # Butterworth order (applied forwards and backwards: zero phase)

# Gaps (SyncOptions.max_gap_s = None): a step longer than max(MIN_GAP_S, GAP_FACTOR x the
# stream's median step) is a gap. 4 steps: a 27 Hz stream's occasional 90 ms step (2.4
# periods) or a dropped frame or two are not gaps; a 2 Hz stream's 0.5 s steps are not.
GAP_FACTOR = 4.0
MIN_GAP_S = 0.05

# Pose outliers (see pose_outliers).
OUTLIER_WINDOW = 5  # samples of the centred running median
OUTLIER_K = 8.0  # departure threshold in robust noise standard deviations ...
OUTLIER_MIN_POSITION_M = 0.005  # ... but at least 5 mm ...
OUTLIER_MIN_ANGLE_RAD = float(np.deg2rad(3.0))  # ... and 3 degrees
OUTLIER_MOTION_FACTOR = 1.0  # x how far the running median moves within the window
OUTLIER_CURVATURE_FACTOR = 4.0  # x the local curvature term |x''| h^2 of the clean samples
OUTLIER_CURVATURE_SPAN = 9  # clean samples whose median curvature is the local one
_MAD_TO_SD = 1.4826  # standard deviation / median absolute deviation of a normal
_CHUNK = 1 << 16  # samples per block of the running medians (bounded temporaries)
_FILTER_ROWS = 3  # rows filtered at once (each pass copies them: bounded temporaries)


@dataclass(frozen=True)
class SyncOptions:
    """How streams are cleaned and synchronised (the ``sync:`` section of a tool config).

    Attributes:
        max_gap_s: a mocap (or wrench) step longer than this (s) is a gap; nothing is
            interpolated across it and the samples on either side belong to different runs.
            None (the default): relative to each stream's own rate, a step longer than
            ``max(MIN_GAP_S, GAP_FACTOR x the stream's median step)`` (0.05 s, 4 steps) is
            a gap (see :func:`gap_ns`).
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
        pose_outliers: detect single- and double-frame pose outliers (position jumps,
            orientation flips) and drop them like dropouts (see :func:`pose_outliers`).
    """

    max_gap_s: float | None = None
    wrench_lowpass_hz: float | None = None
    velocity_window_s: float = 0.1
    velocity_polyorder: int = 2
    stamps: str = "repair"
    tare_s: float = 0.0
    pose_outliers: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.tare_s) and self.tare_s >= 0):
            raise ValueError(f"tare_s: must be zero or a positive number (got {self.tare_s})")
        gap = self.max_gap_s
        if gap is not None and not (np.isfinite(gap) and gap > 0):
            raise ValueError(f"max_gap_s: must be a positive number or null (got {gap})")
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


def median_rows(values: NDArray[Any]) -> FloatArray:
    """``np.median(values, axis=-1)`` of finite values, by one partition per row.

    The same numbers (the middle value, or the mean of the two middle ones), without
    ``np.median``'s overheads; values that are not all finite go to ``np.median``.
    """
    v = np.asarray(values)
    n = v.shape[-1]
    if n == 0 or (v.dtype.kind == "f" and not np.isfinite(v).all()):
        out: FloatArray = np.median(v, axis=-1)
        return out
    half = n // 2
    if n % 2:
        return np.partition(v, half, axis=-1)[..., half].astype(np.float64)
    part = np.partition(v, (half - 1, half), axis=-1)
    lo = part[..., half - 1].astype(np.float64)
    hi = part[..., half].astype(np.float64)
    mid: FloatArray = (lo + hi) / 2.0
    return mid


def median_step_ns(t_ns: IntArray) -> float | None:
    """The median of the positive steps (ns) of stamps ``t_ns``; None without one."""
    steps = np.diff(np.asarray(t_ns, dtype=np.int64))
    steps = steps[steps > 0]
    return float(median_rows(steps)) if steps.size else None


def gap_ns(t_ns: IntArray, options: SyncOptions, median_step: float | None = None) -> int:
    """The gap threshold (ns) of the stream with stamps ``t_ns``: longer steps are gaps.

    ``options.max_gap_s`` when set; otherwise ``max(MIN_GAP_S, GAP_FACTOR x the median
    step)`` of the stream's positive steps (``MIN_GAP_S`` with fewer than two stamps).
    ``median_step``: that median when known (:func:`median_step_ns`).
    """
    if options.max_gap_s is not None:
        return round(options.max_gap_s * 1e9)
    step = median_step_ns(t_ns) if median_step is None else median_step
    floor = round(MIN_GAP_S * 1e9)
    if step is None:
        return floor
    return max(floor, round(GAP_FACTOR * step))


def _timing(t_ns: IntArray, options: SyncOptions) -> dict[str, Any]:
    """The :class:`Cleaning` fields ``gap_ns`` and ``rate_hz`` of cleaned stamps."""
    step = median_step_ns(t_ns)
    return {"gap_ns": gap_ns(t_ns, options, step),
            "rate_hz": None if step is None else 1.0 / (step * _NS)}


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
    return f"{show(file)}: {show(topic)}"


def stamp_text(t_ns: int) -> str:
    """A stamp as exact decimal seconds, e.g. ``1700000000.050000000 s``."""
    t = int(t_ns)
    sign = "-" if t < 0 else ""
    sec, frac = divmod(abs(t), 1_000_000_000)
    return f"{sign}{sec}.{frac:09d} s"


def repair_stamps(
    t_ns: IntArray, mode: str, file: str, topic: str, message_index: IndexArray | None = None
) -> StampRepair:
    """Check that ``t_ns`` (n,) is strictly increasing; repair or reject it.

    ``mode`` "repair": stable sort, then keep the first sample of each repeated stamp.
    ``mode`` "reject": raise :class:`RecordingError` (naming ``file`` and ``topic``, the
    first offending index and its time) on any backwards or repeated stamp.
    ``message_index`` (n,): the message number of each stamp, for that error (default:
    the position in ``t_ns``).
    """
    t = np.asarray(t_ns, dtype=np.int64)
    steps = np.diff(t)
    backwards = np.flatnonzero(steps < 0)
    repeated = np.flatnonzero(steps == 0)
    if mode == "reject" and (backwards.size or repeated.size):
        bad = int(min(backwards[0] if backwards.size else t.size,
                      repeated[0] if repeated.size else t.size)) + 1
        kind = "non-monotonic" if backwards.size and backwards[0] + 1 == bad else "duplicate"
        index = bad if message_index is None else int(message_index[bad])
        raise RecordingError(
            f"{_where(file, topic)}: {kind} stamp at index {index} (t = {stamp_text(t[bad])}); "
            f"{backwards.size} backwards and {repeated.size} repeated steps "
            "(set sync.stamps: repair to sort them)"
        )
    order = np.argsort(t, kind="stable")
    keep = np.ones(order.size, dtype=bool)
    keep[1:] = np.diff(t[order]) != 0
    return StampRepair(
        order=order[keep], reordered=int(backwards.size), duplicates=int(order.size - keep.sum())
    )


@dataclass(frozen=True, eq=False)
class Cleaning:
    """What :func:`clean_pose_stream` or :func:`clean_wrench_stream` did to one stream.

    ``kept`` (m,): the message index (position in the stream as decoded) of each cleaned
    sample, in time order. ``reordered`` and ``duplicates``: as in :class:`StampRepair`
    (among the valid messages). ``invalid``: messages dropped for a non-finite value or a
    zero-length quaternion; ``invalid_kinds`` counts them per kind (a message may have
    several); ``first_invalid`` / ``first_invalid_ns``: message index and stamp of the
    first. ``outlier_ns``: stamps of the samples dropped as pose outliers. ``gap_ns``: the
    gap threshold (:func:`gap_ns`) of the cleaned stream; ``rate_hz`` its median rate
    (:func:`median_rate_hz`, None with fewer than two stamps).
    """

    kept: IndexArray
    reordered: int
    duplicates: int
    gap_ns: int
    rate_hz: float | None = None
    invalid: int = 0
    invalid_kinds: dict[str, int] = field(default_factory=dict)
    first_invalid: int | None = None
    first_invalid_ns: int | None = None
    outlier_ns: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def outliers(self) -> int:
        """How many samples were dropped as pose outliers."""
        return int(self.outlier_ns.size)

    def warnings(self, name: str) -> list[str]:
        """One-line warnings (stamps repaired, invalid messages, outliers) about ``name``."""
        out = []
        if self.reordered or self.duplicates:
            out.append(f"{name}: {self.reordered} backwards stamps sorted, "
                       f"{self.duplicates} duplicate stamps dropped")
        if self.invalid:
            assert self.first_invalid is not None and self.first_invalid_ns is not None
            out.append(f"{name}: {self.invalid} invalid messages dropped "
                       f"({_kinds_text(self.invalid_kinds)}); the first is message "
                       f"{self.first_invalid} (t = {stamp_text(self.first_invalid_ns)})")
        if self.outliers:
            out.append(f"{name}: {self.outliers} pose outliers dropped (single- or "
                       "double-frame jumps of position or orientation; the first at "
                       f"t = {stamp_text(int(self.outlier_ns[0]))}; set "
                       "sync.pose_outliers: false to keep them)")
        return out


def _kinds_text(kinds: dict[str, int]) -> str:
    return ", ".join(f"{count} {kind}" for kind, count in kinds.items() if count)


def _drop_invalid(
    t_ns: IntArray, valid: BoolArray, kinds: dict[str, int], file: str, topic: str, what: str
) -> tuple[IndexArray, dict[str, Any]]:
    """Message indices of the valid messages and the :class:`Cleaning` fields about the rest.

    Raises :class:`RecordingError` (one line naming ``file`` and ``topic``) when a
    non-empty stream has no valid message.
    """
    n = valid.size
    bad = np.flatnonzero(~valid)
    info: dict[str, Any] = {"invalid": int(bad.size),
                            "invalid_kinds": {k: c for k, c in kinds.items() if c}}
    if bad.size:
        first = int(bad[0])
        info["first_invalid"] = first
        info["first_invalid_ns"] = int(t_ns[first])
        if bad.size == n:
            raise RecordingError(
                f"{_where(file, topic)}: no valid {what} message: all {n} are invalid "
                f"({_kinds_text(kinds)}; the first is message {first}, "
                f"t = {stamp_text(int(t_ns[first]))})"
            )
    return np.flatnonzero(valid), info


def _finite_rows(values: FloatArray) -> BoolArray:
    finite = np.isfinite(values)
    if finite.all():  # the usual case: one pass over the whole array
        return np.ones(values.shape[0], dtype=bool)
    rows: BoolArray = np.all(finite, axis=1)
    return rows


def clean_pose_stream(
    stream: PoseStream, mode: str, file: str, options: SyncOptions | None = None
) -> tuple[PoseStream, Cleaning]:
    """Validate and tidy a pose stream.

    In this order: messages with a non-finite position or orientation or an all-zero
    quaternion are dropped (counted in :class:`Cleaning`; :class:`RecordingError` naming
    the file and topic when no valid message is left); the stamps are repaired or
    rejected (``mode``, see :func:`repair_stamps`); the quaternions are normalised and
    their signs made continuous (neighbours have a positive dot); with
    ``options.pose_outliers`` (``options`` default: :class:`SyncOptions`) the samples
    :func:`pose_outliers` finds are dropped, like dropouts.
    """
    opts = SyncOptions(stamps=mode) if options is None else options
    t = np.asarray(stream.t_ns, dtype=np.int64)
    position = np.asarray(stream.position, dtype=np.float64)
    quat = np.asarray(stream.quat_xyzw, dtype=np.float64)
    finite_p, finite_q = _finite_rows(position), _finite_rows(quat)
    # |q| = m |q / m| with m the largest |component|: no overflow for huge finite values.
    finite = np.where(finite_q[:, None], quat, 0.0)
    big = np.max(np.abs(finite), axis=1, initial=0.0)
    unit = finite / np.where(big > 0.0, big, 1.0)[:, None]
    norm = big * np.linalg.norm(unit, axis=1)
    zero = finite_q & (norm < 1e-12)
    kinds = {"non-finite position": int(np.count_nonzero(~finite_p)),
             "non-finite orientation": int(np.count_nonzero(~finite_q)),
             "zero-length quaternion": int(np.count_nonzero(zero))}
    good, info = _drop_invalid(t, finite_p & finite_q & ~zero, kinds, file, stream.topic,
                               "pose")
    rep = repair_stamps(t[good], mode, file, stream.topic, message_index=good)
    kept = good[rep.order]
    t_kept = t[kept]
    position = position[kept]
    quat = continuous_quats_xyzw(unit[kept] / np.linalg.norm(unit[kept], axis=1)[:, None])
    outlier_ns = np.zeros(0, dtype=np.int64)
    if opts.pose_outliers and kept.size >= OUTLIER_WINDOW:
        step_ok = steps_within(t_kept, gap_ns(t_kept, opts))
        with np.errstate(over="ignore", invalid="ignore"):  # absurd values: inf departures
            bad = pose_outliers(t_kept, position, quat, step_ok)
        if np.any(bad):
            outlier_ns = t_kept[bad]
            kept, t_kept, position = kept[~bad], t_kept[~bad], position[~bad]
            quat = continuous_quats_xyzw(quat[~bad])
    cleaned = PoseStream(
        topic=stream.topic,
        t_ns=t_kept,
        position=position,
        quat_xyzw=quat,
        frame_id=stream.frame_id,
        child_frame_id=stream.child_frame_id,
    )
    cleaning = Cleaning(kept=kept, reordered=rep.reordered, duplicates=rep.duplicates,
                        outlier_ns=outlier_ns, **_timing(t_kept, opts), **info)
    return cleaned, cleaning


def clean_wrench_stream(
    stream: WrenchStream, mode: str, file: str, options: SyncOptions | None = None
) -> tuple[WrenchStream, Cleaning]:
    """Drop non-finite wrenches, repair or reject the stamps (see :func:`repair_stamps`).

    Like :func:`clean_pose_stream`: the dropped messages are counted in the
    :class:`Cleaning`; a non-empty stream with no finite message is a
    :class:`RecordingError` naming the file and topic.
    """
    opts = SyncOptions(stamps=mode) if options is None else options
    t = np.asarray(stream.t_ns, dtype=np.int64)
    force = np.asarray(stream.force, dtype=np.float64)
    torque = np.asarray(stream.torque, dtype=np.float64)
    finite_f, finite_t = _finite_rows(force), _finite_rows(torque)
    kinds = {"non-finite force": int(np.count_nonzero(~finite_f)),
             "non-finite torque": int(np.count_nonzero(~finite_t))}
    good, info = _drop_invalid(t, finite_f & finite_t, kinds, file, stream.topic, "wrench")
    rep = repair_stamps(t[good], mode, file, stream.topic, message_index=good)
    kept = good[rep.order]
    if kept.size == t.size and (t.size < 2 or bool(np.all(np.diff(kept) == 1))):
        cleaned = WrenchStream(stream.topic, t, force, torque, stream.frame_id)  # no copies
    else:
        cleaned = WrenchStream(stream.topic, t[kept], force[kept], torque[kept], stream.frame_id)
    return cleaned, Cleaning(kept=kept, reordered=rep.reordered, duplicates=rep.duplicates,
                             **_timing(cleaned.t_ns, opts), **info)


# ------------------------------------------------------------------------ pose outliers

def _median5(a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray,
             e: FloatArray) -> FloatArray:
    """The elementwise median of five arrays: Devillard's seven-exchange selection
    network, with the halves of exchanges whose other output is never used dropped."""
    a, b = np.minimum(a, b), np.maximum(a, b)
    d, e = np.minimum(d, e), np.maximum(d, e)
    d = np.maximum(a, d)
    b = np.minimum(b, e)
    b, c = np.minimum(b, c), np.maximum(b, c)
    c = np.minimum(c, d)
    out: FloatArray = np.maximum(b, c)
    return out


def _window_medians(values: FloatArray, window: int) -> FloatArray:
    """``(n - window + 1, k)`` per-column medians of the ``window``-sample sliding windows.

    Five samples (``OUTLIER_WINDOW``): a selection network of elementwise minima and
    maxima over whole arrays, exactly ``np.median``'s value (the middle one) for finite
    values.
    """
    m = values.shape[0] - window + 1
    if window == 5 and m > 0:
        return _median5(*(values[i:i + m] for i in range(5)))
    views = sliding_window_view(values, window, axis=0)  # (n - w + 1, k, w), no copy
    out = np.empty(views.shape[:2])
    for c0 in range(0, views.shape[0], _CHUNK):  # blocks bound the median's temporaries
        out[c0:c0 + _CHUNK] = np.median(views[c0:c0 + _CHUNK], axis=-1)
    return out


def quat_angles(a: FloatArray, b: FloatArray) -> FloatArray:
    """Rotation angles (rad) between unit quaternions ``(..., 4)`` of either sign.

    ``4 asin(|a - s b| / 2)`` with ``s`` the sign of ``a . b``: accurate at small angles.
    """
    sign = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)
    chord = np.linalg.norm(a - sign * b, axis=-1)
    out: FloatArray = 4.0 * np.arcsin(np.minimum(0.5 * chord, 1.0))
    return out


def _reach(
    values: FloatArray, valid: BoolArray, at: IndexArray, half: int,
    distance: Callable[..., FloatArray],
) -> FloatArray:
    """``(m,)``: at each index ``at``, the largest ``distance(values[j], values[at])`` over
    the valid ``j`` within ``half`` of it."""
    n = values.shape[0]
    out = np.zeros(at.size)
    for offset in range(-half, half + 1):  # a handful of offsets, vectorised over samples
        if offset == 0:
            continue
        j = np.clip(at + offset, 0, n - 1)
        ok = valid[j] & (at + offset >= 0) & (at + offset < n)
        out = np.where(ok, np.maximum(out, distance(values[j], values[at])), out)
    return out


def _curvature(t_s: FloatArray, values: FloatArray, run: IndexArray, lag: int = 2) -> FloatArray:
    """``(n,)``: ``|x''|`` (per s^2), second divided differences over ``j - lag, j, j + lag``.

    NaN where those are not in one run. A lag of two samples divides the noise's share of
    the estimate by four against a lag of one and keeps ~90 % of a reversal's peak
    curvature down to ten samples per period.
    """
    n = t_s.size
    out = np.full(n, np.nan)
    if n < 2 * lag + 1:
        return out
    a, b, c = slice(0, n - 2 * lag), slice(lag, n - lag), slice(2 * lag, n)
    slope_left = (values[b] - values[a]) / (t_s[b] - t_s[a])[:, None]
    slope_right = (values[c] - values[b]) / (t_s[c] - t_s[b])[:, None]
    second = (slope_right - slope_left) / (0.5 * (t_s[c] - t_s[a]))[:, None]
    out[b] = np.where(run[a] == run[c], np.linalg.norm(second, axis=1), np.nan)
    return out


def _noise_sd(t_s: FloatArray, values: FloatArray, run: IndexArray) -> float:
    """The largest per-column robust noise standard deviation of ``(n, k)`` values.

    From the second differences on the true stamps, ``(slope_right - slope_left) x (t[i+1]
    - t[i-1]) / 2`` (``x[i+1] - 2 x[i] + x[i-1]`` for uniform stamps, zero for any linear
    motion, however jittered the stamps): their median absolute deviation x 1.4826 / sqrt(6)
    per column (white noise of s.d. sigma gives second differences of s.d. sqrt(6) sigma).
    """
    if t_s.size < 3:
        return 0.0
    dt = np.diff(t_s)
    slope = np.diff(values, axis=0) / dt[:, None]
    second = (slope[1:] - slope[:-1]) * (0.5 * (t_s[2:] - t_s[:-2]))[:, None]
    rows = np.ascontiguousarray(second[run[:-2] == run[2:]].T)  # (k, m): medians per row
    if rows.shape[1] == 0:
        return 0.0
    mad = median_rows(np.abs(rows - median_rows(rows)[:, None]))
    return float(np.max(mad) * _MAD_TO_SD / np.sqrt(6.0))


def _local_median(values: FloatArray, at: IndexArray, run: IndexArray, run_at: IndexArray,
                  span: int) -> FloatArray:
    """Median of the finite ``values`` at positions ``at - span // 2 ... at + span // 2``
    with ``run`` equal to ``run_at``; inf where there is none."""
    if values.size == 0:
        return np.full(at.size, np.inf)
    pos = at[:, None] + (np.arange(span) - span // 2)
    ok = (pos >= 0) & (pos < values.size)
    pos = np.clip(pos, 0, values.size - 1)
    v = values[pos]
    ok &= np.isfinite(v) & (run[pos] == run_at[:, None])
    v = np.where(ok, v, np.nan)
    out = np.full(at.size, np.inf)
    some = ok.any(axis=1)
    out[some] = np.nanmedian(v[some], axis=1)
    return out


def pose_outliers(
    t_ns: IntArray, position: FloatArray, quat_xyzw: FloatArray, step_ok: BoolArray
) -> BoolArray:
    """``(n,)`` True at the single- or double-frame outliers of a cleaned pose stream.

    ``quat_xyzw`` unit and sign-continuous; ``step_ok`` (n-1,) splits the stream into runs.
    Vectorised over samples; applied to the position and to the orientation separately (a
    sample is an outlier when either says so):

    1. *Departure* ``d_i``: the distance (m; for the orientation the rotation angle) of
       sample ``i`` from the centred running median of ``OUTLIER_WINDOW`` = 5 samples of
       its run (per coordinate; per quaternion component, renormalised). A median of five
       ignores one or two bad frames among them. The first and last two samples of a run,
       and runs shorter than five samples, are not tested.
    2. *Suspect* when ``d_i > max(OUTLIER_K x sigma, floor, OUTLIER_MOTION_FACTOR x r_i)``:
       ``OUTLIER_K`` = 8 robust noise standard deviations (``sigma``: the largest per
       coordinate, or per quaternion component x 2, from the median absolute deviation of
       the stamp-aware second differences, see :func:`_noise_sd`; the departures' own MAD
       would not do: on a moving track the median of five monotonic samples is the middle
       one exactly, so most departures are zero whatever the noise); the floor
       5 mm (``OUTLIER_MIN_POSITION_M``) or 3 degrees (``OUTLIER_MIN_ANGLE_RAD``); ``r_i``
       the farthest the running median gets from its value at ``i`` within the window.
       A real motion moves the running median at the neighbours alike, a jump does not:
       ``r_i`` (how far the robust trajectory moves in +-2 frames) bounds the departure a
       motion can cause by shifting the median by a frame or two.
    3. *Outlier* when a suspect's ``d_i`` also exceeds ``OUTLIER_CURVATURE_FACTOR`` (4) x
       the local curvature term ``|x''| h^2`` (``h`` the mean step across the window of
       ``i``; ``|x''|`` from second divided differences on the true stamps, over two
       samples either side, of the samples that are not suspects, the median over the
       ``OUTLIER_CURVATURE_SPAN`` = 9 nearest of them in the run). At a reversal
       or a tight turn the running median departs from the curve by up to about
       ``|x''| h^2``, shared by the neighbours; a jump is not part of the curve its clean
       neighbours trace, so it is not explained.

    So a one- or two-frame jump is caught when it is larger than the floors, than 8 noise
    s.d., than the distance the object moves in about two frames and than 4x the
    curvature term; a smooth motion of 2 m/s and 10 rad/s sampled at 30 Hz gives none.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    n = t.size
    w = OUTLIER_WINDOW
    half = w // 2
    out = np.zeros(n, dtype=bool)
    if n < w:
        return out
    run = run_ids(step_ok)
    centred = np.zeros(n, dtype=bool)
    centred[half:n - half] = run[: n - 2 * half] == run[2 * half:]
    if not np.any(centred):
        return out
    med_p = np.zeros((n, 3))
    med_q = np.zeros((n, 4))
    med_q[:, 3] = 1.0
    med_p[half:n - half] = _window_medians(position, w)
    mq = _window_medians(quat_xyzw, w)
    norm = np.linalg.norm(mq, axis=1)
    centred[half:n - half] &= norm > 1e-6
    med_q[half:n - half] = mq / np.maximum(norm, 1e-6)[:, None]
    med_p[~centred] = 0.0

    def euclid(a: FloatArray, b: FloatArray) -> FloatArray:
        d: FloatArray = np.linalg.norm(a - b, axis=-1)
        return d

    t_s = (t - t[0]).astype(np.float64) * _NS
    checks = (
        (position, med_p, euclid, OUTLIER_MIN_POSITION_M, 1.0),
        (quat_xyzw, med_q, quat_angles, OUTLIER_MIN_ANGLE_RAD, 2.0),  # angle ~ 2 |dq|
    )
    candidates = []
    for values, med, distance, floor, scale in checks:
        dep = np.where(centred, distance(values, med), 0.0)
        sigma = scale * _noise_sd(t_s, values, run)
        flagged = centred & (dep > max(OUTLIER_K * sigma, floor))
        above = np.flatnonzero(flagged)  # usually few: the motion test only where needed
        moved = _reach(med, centred, above, half, distance)
        flagged[above] = dep[above] > OUTLIER_MOTION_FACTOR * moved
        candidates.append((values, dep, flagged, scale))
    suspect = candidates[0][2] | candidates[1][2]
    at = np.flatnonzero(suspect)
    if at.size == 0:
        return out
    clean = np.flatnonzero(~suspect)
    pos = np.searchsorted(clean, at)  # the first clean sample after each suspect
    # h: the mean step across each suspect's window (dropped frames widen it).
    step2 = ((t_s[at + half] - t_s[at - half]) / (2 * half)) ** 2
    for values, dep, flagged, scale in candidates:
        curv = scale * _curvature(t_s[clean], values[clean], run[clean])
        local = _local_median(curv, pos, run[clean], run[at], OUTLIER_CURVATURE_SPAN)
        out[at] |= flagged[at] & (dep[at] > OUTLIER_CURVATURE_FACTOR * local * step2)
    return out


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
    step = median_step_ns(t_ns)
    return None if step is None else 1.0 / (step * _NS)


@dataclass(frozen=True)
class Bracket:
    """Where query stamps fall in a source stream (see :func:`bracket`).

    ``lower`` (m,) index of the source sample at or before each query, ``fraction`` (m,)
    in [0, 1] towards ``lower + 1``, ``valid`` (m,) whether the query has a value.
    """

    lower: IndexArray
    fraction: FloatArray
    valid: BoolArray

    def __getitem__(self, index: slice) -> Bracket:
        """The queries ``index`` (a slice) of this bracket."""
        return Bracket(self.lower[index], self.fraction[index], self.valid[index])

    def linear(self, values: FloatArray) -> FloatArray:
        """Linear interpolation of ``(n, k)`` source values at the queries -> ``(m, k)``.

        Exact at the source stamps (fraction 0 or 1). Invalid queries hold zeros.
        """
        return self.linear_rows(np.asarray(values, dtype=np.float64).T).T

    def linear_rows(self, rows: FloatArray) -> FloatArray:
        """:meth:`linear` of component rows: ``(k, n)`` source rows -> ``(k, m)``.

        ``(1 - f) x[lower] + f x[lower + 1]``, so exact at the source stamps; invalid
        queries hold zeros.
        """
        out = np.zeros((rows.shape[0], self.lower.size))
        if rows.shape[1] < 2:
            out[:, self.valid] = rows[:, :1]
            return out
        f = self.fraction
        # np.take along the rows: several times faster than fancy indexing of axis 1.
        np.add((1.0 - f) * np.take(rows, self.lower, axis=1),
               f * np.take(rows, self.lower + 1, axis=1), out=out)
        np.copyto(out, 0.0, where=~self.valid)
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


def bracket_valid(t_src: IntArray, t_query: IntArray, step_ok: BoolArray) -> BoolArray:
    """``(m,)`` the ``valid`` of :func:`bracket` (every source sample usable) of sorted
    queries, without locating each: a query has a value unless it lies outside
    ``[t_src[0], t_src[-1]]`` or strictly inside a step that is not ``step_ok``; so only
    the (few) bad steps are located among the queries."""
    t_src = np.asarray(t_src, dtype=np.int64)
    t_query = np.asarray(t_query, dtype=np.int64)
    if t_src.size < 2:
        return bracket(t_src, t_query, step_ok).valid
    bad = np.flatnonzero(~step_ok)
    delta = np.zeros(t_query.size + 1, dtype=np.int64)
    np.add.at(delta, np.searchsorted(t_query, t_src[bad], side="right"), 1)
    np.add.at(delta, np.searchsorted(t_query, t_src[bad + 1], side="left"), -1)
    valid: BoolArray = np.cumsum(delta[:-1]) == 0
    valid &= (t_query >= t_src[0]) & (t_query <= t_src[-1])
    return valid


@dataclass(frozen=True, eq=False)
class PoseTrack:
    """A cleaned pose stream ready to be interpolated at other stamps.

    ``gap_ns``: the stream's gap threshold (:func:`gap_ns`): nothing is interpolated
    across a longer step. Positions are interpolated linearly, orientations by slerp; the
    slerp of each step is prepared once (:attr:`slerp_steps`) for all the queries.
    """

    stream: PoseStream
    gap_ns: int

    @cached_property
    def step_ok(self) -> BoolArray:
        """``(n-1,)`` the steps that are not gaps."""
        return steps_within(self.stream.t_ns, self.gap_ns)

    @cached_property
    def position_rows(self) -> FloatArray:
        """``(3, n)`` the positions as component rows."""
        return np.ascontiguousarray(np.asarray(self.stream.position, dtype=np.float64).T)

    @cached_property
    def slerp_steps(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Per step ``i -> i+1``: ``start`` (4, n) the quaternion rows ``q_i``, ``ortho``
        (4, n-1) the unit quaternion orthogonal to ``q_i`` towards ``q_{i+1}`` (the nearer
        sign) and ``angle`` (n-1,) the angle ``W`` between them, so that
        ``slerp(q_i, q_{i+1}, f) = cos(f W) q_i + sin(f W) ortho_i`` (``ortho`` is zero
        where ``W`` is)."""
        start = np.ascontiguousarray(np.asarray(self.stream.quat_xyzw, dtype=np.float64).T)
        a, b = start[:, :-1], start[:, 1:]
        b = np.where(np.einsum("ij,ij->j", a, b) < 0.0, -b, b)
        # W from the chord, accurate also for nearly equal quaternions.
        angle = 2.0 * np.arcsin(np.minimum(0.5 * np.sqrt(np.einsum("ij,ij->j", a - b, a - b)),
                                           1.0))
        sin_w = np.sin(angle)
        moving = sin_w > 0.0
        ortho = np.zeros_like(b)
        ortho[:, moving] = ((b[:, moving] - np.cos(angle[moving]) * a[:, moving])
                            / sin_w[moving])
        return start, ortho, angle

    def bracket(self, t_query: IntArray) -> Bracket:
        """Where ``t_query`` falls in this track (its gaps break the steps)."""
        return bracket(self.stream.t_ns, t_query, self.step_ok)

    def window(self, first_ns: int, last_ns: int) -> PoseTrack:
        """The samples that bracket the stamps ``first_ns`` ... ``last_ns`` (views, with
        their own caches): one before (or at) the first and two past the last, so that
        :meth:`bracket` of those stamps is this track's shifted by the window's start,
        and the interpolated poses are this track's."""
        t = self.stream.t_ns
        n = t.size
        start = max(int(np.searchsorted(t, first_ns, side="right")) - 1, 0)
        stop = min(max(int(np.searchsorted(t, last_ns, side="right")) + 1, start + 2), n)
        if (start, stop) == (0, n):
            return self
        part = slice(start, stop)
        s = self.stream
        return PoseTrack(PoseStream(s.topic, t[part], s.position[part], s.quat_xyzw[part],
                                    s.frame_id, s.child_frame_id), self.gap_ns)

    def position_at(self, br: Bracket) -> FloatArray:
        """``(3, m)`` positions at the queries of ``br`` (zero where invalid)."""
        return br.linear_rows(self.position_rows)

    def quat_rows_at(self, br: Bracket) -> FloatArray:
        """``(4, m)`` unit quaternion rows (slerp) at the queries of ``br``.

        Invalid queries get a value too (the nearest step's); callers mask them.
        """
        start, ortho, angle = self.slerp_steps
        if start.shape[1] < 2:
            return np.repeat(start[:, :1], br.lower.size, axis=1)
        turn = br.fraction * angle[br.lower]
        out: FloatArray = (np.cos(turn) * np.take(start, br.lower, axis=1)
                           + np.sin(turn) * np.take(ortho, br.lower, axis=1))
        return out


def interpolate_poses(
    stream: PoseStream, t_query: IntArray, max_gap_ns: int
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Poses of a cleaned stream at ``t_query`` (m,): linear position, slerp rotation.

    Returns ``position`` (m, 3), ``quat_xyzw`` (m, 4) and ``valid`` (m,). Queries outside
    the stream or inside a gap longer than ``max_gap_ns`` are invalid (identity pose).
    """
    track = PoseTrack(stream, max_gap_ns)
    br = track.bracket(t_query)
    quat = np.zeros((t_query.size, 4))
    quat[:, 3] = 1.0
    if len(stream):
        quat[br.valid] = track.quat_rows_at(br).T[br.valid]
    return track.position_at(br).T, quat, br.valid


def lowpass_sos(rate_hz: float | None, cutoff_hz: float) -> FloatArray | None:
    """The zero-phase low-pass's Butterworth sections at ``cutoff_hz`` for a stream of
    median rate ``rate_hz``; None when no filter applies (the cutoff at or above
    0.45 x the rate: the stream holds nothing to remove)."""
    if rate_hz is None or cutoff_hz >= 0.45 * rate_hz:
        return None
    from scipy import signal  # on first use: `cgi` reads a recording before this loads

    sos: FloatArray = signal.butter(_LOWPASS_ORDER, cutoff_hz, btype="low", fs=rate_hz,
                                    output="sos")
    return sos


def filtfilt_rows(
    sos: FloatArray, rows: FloatArray, step_ok: BoolArray, in_place: bool = False
) -> FloatArray:
    """Zero-phase (forward-backward) filtering of ``(k, n)`` rows, run by run.

    Exactly ``scipy.signal.sosfiltfilt`` (odd extension, steady-state initial
    conditions) of each run of ``step_ok`` (n-1,), with the edge padding shortened to the
    run's length minus one; runs of one sample are left as they are. Each run is
    filtered for all rows at once, with no copy beyond the padded run and the filter's
    own output; ``in_place``: the result overwrites ``rows`` (float64), else a new array.
    """
    from scipy import signal

    out = rows if in_place else np.array(rows, dtype=np.float64)
    default_pad = 3 * (2 * sos.shape[0] + 1)  # sosfiltfilt's edge: 3 x the taps
    zi = signal.sosfilt_zi(sos)[:, None, :]  # (sections, 1, 2): times each row's edge
    starts, stops = run_bounds(step_ok)
    for start, stop in zip(starts, stops, strict=True):
        m = int(stop - start)
        if m < 2:
            continue
        pad = min(default_pad, m - 1)
        for r0 in range(0, out.shape[0], _FILTER_ROWS):  # bounded temporaries
            x = out[r0:r0 + _FILTER_ROWS, start:stop]
            ext = np.concatenate((2 * x[:, :1] - x[:, pad:0:-1], x,
                                  2 * x[:, -1:] - x[:, -2:-(pad + 2):-1]), axis=1)
            y, _ = signal.sosfilt(sos, ext, axis=-1, zi=zi * ext[:, :1])
            del ext
            y, _ = signal.sosfilt(sos, y[:, ::-1], axis=-1, zi=zi * y[:, -1:])
            x[...] = y[:, ::-1][:, pad:pad + m]
    return out


def lowpass_runs(
    t_ns: IntArray, values: FloatArray, step_ok: BoolArray, cutoff_hz: float
) -> tuple[FloatArray, bool]:
    """Zero-phase Butterworth low-pass of ``(n, k)`` values, run by run.

    The sample rate is the stream's median rate. Returns the filtered values and whether
    a filter was applied (False when the cutoff is at or above 0.45 x the rate, where the
    stream holds nothing to remove). Short runs use a shortened edge padding.
    """
    sos = lowpass_sos(median_rate_hz(t_ns), cutoff_hz)
    if sos is None:
        return values.copy(), False
    return filtfilt_rows(sos, np.asarray(values, dtype=np.float64).T, step_ok).T, True


def savgol_window(t_ns: IntArray, window_s: float, polyorder: int) -> int:
    """The odd Savitzky-Golay window length (samples) spanning ``window_s`` at the median rate.

    At least :func:`min_savgol_window` samples, so the fit is over-determined (it smooths)
    even for a slow stream: a 2 Hz stream with the default 0.1 s gets a 5-sample (2 s) window.
    """
    rate = median_rate_hz(t_ns) or 1.0
    half = max(round(0.5 * window_s * rate), 1)
    return max(2 * half + 1, min_savgol_window(polyorder))


def min_savgol_window(polyorder: int) -> int:
    """The shortest window: odd and at least ``polyorder + 2`` samples."""
    shortest = polyorder + 2
    return shortest + 1 - shortest % 2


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
    stamp is returned. With uniform stamps this is exactly Savitzky-Golay; jittered stamps
    and frames dropped inside a run (a step that is not a gap) are handled correctly.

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
    scale = float(median_rows(np.diff(t))) * half * _NS
    p = polyorder
    hankel = np.arange(p + 1)[:, None] + np.arange(p + 1)  # gram[i, j] = sum tau^(i + j)
    for c0 in range(0, idx.size, chunk):
        centre = idx[c0:c0 + chunk]
        win = first[c0:c0 + chunk, None] + offsets  # (m, w)
        tau = (t[win] - t[centre, None]).astype(np.float64) * _NS / scale
        powers = [np.ones_like(tau), tau]
        for _ in range(2 * p - 1):
            powers.append(powers[-1] * tau)
        moments = [q.sum(axis=1) for q in powers]  # (m,) each: gram[i, j] = moments[i + j]
        # The slope weights, row 1 of (V^T V)^-1 V^T, are (V c)^T with (V^T V) c = e_1 (the
        # Gram matrix is symmetric): one right-hand side per sample.
        if p == 2:  # the default: c from the cofactors of the 3 x 3 Hankel matrix
            s0, s1, s2, s3, s4 = moments
            cof = (s2 * s3 - s1 * s4, s0 * s4 - s2 * s2, s1 * s2 - s0 * s3)
            det = s0 * (s2 * s4 - s3 * s3) + s1 * cof[0] + s2 * (s1 * s3 - s2 * s2)
            c = [x / det for x in cof]
        else:
            gram = np.stack(moments, axis=-1)[:, hankel]  # (m, p+1, p+1)
            unit = np.zeros((centre.size, p + 1, 1))
            unit[:, 1] = 1.0
            c = list(np.linalg.solve(gram, unit)[..., 0].T)
        weights = c[0][:, None] + sum(ci[:, None] * q for ci, q in zip(c[1:], powers[1:p + 1],
                                                                       strict=True))
        deriv[centre] = np.einsum("mw,mwk->mk", weights, values[win]) / scale
    return deriv, valid


def track_velocities(
    track: PoseTrack, window: int, polyorder: int
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Linear and world angular velocities of a cleaned (sign-continuous) pose track.

    ``v = dr/dt`` and ``omega = 2 E(q) qdot`` with both derivatives from
    :func:`savgol_derivatives` (``window`` samples, degree ``polyorder``) over the runs
    split at the track's gaps. Returns ``velocity`` (n, 3), ``angular_velocity`` (n, 3)
    and ``valid`` (n,).
    """
    stream = track.stream
    columns = np.concatenate([stream.position, stream.quat_xyzw], axis=1)
    deriv, valid = savgol_derivatives(stream.t_ns, columns, track.step_ok, window, polyorder)
    omega = angular_velocities_from_quat_derivatives_xyzw(stream.quat_xyzw, deriv[:, 3:])
    return deriv[:, :3], omega, valid


def pose_velocities(
    stream: PoseStream, options: SyncOptions
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """:func:`track_velocities` of a cleaned pose stream with the gaps (:func:`gap_ns`)
    and window (:func:`savgol_window`) ``options`` give."""
    window = savgol_window(stream.t_ns, options.velocity_window_s, options.velocity_polyorder)
    return track_velocities(PoseTrack(stream, gap_ns(stream.t_ns, options)), window,
                            options.velocity_polyorder)


def savgol_noise_gain(t_ns: IntArray, window_s: float, polyorder: int) -> float:
    """White noise of s.d. s on the values gives the Savitzky-Golay first derivative
    (:func:`savgol_derivatives`, window :func:`savgol_window`) the s.d. ``gain * s``
    (1/s): the norm of the filter's derivative coefficients at the median rate."""
    from scipy.signal import savgol_coeffs

    rate = median_rate_hz(t_ns)
    if not rate:
        return 0.0
    window = savgol_window(t_ns, window_s, polyorder)
    coeffs = savgol_coeffs(window, polyorder, deriv=1, delta=1.0 / rate)
    return float(np.linalg.norm(coeffs))
