"""Per-sensor idle bias and drift (core/sensor_bias.py) on synthetic sensor readings.

The readings are built directly: each sensor reads its bias (plus an optional linear
drift), white noise and, in a few loaded periods, a pinch of 2-6 N with smooth 0.1 s
ramps at its ends. Expectations come from the simulated truth and from an independent
per-sample wrench computation with scipy's ``Rotation``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cgi_infer.core.errors import CoreError
from cgi_infer.core.samples import Samples, SensorReadings
from cgi_infer.core.sensor_bias import (
    estimate_sensor_bias,
    object_wrench_of_sensor_values,
    remove_sensor_bias,
)

FloatArray = NDArray[np.float64]

START_NS = 1_700_000_000_000_000_000
RATE_HZ = 120.0
FORCE_SD = 0.01  # N per axis
TORQUE_SD = 0.0005  # N m per axis
RAMP_S = 0.1
NAMES = ("left_arm", "right_arm")
SIGNS = (1, -1)
# The default bias track averages idle readings over 0.5 s (61 samples at 120 Hz); next to
# a loaded period only the one side of the window is idle: about 30 samples.
MIN_IDLE_IN_WINDOW = 30
MARGIN_S = 0.25  # distance from a loaded period's ends: ramps, smoothing and dilation


def _stamps(n: int) -> NDArray[np.int64]:
    return START_NS + np.round(np.arange(n) * 1e9 / RATE_HZ).astype(np.int64)


def _ramp(x: FloatArray) -> FloatArray:
    """Raised cosine from 0 (x <= 0) to 1 (x >= 1)."""
    out: FloatArray = 0.5 * (1.0 - np.cos(np.pi * np.clip(x, 0.0, 1.0)))
    return out


def _envelope(t_s: FloatArray, start: float, end: float) -> FloatArray:
    """1 inside [start, end], 0 outside, with RAMP_S raised-cosine ramps inside its ends."""
    return np.minimum(_ramp((t_s - start) / RAMP_S), _ramp((end - t_s) / RAMP_S))


@dataclass(frozen=True)
class _Sim:
    readings: SensorReadings
    t_ns: NDArray[np.int64]
    t_s: FloatArray
    bias: FloatArray  # (k, n, 6) true bias (+ drift) of every sensor
    periods: tuple[tuple[tuple[float, float], ...], ...]  # loaded periods per sensor
    rotations: tuple[Rotation, ...]  # (n,) sensor axes in the world, per sensor


def _small_bias(rng: np.random.Generator, k: int = 2) -> FloatArray:
    """(k, 6) biases with |(f, tau / 0.1 m)| well below the 1 N bias limit."""
    return np.concatenate(
        (rng.uniform(-0.25, 0.25, (k, 3)), rng.uniform(-0.008, 0.008, (k, 3))), axis=1
    )


def _simulate(
    rng: np.random.Generator,
    duration_s: float,
    periods: Sequence[Sequence[tuple[float, float]]],
    bias0: FloatArray,
    drift_per_s: FloatArray | None = None,
    offset: FloatArray | None = None,
) -> _Sim:
    """Readings of ``len(periods)`` sensors: bias0 + drift t + offset + noise + pinches."""
    k = len(periods)
    n = round(duration_s * RATE_HZ)
    t_ns = _stamps(n)
    t_s = (t_ns - t_ns[0]).astype(np.float64) * 1e-9
    rotations = tuple(Rotation.random(n, random_state=rng) for _ in range(k))
    rotation = np.stack([r.as_matrix() for r in rotations])
    origin = rng.uniform(-0.6, 0.6, (k, n, 3))
    bias = np.repeat(bias0[:, None, :], n, axis=1)
    if drift_per_s is not None:
        bias = bias + drift_per_s[:, None, :] * t_s[None, :, None]
    noise = np.concatenate(
        (rng.normal(0.0, FORCE_SD, (k, n, 3)), rng.normal(0.0, TORQUE_SD, (k, n, 3))), axis=2
    )
    extra = np.zeros((k, 6)) if offset is None else offset
    pinch = np.zeros((k, n, 6))
    for i in range(k):
        for start, end in periods[i]:
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            if direction @ extra[i, :3] < 0.0:  # never cancel an offset (test: never idle)
                direction = -direction
            force = rng.uniform(2.0, 6.0) * direction
            lever = rng.uniform(-0.02, 0.02, 3)  # contact point off the sensor origin
            env = _envelope(t_s, start, end)[:, None]
            pinch[i, :, :3] += env * force
            pinch[i, :, 3:] += env * np.cross(lever, force)
    wrench = bias + extra[:, None, :] + noise + pinch
    readings = SensorReadings(
        names=NAMES[:k],
        wrench=wrench,
        separate=(True,) * k,
        rotation=rotation,
        origin=origin,
        sign=SIGNS[:k],
    )
    return _Sim(readings, t_ns, t_s, bias,
                tuple(tuple(p) for p in periods), rotations)


def _masks(sim: _Sim, i: int) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """(well inside a loaded period, well away from every loaded period) of sensor i."""
    t = sim.t_s
    inside = np.zeros(t.shape, dtype=bool)
    near = np.zeros(t.shape, dtype=bool)
    for start, end in sim.periods[i]:
        inside |= (t > start + MARGIN_S) & (t < end - MARGIN_S)
        near |= (t > start - MARGIN_S) & (t < end + MARGIN_S)
    return inside, ~near


def _reference_object_wrench(
    rotations: Sequence[Rotation],
    origin: FloatArray,
    sign: Sequence[int],
    values: FloatArray,
    position: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Per-sample, per-sensor: f = sum s R f_s, n = sum s (R tau_s + (o - r) x R f_s)."""
    n = position.shape[0]
    force = np.zeros((n, 3))
    moment = np.zeros((n, 3))
    for s, rot in enumerate(rotations):
        for j in range(n):
            f_w = rot[j].apply(values[s, j, :3])
            t_w = rot[j].apply(values[s, j, 3:])
            force[j] += sign[s] * f_w
            moment[j] += sign[s] * (t_w + np.cross(origin[s, j] - position[j], f_w))
    return force, moment


def _samples_for(sim: _Sim, rng: np.random.Generator) -> Samples:
    """Object samples on the readings' time base whose wrench is the summed readings."""
    n = sim.t_ns.shape[0]
    position = rng.uniform(-0.5, 0.5, (n, 3))
    force, moment = _reference_object_wrench(
        sim.rotations, sim.readings.origin, sim.readings.sign, sim.readings.wrench, position
    )
    return Samples(
        t_ns=sim.t_ns,
        position=position,
        quat_xyzw=Rotation.random(n, random_state=rng).as_quat(),
        velocity=np.zeros((n, 3)),
        angular_velocity=np.zeros((n, 3)),
        force=force,
        moment=moment,
        sensors=sim.readings,
    )


# -- 1. constant bias -------------------------------------------------------------------


def test_constant_bias_recovered_with_idle_and_loaded_periods() -> None:
    rng = np.random.default_rng(11)
    periods = [[(3.0, 6.0), (9.0, 11.5), (14.0, 16.0)], [(4.0, 7.0), (11.0, 14.5)]]
    bias0 = _small_bias(rng)
    sim = _simulate(rng, 20.0, periods, bias0)
    est = estimate_sensor_bias(sim.readings, sim.t_ns)

    assert est.estimated == (True, True)
    assert est.warnings == ()
    assert est.track.shape == sim.bias.shape
    # A few noise s.d. over the square root of the idle samples averaged (at least ~30).
    tol_f = 5.0 * FORCE_SD / np.sqrt(MIN_IDLE_IN_WINDOW)
    tol_t = 5.0 * TORQUE_SD / np.sqrt(MIN_IDLE_IN_WINDOW)
    err = np.abs(est.track - sim.bias)
    assert np.max(err[..., :3]) < tol_f
    assert np.max(err[..., 3:]) < tol_t
    for i in range(2):
        loaded, idle = _masks(sim, i)
        assert loaded.sum() > 100 and idle.sum() > 100
        assert not np.any(est.idle[i, loaded])
        assert np.all(est.idle[i, idle])
        assert np.all(est.loaded_score[i, loaded] > est.enter_threshold[i])
        # The idle score is noise only: far below the exit threshold.
        assert np.all(est.loaded_score[i, idle] < est.exit_threshold[i])


# -- 2. drift ---------------------------------------------------------------------------


def _drift_sim(rate_n_per_min: float, seed: int) -> tuple[_Sim, FloatArray]:
    """A 2-minute recording, bias drifting at ``rate_n_per_min`` (force; torque 0.01 m times
    it), loaded 3 s every 8 s on both sensors; returns (sim, drift (k, 6) per second)."""
    rng = np.random.default_rng(seed)
    k = 2
    dirs = rng.normal(size=(2 * k, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    drift = np.concatenate(
        (dirs[:k] * rate_n_per_min / 60.0, dirs[k:] * 0.01 * rate_n_per_min / 60.0), axis=1
    )
    # Start the bias so that it stays small over the recording: centred on the drift path.
    bias0 = 0.3 * _small_bias(rng) - drift * 60.0
    starts = np.arange(3.0, 112.0, 8.0)
    periods = [[(float(a), float(a) + 3.0) for a in starts]] * k
    sim = _simulate(rng, 120.0, periods, bias0, drift_per_s=drift)
    scale = np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0])
    assert np.max(np.linalg.norm(sim.bias * scale, axis=2)) < 0.9  # below bias_max_n
    return sim, drift


DRIFT_RATES = [
    pytest.param(0.075, id="0.075N_per_min"),
    # 0.6 N over the recording: beyond the grasp exit threshold from any constant bias.
    pytest.param(0.3, id="0.3N_per_min"),
]


@pytest.mark.parametrize("rate", DRIFT_RATES)
def test_drifting_bias_is_followed_through_loaded_periods(rate: float) -> None:
    sim, _drift = _drift_sim(rate, seed=21)
    est = estimate_sensor_bias(sim.readings, sim.t_ns)
    assert est.estimated == (True, True)
    tol = 0.02
    for i in range(2):
        loaded, _idle = _masks(sim, i)
        err = np.max(np.abs(est.track[i] - sim.bias[i])[:, :3], axis=1)
        assert np.max(err) < tol
        assert np.max(err[loaded]) < tol  # linear interpolation through the loaded periods
        assert np.max(np.abs(est.track[i] - sim.bias[i])[:, 3:]) < 0.001
        # The drift matters: the start bias held constant is far off at the end.
        const_err = np.linalg.norm(sim.bias[i, -1, :3] - sim.bias[i, 0, :3])
        assert const_err > 5 * tol
        if rate >= 0.3:
            assert const_err > 0.2


# -- 3, 4. sensors without an estimate ----------------------------------------------------


def test_sensor_that_never_unloads_gets_no_bias_and_a_warning() -> None:
    rng = np.random.default_rng(31)
    periods = [[(2.0, 4.0), (6.0, 8.0)], [(1.0, 3.5), (5.0, 7.0)]]
    offset = np.zeros((2, 6))
    direction = rng.normal(size=3)
    offset[1, :3] = 3.0 * direction / np.linalg.norm(direction)
    sim = _simulate(rng, 10.0, periods, _small_bias(rng), offset=offset)
    est = estimate_sensor_bias(sim.readings, sim.t_ns)

    assert est.estimated == (True, False)
    assert np.all(est.track[1] == 0.0)
    assert len(est.warnings) == 1
    assert NAMES[1] in est.warnings[0] and NAMES[0] not in est.warnings[0]
    assert np.max(np.abs(est.track[0] - sim.bias[0])[:, :3]) < 5 * FORCE_SD / np.sqrt(30)


def test_which_skips_a_sensor_without_warning() -> None:
    rng = np.random.default_rng(41)
    periods = [[(2.0, 4.0), (6.0, 8.0)], [(1.0, 3.5), (5.0, 7.0)]]
    sim = _simulate(rng, 10.0, periods, _small_bias(rng))
    full = estimate_sensor_bias(sim.readings, sim.t_ns)
    assert full.estimated == (True, True)  # sensor 1 could be estimated ...
    est = estimate_sensor_bias(sim.readings, sim.t_ns, which=(True, False))
    assert est.estimated == (True, False)  # ... but is not asked for
    assert est.warnings == ()
    assert np.all(est.track[1] == 0.0)
    assert not np.any(est.idle[1])
    np.testing.assert_array_equal(est.track[0], full.track[0])
    assert np.max(np.abs(est.track[0] - sim.bias[0])[:, :3]) < 5 * FORCE_SD / np.sqrt(30)


# -- 5, 6, 7. the object wrench -----------------------------------------------------------


def test_object_wrench_matches_per_sample_reference_and_is_linear() -> None:
    rng = np.random.default_rng(51)
    sim = _simulate(rng, 0.5, [[(0.1, 0.4)], [(0.2, 0.45)]], _small_bias(rng))
    n = sim.t_ns.shape[0]
    position = rng.uniform(-0.5, 0.5, (n, 3))
    values = rng.normal(size=(2, n, 6))
    force, moment = object_wrench_of_sensor_values(sim.readings, values, position)
    ref_f, ref_m = _reference_object_wrench(
        sim.rotations, sim.readings.origin, SIGNS, values, position
    )
    np.testing.assert_allclose(force, ref_f, rtol=0, atol=1e-12)
    np.testing.assert_allclose(moment, ref_m, rtol=0, atol=1e-12)

    other = rng.normal(size=(2, n, 6))
    a, b = 2.5, -0.75
    f_ab, m_ab = object_wrench_of_sensor_values(sim.readings, a * values + b * other, position)
    f_o, m_o = object_wrench_of_sensor_values(sim.readings, other, position)
    np.testing.assert_allclose(f_ab, a * force + b * f_o, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m_ab, a * moment + b * m_o, rtol=0, atol=1e-12)


def test_remove_sensor_bias_subtracts_the_track_everywhere() -> None:
    rng = np.random.default_rng(61)
    sim = _simulate(rng, 3.0, [[(1.0, 2.0)], [(0.5, 1.5)]], _small_bias(rng))
    samples = _samples_for(sim, rng)
    est = estimate_sensor_bias(sim.readings, sim.t_ns)
    assert np.max(np.abs(est.track)) > 0.01  # a real bias is removed
    cleaned = remove_sensor_bias(samples, est)

    assert cleaned.sensors is not None and cleaned.force is not None
    assert cleaned.moment is not None
    ref_f, ref_m = _reference_object_wrench(
        sim.rotations, sim.readings.origin, SIGNS, sim.readings.wrench - est.track,
        samples.position,
    )
    np.testing.assert_allclose(cleaned.force, ref_f, rtol=0, atol=1e-10)
    np.testing.assert_allclose(cleaned.moment, ref_m, rtol=0, atol=1e-10)
    np.testing.assert_allclose(cleaned.sensors.wrench, sim.readings.wrench - est.track,
                               rtol=0, atol=1e-15)
    assert cleaned.sensors.names == NAMES
    assert cleaned.sensors.sign == SIGNS
    np.testing.assert_array_equal(cleaned.sensors.rotation, sim.readings.rotation)
    np.testing.assert_array_equal(cleaned.sensors.origin, sim.readings.origin)
    for name in ("t_ns", "position", "quat_xyzw", "velocity", "angular_velocity"):
        np.testing.assert_array_equal(getattr(cleaned, name), getattr(samples, name))

    bare = Samples(samples.t_ns, samples.position, samples.quat_xyzw, samples.velocity,
                   samples.angular_velocity, samples.force, samples.moment)
    assert remove_sensor_bias(bare, est) is bare


def test_pinch_cancels_in_object_wrench_but_loads_each_sensor() -> None:
    rng = np.random.default_rng(71)
    duration, period = 6.0, (2.0, 4.0)
    n = round(duration * RATE_HZ)
    t_ns = _stamps(n)
    t_s = (t_ns - t_ns[0]).astype(np.float64) * 1e-9
    # Arms held in different, slowly turning orientations (the score smooths the readings
    # in each sensor's frame, so the sensor axes must move smoothly like a real arm's).
    rotations = tuple(
        Rotation.from_rotvec(np.outer(0.3 * np.sin(t_s / duration * np.pi), rng.normal(size=3)))
        * Rotation.random(random_state=rng)
        for _ in range(2)
    )
    centre = rng.uniform(-0.5, 0.5, 3)
    wobble = 0.005 * np.sin(np.outer(t_s, rng.uniform(0.5, 2.0, 3)))
    gap = np.array([0.04, 0.01, -0.02]) + wobble
    origin = np.stack((centre - gap / 2, centre + gap / 2))
    u = (origin[1] - origin[0]) / np.linalg.norm(origin[1] - origin[0], axis=1)[:, None]
    pinch_n = 4.0 * _envelope(t_s, *period)[:, None]
    world = (pinch_n * u, -pinch_n * u)  # arm 0 pushes towards arm 1 and vice versa
    pinch = np.zeros((2, n, 6))
    for s in range(2):
        pinch[s, :, :3] = SIGNS[s] * rotations[s].inv().apply(world[s])  # message values
    bias = _small_bias(rng)
    noise = np.concatenate(
        (rng.normal(0.0, FORCE_SD, (2, n, 3)), rng.normal(0.0, TORQUE_SD, (2, n, 3))), axis=2
    )
    readings = SensorReadings(NAMES, bias[:, None, :] + noise + pinch, (True, True),
                              np.stack([r.as_matrix() for r in rotations]), origin, SIGNS)
    position = centre + 0.01 * np.sin(np.outer(t_s, rng.uniform(0.5, 2.0, 3)))

    # The pinch alone: zero object force and zero moment (the forces share their line).
    f_p, m_p = object_wrench_of_sensor_values(readings, pinch, position)
    assert np.max(np.linalg.norm(pinch[..., :3], axis=-1)) > 3.9  # each arm reads 4 N
    np.testing.assert_allclose(f_p, 0.0, atol=1e-12)
    np.testing.assert_allclose(m_p, 0.0, atol=1e-12)

    est = estimate_sensor_bias(readings, t_ns)
    assert est.estimated == (True, True)
    inside = (t_s > period[0] + MARGIN_S) & (t_s < period[1] - MARGIN_S)
    away = (t_s < period[0] - MARGIN_S) | (t_s > period[1] + MARGIN_S)
    for s in range(2):
        assert np.all(est.loaded_score[s, inside] > max(3.0, est.enter_threshold[s]))
        assert not np.any(est.idle[s, inside])
        assert np.all(est.idle[s, away])
    # The summed, bias-free object wrench shows nothing but noise during the pinch.
    f_obj, _m_obj = object_wrench_of_sensor_values(readings, readings.wrench - est.track,
                                                   position)
    assert np.max(np.linalg.norm(f_obj[inside], axis=1)) < 0.1


# -- 8. summary ---------------------------------------------------------------------------


@pytest.mark.parametrize("rate", DRIFT_RATES)
def test_summary_reports_mean_bias_and_drift_rate(rate: float) -> None:
    sim, drift = _drift_sim(rate, seed=81)
    est = estimate_sensor_bias(sim.readings, sim.t_ns)
    summary = est.summary(NAMES, sim.t_ns)
    assert set(summary) == set(NAMES)
    for i, name in enumerate(NAMES):
        entry = summary[name]
        assert entry["estimated"] is True
        np.testing.assert_allclose(entry["force_n"], np.mean(sim.bias[i, :, :3], axis=0),
                                   atol=0.01)
        np.testing.assert_allclose(entry["torque_nm"], np.mean(sim.bias[i, :, 3:], axis=0),
                                   atol=5e-4)
        expected_rate = np.linalg.norm(drift[i, :3]) * 60.0
        assert entry["force_drift_n_per_min"] == pytest.approx(expected_rate, rel=0.2)
        _loaded, idle = _masks(sim, i)
        assert entry["idle_fraction"] >= np.mean(idle) - 0.01


# -- 9. SensorReadings ------------------------------------------------------------------


def _valid_parts(k: int = 2, n: int = 5) -> dict[str, Any]:
    rng = np.random.default_rng(91)
    return {
        "names": NAMES[:k],
        "wrench": rng.normal(size=(k, n, 6)),
        "separate": (True, False)[:k],
        "rotation": Rotation.random(k * n, random_state=rng).as_matrix().reshape(k, n, 3, 3),
        "origin": rng.normal(size=(k, n, 3)),
        "sign": SIGNS[:k],
    }


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("wrench", np.zeros((2, 5))),
        ("wrench", np.zeros((3, 5, 6))),
        ("wrench", np.zeros((2, 5, 5))),
        ("separate", (True,)),
        ("sign", (1, -1, 1)),
        ("rotation", np.zeros((2, 4, 3, 3))),
        ("rotation", np.zeros((2, 5, 3))),
        ("origin", np.zeros((2, 5, 2))),
        ("origin", np.zeros((1, 5, 3))),
        ("wrench", np.full((2, 5, 6), np.nan)),
    ],
)
def test_sensor_readings_reject_bad_shapes(field: str, value: object) -> None:
    parts = _valid_parts()
    SensorReadings(**parts)  # the valid parts are accepted
    parts[field] = value
    with pytest.raises(CoreError):
        SensorReadings(**parts)


def test_sensor_readings_select_and_samples_carry_them() -> None:
    parts = _valid_parts(n=8)
    readings = SensorReadings(**parts)
    index_forms = [np.array([6, 1, 3]), slice(2, 7, 2),
                   np.array([True, False, True, True, False, False, True, False])]
    for index in index_forms:
        sub = readings.select(index)
        np.testing.assert_array_equal(sub.wrench, readings.wrench[:, index])
        np.testing.assert_array_equal(sub.rotation, readings.rotation[:, index])
        np.testing.assert_array_equal(sub.origin, readings.origin[:, index])
        assert (sub.names, sub.separate, sub.sign) == (readings.names, readings.separate,
                                                      readings.sign)
    # One particular sample: each field's row of that sample, for both sensors.
    sub = readings.select(np.array([4]))
    for s in range(2):
        np.testing.assert_array_equal(sub.wrench[s, 0], parts["wrench"][s, 4])
        np.testing.assert_array_equal(sub.rotation[s, 0], parts["rotation"][s, 4])
        np.testing.assert_array_equal(sub.origin[s, 0], parts["origin"][s, 4])

    n = 8
    rng = np.random.default_rng(92)
    samples = Samples(
        t_ns=_stamps(n),
        position=rng.normal(size=(n, 3)),
        quat_xyzw=Rotation.random(n, random_state=rng).as_quat(),
        velocity=np.zeros((n, 3)),
        angular_velocity=np.zeros((n, 3)),
        force=np.zeros((n, 3)),
        moment=np.zeros((n, 3)),
        sensors=readings,
    )
    picked = samples.select(np.array([7, 0, 5]))
    assert picked.sensors is not None
    np.testing.assert_array_equal(picked.sensors.wrench, readings.wrench[:, [7, 0, 5]])
    np.testing.assert_array_equal(picked.sensors.origin, readings.origin[:, [7, 0, 5]])
    np.testing.assert_array_equal(picked.t_ns, samples.t_ns[[7, 0, 5]])
    with pytest.raises(CoreError):  # sensors on another number of samples
        Samples(samples.t_ns[:7], samples.position[:7], samples.quat_xyzw[:7],
                samples.velocity[:7], samples.angular_velocity[:7], sensors=readings)
