"""Each force/torque sensor's idle bias (and slow drift), estimated from the recording.

Real sensors are rarely tared before a recording and drift slowly. A sensor that is not
touching anything (the tongs open, a hand-held tool in the air) reads its bias plus noise
in its own frame, whatever its arm does; that is what this module estimates, per sensor
and as a function of time, and removes from the readings and from the object wrench.

Two passes, both vectorised over samples:

1. a first-pass bias ``b0(t)``: in each 30 s chunk, the small reading
   (``|v| < bias_max_n``, with ``v = (f, tau / L)``) that most of the chunk's samples
   agree on within ``tol``, interpolated between the chunk centres (so a drift of any size
   over the recording stays within tolerance);
2. the sensor is *loaded* where its smoothed reading departs from the bias by more than
   the grasp threshold (hysteresis), and *idle* elsewhere; the bias track ``b(t)`` is the
   idle readings averaged over ``bias_smoothing_s`` and interpolated linearly in time
   through the loaded periods (within one loaded period the bias is assumed to change
   linearly). Step 2 is done twice, the second time against the track of the first.

A sensor whose readings never settle on an idle value (it never unloads) gets no bias
(zero, i.e. assumed tared) and a warning; so does one with too little idle time for a
track (then ``b0(t)`` is used).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cgi_infer.core.arrays import BoolArray, FloatArray, IntArray
from cgi_infer.core.rotations import cross3
from cgi_infer.core.samples import Samples, SensorReadings


@dataclass(frozen=True)
class SensorBias:
    """The estimated idle bias of every sensor of a recording.

    Attributes:
        track: ``(k, n, 6)`` bias of each sensor's reading at every sample: force (N) and
            torque (N m) in the sensor's own axes, as the message holds them.
        idle: ``(k, n)`` True where the sensor was found unloaded.
        loaded_score: ``(k, n)`` smoothed distance of the reading from its bias,
            ``|(f - b_f, (tau - b_tau) / L)|`` (N).
        enter_threshold: ``(k,)`` loaded-score level (N) a loaded run must reach.
        exit_threshold: ``(k,)`` level (N) a loaded run stays above.
        estimated: ``(k,)`` whether a bias could be estimated (else the track is zero).
        warnings: what could not be estimated, one line each.
    """

    track: FloatArray
    idle: BoolArray
    loaded_score: FloatArray
    enter_threshold: FloatArray
    exit_threshold: FloatArray
    estimated: tuple[bool, ...]
    warnings: tuple[str, ...] = ()

    def summary(self, names: tuple[str, ...], t_ns: IntArray) -> dict[str, dict[str, object]]:
        """Per sensor: the mean bias, its change over the recording and the idle time."""
        out: dict[str, dict[str, object]] = {}
        span_min = max(float(t_ns[-1] - t_ns[0]) * 1e-9 / 60.0, 1e-9) if t_ns.size else 1.0
        for i, name in enumerate(names):
            tr = self.track[i]
            drift = np.linalg.norm(tr[-1, :3] - tr[0, :3]) if tr.shape[0] else 0.0
            out[name] = {
                "estimated": self.estimated[i],
                "force_n": [round(float(x), 6) for x in np.mean(tr[:, :3], axis=0)]
                if tr.shape[0] else [0.0, 0.0, 0.0],
                "torque_nm": [round(float(x), 7) for x in np.mean(tr[:, 3:], axis=0)]
                if tr.shape[0] else [0.0, 0.0, 0.0],
                "force_drift_n_per_min": round(float(drift) / span_min, 6),
                "idle_fraction": round(float(np.mean(self.idle[i])), 4)
                if tr.shape[0] else 0.0,
            }
        return out


def _period_s(t_ns: IntArray) -> float:
    return float(np.median(np.diff(t_ns))) * 1e-9 if t_ns.shape[0] > 1 else 1.0


def _box_mean(x: FloatArray, half: int, weight: FloatArray | None = None) -> FloatArray:
    """Centred moving mean of ``(n, c)`` rows over ``2 half + 1`` samples (clipped at the
    ends); with ``weight`` ``(n,)`` the weighted mean (NaN where the weights sum to 0)."""
    n = x.shape[0]
    w = np.ones(n) if weight is None else weight
    xs = np.concatenate((np.zeros((1, x.shape[1])), np.cumsum(x * w[:, None], axis=0)))
    ws = np.concatenate(([0.0], np.cumsum(w)))
    idx = np.arange(n)
    lo = np.maximum(idx - half, 0)
    hi = np.minimum(idx + half + 1, n)
    den = ws[hi] - ws[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out: FloatArray = (xs[hi] - xs[lo]) / den[:, None]
    return out


def white_noise_sigma(v: FloatArray) -> float:
    """RMS over columns of the white-noise s.d. from first differences (MAD)."""
    if v.shape[0] < 3:
        return 0.0
    d = np.diff(v, axis=0)
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return float(np.sqrt(np.mean((mad / (0.6745 * np.sqrt(2.0))) ** 2)))


def _norm(x: FloatArray) -> FloatArray:
    """Row norms of ``(n, c)`` ``x`` (faster than ``np.linalg.norm`` on these shapes)."""
    out: FloatArray = np.sqrt(np.einsum("ij,ij->i", x, x))
    return out


def _mode_reading(v: FloatArray, tol: float, max_norm: float, min_count: int,
                  seed: int) -> FloatArray | None:
    """The small reading ``(6,)`` most samples agree on within ``tol``, or None when fewer
    than ``min_count`` (scaled to the subsample) agree."""
    pool = np.flatnonzero(_norm(v) < max_norm)
    if pool.shape[0] < max(1, min_count):
        return None
    rng = np.random.default_rng(seed)
    sub = pool if pool.shape[0] <= 3000 else np.sort(rng.choice(pool, 3000, replace=False))
    cands = sub if sub.shape[0] <= 150 else rng.choice(sub, 150, replace=False)
    a, b = v[cands], v[sub]
    # |a - b|^2 = |a|^2 + |b|^2 - 2 a.b, as one matrix product.
    dist2 = (np.einsum("ij,ij->i", a, a)[:, None] + np.einsum("ij,ij->i", b, b)[None, :]
             - 2.0 * a @ b.T)
    close = dist2 < tol * tol
    votes = np.sum(close, axis=1)
    best = int(np.argmax(votes))
    if votes[best] * pool.shape[0] < min_count * sub.shape[0]:
        return None
    out: FloatArray = np.median(b[close[best]], axis=0)
    return out


def _hysteresis(score: FloatArray, enter: float, exit_: float) -> BoolArray:
    """True on runs with ``score > exit_`` that reach ``score > enter`` somewhere."""
    above = score > exit_
    n = score.shape[0]
    if n == 0:
        return above
    edges = np.flatnonzero(np.diff(np.concatenate(([0], above.astype(np.int8), [0]))))
    starts, ends = edges[0::2], edges[1::2]
    high = np.concatenate(([0], np.cumsum(score > enter)))
    keep = high[ends] > high[starts]
    delta = np.zeros(n + 1, dtype=np.int64)
    np.add.at(delta, starts[keep], 1)
    np.add.at(delta, ends[keep], -1)
    out: BoolArray = np.cumsum(delta[:n]) > 0
    return out


def _dilate(mask: BoolArray, k: int) -> BoolArray:
    """``mask`` grown by ``k`` samples on each side."""
    if k <= 0 or not np.any(mask):
        return mask.copy()
    c = np.concatenate(([0], np.cumsum(mask)))
    idx = np.arange(mask.shape[0])
    lo = np.maximum(idx - k, 0)
    hi = np.minimum(idx + k + 1, mask.shape[0])
    out: BoolArray = (c[hi] - c[lo]) > 0
    return out


_CHUNK_S = 30.0  # first-pass bias: one idle mode per chunk of this length
_TRACK_PASSES = 2  # loaded/idle split and bias track refined against each other


def _local_modes(vs: FloatArray, t_s: FloatArray, tol: float, max_norm: float,
                 min_count: int, seed: int) -> FloatArray | None:
    """First-pass bias ``(n, 6)``: the idle mode of each ``_CHUNK_S`` chunk (see
    :func:`_mode_reading`), interpolated linearly between the chunk centres, so a drift
    of any size over the recording stays within a chunk's tolerance; None when no chunk
    has an idle mode (the sensor never unloads)."""
    n = vs.shape[0]
    n_chunks = max(1, int(np.ceil((t_s[-1] - t_s[0]) / _CHUNK_S))) if n else 1
    edges = np.searchsorted(t_s, t_s[0] + _CHUNK_S * np.arange(n_chunks + 1))
    edges[-1] = n
    centres, modes = [], []
    for c in range(n_chunks):  # tens of chunks per hour; each one batched
        lo, hi = int(edges[c]), int(edges[c + 1])
        if hi - lo < min_count:
            continue
        mode = _mode_reading(vs[lo:hi], tol, max_norm, min_count, seed + c)
        if mode is not None:
            centres.append(0.5 * (t_s[lo] + t_s[hi - 1]))
            modes.append(mode)
    if not modes:
        return None
    knots, values = np.asarray(centres), np.asarray(modes)
    out: FloatArray = np.stack([np.interp(t_s, knots, values[:, c]) for c in range(6)], 1)
    return out


def estimate_sensor_bias(
    sensors: SensorReadings,
    t_ns: IntArray,
    *,
    moment_length_m: float = 0.1,
    smoothing_s: float = 0.05,
    enter_n: float = 0.5,
    exit_n: float = 0.2,
    noise_factor: float = 6.0,
    bias_max_n: float = 1.0,
    bias_smoothing_s: float = 0.5,
    min_idle_s: float = 0.5,
    seed: int = 0,
    which: tuple[bool, ...] | None = None,
) -> SensorBias:
    """Each sensor's idle bias track (see the module docstring).

    Args:
        sensors: the readings, ``(k, n, 6)`` on the stamps ``t_ns`` ``(n,)``.
        moment_length_m: L (m) putting torques into force units in the scores.
        smoothing_s: moving-average window (s) of the readings before scoring.
        enter_n, exit_n: hysteresis thresholds (N) of the loaded score; each raised to at
            least ``noise_factor`` (exit: half of it) times the smoothed noise s.d.
        bias_max_n: a reading larger than this (N) is never taken for the bias.
        bias_smoothing_s: averaging window (s) of the idle readings in the bias track.
        min_idle_s: idle time (s) needed to accept a bias.
        seed: seed of the voting subsample.
        which: ``(k,)`` the sensors to estimate (default all); the others keep a zero
            track, are never idle and are not warned about (a sensor on the object
            always carries its weight: it has no idle reading).
    """
    k, n = sensors.wrench.shape[0], sensors.wrench.shape[1]
    period = _period_s(t_ns)
    half = max(0, round(0.5 * smoothing_s / max(period, 1e-12)))
    half_bias = max(1, round(0.5 * bias_smoothing_s / max(period, 1e-12)))
    min_count = max(1, round(min_idle_s / max(period, 1e-12)))
    scale = np.array([1.0, 1.0, 1.0] + [1.0 / moment_length_m] * 3)
    track = np.zeros((k, n, 6))
    idle = np.zeros((k, n), dtype=bool)
    score = np.zeros((k, n))
    enters = np.zeros(k)
    exits = np.zeros(k)
    estimated: list[bool] = []
    warnings: list[str] = []
    t_s = (t_ns - (t_ns[0] if n else 0)).astype(np.float64) * 1e-9
    for i in range(k):  # a handful of sensors; everything inside is batched over samples
        v = sensors.wrench[i] * scale
        if which is not None and not which[i]:
            estimated.append(False)
            score[i] = _norm(v)
            continue
        sigma = white_noise_sigma(v) / np.sqrt(2 * half + 1)
        enter = max(enter_n, noise_factor * sigma)
        exit_ = min(enter, max(exit_n, 0.5 * noise_factor * sigma))
        enters[i], exits[i] = enter, exit_
        vs = _box_mean(v, half) if n else v
        tol = max(0.5 * exit_, 3.0 * noise_factor * sigma / np.sqrt(2 * half + 1))
        b = _local_modes(vs, t_s, tol, bias_max_n, min_count, seed + i) if n else None
        if b is None:
            estimated.append(False)
            warnings.append(
                f"sensor {sensors.names[i]}: never unloaded (no idle reading to estimate its "
                "bias from): its readings are taken as tared, and contact is decided from "
                "the object wrench"
            )
            score[i] = _norm(vs)
            continue
        for _ in range(_TRACK_PASSES):
            loaded = _hysteresis(_norm(vs - b), enter, exit_)
            quiet = ~_dilate(loaded, 2 * half + 1)
            if np.count_nonzero(quiet) < min_count:
                warnings.append(
                    f"sensor {sensors.names[i]}: only {np.count_nonzero(quiet) * period:.2f} s "
                    "unloaded: its bias is not tracked in time"
                )
                break
            local = _box_mean(vs, half_bias, quiet.astype(np.float64))
            knots = np.flatnonzero(quiet)
            b = np.stack([np.interp(t_s, t_s[knots], local[knots, c]) for c in range(6)], 1)
        estimated.append(True)
        score[i] = _norm(vs - b)
        idle[i] = ~_hysteresis(score[i], enter, exit_)
        track[i] = b / scale
    return SensorBias(track, idle, score, enters, exits, tuple(estimated), tuple(warnings))


def object_wrench_of_sensor_values(
    sensors: SensorReadings, values: FloatArray, object_position: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The object wrench ``(n, 3)`` force, ``(n, 3)`` moment about the object origin (world)
    of sensor readings ``values`` ``(k, n, 6)`` (own axes), summed over the sensors:
    ``f = s A_s f_s``, ``n = s (A_s tau_s + (o_s - r) x A_s f_s)``."""
    f_w = np.einsum("knij,knj->kni", sensors.rotation, values[..., :3])
    t_w = np.einsum("knij,knj->kni", sensors.rotation, values[..., 3:])
    m_w = t_w + cross3(sensors.origin - object_position[None], f_w)
    sign = np.asarray(sensors.sign, dtype=np.float64)[:, None, None]
    force: FloatArray = np.sum(sign * f_w, axis=0)
    moment: FloatArray = np.sum(sign * m_w, axis=0)
    return force, moment


def remove_sensor_bias(samples: Samples, bias: SensorBias) -> Samples:
    """``samples`` with each sensor's bias track removed from its readings and from the
    object wrench (the bias transformed to the object and subtracted)."""
    sensors = samples.sensors
    if sensors is None or samples.force is None or samples.moment is None:
        return samples
    df, dm = object_wrench_of_sensor_values(sensors, bias.track, samples.position)
    readings = SensorReadings(
        names=sensors.names,
        wrench=sensors.wrench - bias.track,
        separate=sensors.separate,
        rotation=sensors.rotation,
        origin=sensors.origin,
        sign=sensors.sign,
    )
    return Samples(
        t_ns=samples.t_ns,
        position=samples.position,
        quat_xyzw=samples.quat_xyzw,
        velocity=samples.velocity,
        angular_velocity=samples.angular_velocity,
        force=samples.force - df,
        moment=samples.moment - dm,
        sensors=readings,
    )
