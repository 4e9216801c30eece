"""Tests of cgi_infer.core.evaluate: matching, classification, geometric and fit scores.

Expected values are computed independently in the tests (by hand or with explicit
trigonometry), never copied from the implementation's output.
"""

from __future__ import annotations

import math
import statistics as pystats
from typing import Any

import numpy as np
import pytest

from cgi_infer.core.evaluate import (
    MISSED,
    EvaluationDataError,
    direction_angle_deg,
    evaluate,
    iou_matrix,
    match_segments,
    parse_report,
    parse_truth,
    plane_offset_error,
    point_line_distance,
    recording_stem,
)
from cgi_infer.errors import CgiError

T0 = 1_700_000_000.0  # epoch-like clock, as real recordings use

# Parameters of one segment of each type (docs/format.md names).
PARAMS: dict[str, dict[str, Any]] = {
    "fixed_point": {"point_world": [0.4, -0.1, 0.3], "point_body": [0.0, 0.0, 0.12]},
    "point_on_plane": {
        "plane_normal_world": [0.0, 0.6, 0.8],
        "plane_offset": 0.25,
        "point_body": [0.01, 0.0, -0.09],
    },
    "concentric_cylinder": {
        "axis_direction_world": [1.0, 0.0, 0.0],
        "axis_point_world": [0.0, 0.2, 0.5],
        "point_body": [0.0, 0.03, 0.0],
    },
    "planar": {
        "plane_normal_world": [0.0, 0.0, 1.0],
        "plane_offset": 0.8,
        "normal_body": [0.0, 1.0, 0.0],
    },
    "prismatic": {"axis_direction_world": [0.0, 1.0, 0.0], "axis_point_world": [0.5, 0.0, 0.7]},
    "axial_rotation": {
        "axis_direction_world": [0.0, 0.0, 1.0],
        "axis_point_world": [0.3, 0.1, 0.0],
        "radius": 0.21,
    },
}


def truth_seg(start: float, end: float, kind: str, params: dict[str, Any] | None = None) -> dict:
    return {"start": T0 + start, "end": T0 + end, "type": kind, "params": params or {}}


def rep_seg(
    start: float,
    end: float,
    kind: str,
    params: dict[str, Any] | None = None,
    fit_mean: float | None = None,
) -> dict:
    seg: dict[str, Any] = {
        "start": T0 + start,
        "end": T0 + end,
        "constraint": kind,
        "parameters": params or {},
    }
    if fit_mean is not None:
        seg["fit_error"] = {"mean": fit_mean, "max": 3 * fit_mean}
    return seg


def run(truth_segments: list[dict], report_segments: list[dict] | None, min_iou: float = 0.5):
    truth = parse_truth([{"file": "recs/take_01.mcap", "segments": truth_segments}])
    reports = {} if report_segments is None else {"take_01": parse_report(
        {"segments": report_segments}
    )}  # fmt: skip
    return evaluate(truth, reports, min_iou=min_iou)


def only_type(result, kind: str):
    (summary,) = [t for t in result.per_type if t.type == kind]
    return summary


# --------------------------------------------------------------------------- basics


def test_perfect_match_all_types_accuracy_one_and_zero_errors() -> None:
    truth, report = [], []
    for k, (kind, params) in enumerate(PARAMS.items()):
        truth.append(truth_seg(10 * k, 10 * k + 5, kind, params))
        report.append(rep_seg(10 * k, 10 * k + 5, kind, params, fit_mean=1e-3))
    result = run(truth, report)

    assert result.accuracy == 1.0
    assert result.accuracy_found == 1.0
    assert result.n_truth == result.n_correct == len(PARAMS)
    assert result.segmentation.missed == 0
    assert result.segmentation.invented == 0
    assert result.segmentation.iou is not None
    assert result.segmentation.iou.min == pytest.approx(1.0)
    assert result.segmentation.abs_start_error_s is not None
    assert result.segmentation.abs_start_error_s.max == 0.0
    assert result.segmentation.abs_end_error_s is not None
    assert result.segmentation.abs_end_error_s.max == 0.0
    for kind in PARAMS:
        summary = only_type(result, kind)
        assert summary.accuracy == 1.0
        assert result.confusion[kind][kind] == 1
        assert sum(result.confusion[kind].values()) == 1
        assert summary.errors, kind  # every type has at least one metric
        for stats in summary.errors.values():
            assert stats.max == pytest.approx(0.0, abs=1e-9)
    # the metrics expected for the axial rotation
    assert set(only_type(result, "axial_rotation").errors) == {
        "axis_direction_world_deg",
        "axis_point_world_mm",
        "axis_line_distance_mm",
        "radius_mm",
    }
    assert set(only_type(result, "planar").errors) == {
        "plane_normal_world_deg",
        "plane_offset_mm",
        "normal_body_deg",
    }


def test_misclassification_enters_the_confusion_matrix() -> None:
    truth = [
        truth_seg(0, 5, "fixed_point", PARAMS["fixed_point"]),
        truth_seg(10, 15, "fixed_point", PARAMS["fixed_point"]),
        truth_seg(20, 25, "prismatic", PARAMS["prismatic"]),
        truth_seg(30, 35, "planar", PARAMS["planar"]),
    ]
    report = [
        rep_seg(0, 5, "fixed_point", PARAMS["fixed_point"]),
        rep_seg(10, 15, "point_on_plane", PARAMS["point_on_plane"]),
        rep_seg(20, 25, "prismatic", PARAMS["prismatic"]),
        rep_seg(30, 35, "unknown"),
    ]
    result = run(truth, report)
    assert result.confusion["fixed_point"]["fixed_point"] == 1
    assert result.confusion["fixed_point"]["point_on_plane"] == 1
    assert result.confusion["planar"]["unknown"] == 1
    assert result.confusion["prismatic"]["prismatic"] == 1
    assert "unknown" in result.reported_types
    assert result.reported_types[-1] == MISSED
    assert only_type(result, "fixed_point").accuracy == 0.5
    assert only_type(result, "planar").accuracy == 0.0
    assert result.accuracy == 2 / 4
    # no geometric errors for the wrongly classified segments
    wrong = [r for r in result.segments if not r.correct]
    assert len(wrong) == 2
    assert all(not r.errors and r.fit_error_mean is None for r in wrong)


def test_missed_and_invented_segments() -> None:
    truth = [truth_seg(0, 10, "prismatic"), truth_seg(20, 30, "planar")]
    report = [rep_seg(0.5, 10, "prismatic"), rep_seg(40, 50, "planar"), rep_seg(60, 61, "unknown")]
    result = run(truth, report)
    seg = result.segmentation
    assert (seg.n_truth, seg.found, seg.missed, seg.invented) == (2, 1, 1, 2)
    assert result.confusion["planar"][MISSED] == 1
    missed = [r for r in result.segments if r.reported_type == MISSED]
    assert len(missed) == 1
    assert missed[0].truth_index == 1
    assert missed[0].iou is None
    assert missed[0].truth_start == pytest.approx(T0 + 20)
    assert sorted(s.report_index for s in result.invented) == [1, 2]
    assert {s.reported_type for s in result.invented} == {"planar", "unknown"}
    assert result.accuracy == 0.5
    assert result.accuracy_found == 1.0
    assert only_type(result, "planar").accuracy_found is None


def test_missing_report_misses_all_segments() -> None:
    truth = [truth_seg(0, 10, "prismatic"), truth_seg(20, 30, "planar")]
    result = run(truth, None)
    assert result.missing_reports == ("recs/take_01.mcap",)
    assert result.segmentation.missed == 2
    assert result.segmentation.found == 0
    assert result.accuracy == 0.0
    assert result.accuracy_found is None
    assert result.segmentation.iou is None


def test_reports_of_unknown_recordings_are_ignored() -> None:
    truth = parse_truth([{"file": "a.mcap", "segments": [truth_seg(0, 1, "planar")]}])
    reports = {
        "a": parse_report({"segments": [rep_seg(0, 1, "planar")]}),
        "other": parse_report({"segments": [rep_seg(0, 1, "planar")]}),
    }
    result = evaluate(truth, reports)
    assert result.invented == ()
    assert result.accuracy == 1.0


# --------------------------------------------------------------------------- IoU, matching


def test_iou_by_hand_and_boundary_errors() -> None:
    ns = 1_000_000_000
    t = np.array([[0, 10 * ns]], dtype=np.int64)
    r = np.array([[5 * ns, 20 * ns], [2 * ns, 12 * ns], [10 * ns, 11 * ns]], dtype=np.int64)
    iou = iou_matrix(t, r)
    # [0,10] & [5,20]: 5 / 20; [0,10] & [2,12]: 8 / 12; touching at 10: 0
    np.testing.assert_allclose(iou, [[5 / 20, 8 / 12, 0.0]])

    result = run([truth_seg(0, 10, "planar")], [rep_seg(2, 12, "planar")])
    (seg,) = result.segments
    assert seg.iou == pytest.approx(8 / 12)
    assert seg.start_error_s == pytest.approx(2.0, abs=1e-6)
    assert seg.end_error_s == pytest.approx(2.0, abs=1e-6)

    # IoU 0.25 < 0.5: no match, one missed and one invented
    result = run([truth_seg(0, 10, "planar")], [rep_seg(5, 20, "planar")])
    assert result.segmentation.missed == 1
    assert result.segmentation.invented == 1
    # ... unless the threshold is lowered
    assert run([truth_seg(0, 10, "planar")], [rep_seg(5, 20, "planar")], 0.2).accuracy == 1.0


def test_epoch_clock_boundary_error_precision() -> None:
    result = run([truth_seg(3.25, 11.9, "planar")], [rep_seg(3.5, 11.65, "planar")])
    (seg,) = result.segments
    assert seg.start_error_s == pytest.approx(0.25, abs=1e-6)
    assert seg.end_error_s == pytest.approx(-0.25, abs=1e-6)
    assert seg.iou == pytest.approx((11.65 - 3.5) / (11.9 - 3.25), abs=1e-6)


def test_matching_is_one_to_one_and_maximises_iou() -> None:
    # Two reported segments overlap the same truth segment well: only one can match.
    result = run(
        [truth_seg(0, 10, "planar")], [rep_seg(0, 9, "planar"), rep_seg(1, 10.5, "planar")]
    )
    assert result.segmentation.found == 1
    assert result.segmentation.invented == 1
    (seg,) = result.segments
    assert seg.report_index == 0  # IoU 0.9 beats 9 / 10.5
    assert seg.iou == pytest.approx(0.9)


def test_match_segments_prefers_the_best_total() -> None:
    # Greedy by IoU takes (0, 0) at 0.8 and leaves truth 1 with nothing valid (total 0.8);
    # the optimum pairs (0, 1) and (1, 0) (total 1.45).
    iou = np.array([[0.8, 0.7], [0.75, 0.0]])
    assert match_segments(iou, 0.5) == [(0, 1), (1, 0)]
    assert match_segments(np.zeros((0, 3)), 0.5) == []
    assert match_segments(np.array([[0.49]]), 0.5) == []


def test_min_iou_must_be_in_range() -> None:
    with pytest.raises(CgiError):
        run([truth_seg(0, 1, "planar")], [], min_iou=0.0)


# --------------------------------------------------------------------------- geometry


def test_sign_flipped_normal_with_flipped_offset_is_zero_error() -> None:
    n = np.array([0.0, 0.6, 0.8])
    d = 0.25
    flipped = {"plane_normal_world": list(-n), "plane_offset": -d, "point_body": [0.01, 0.0, -0.09]}
    truth = [truth_seg(0, 5, "point_on_plane", PARAMS["point_on_plane"])]
    (seg,) = run(truth, [rep_seg(0, 5, "point_on_plane", flipped)]).segments
    assert seg.errors["plane_normal_world_deg"] == pytest.approx(0.0, abs=1e-9)
    assert seg.errors["plane_offset_mm"] == pytest.approx(0.0, abs=1e-9)
    # a non-unit reported normal describes the same plane
    scaled = dict(flipped, plane_normal_world=list(-3 * n), plane_offset=-3 * d)
    (seg,) = run(truth, [rep_seg(0, 5, "point_on_plane", scaled)]).segments
    assert seg.errors["plane_offset_mm"] == pytest.approx(0.0, abs=1e-9)
    # flipping only the normal is a different plane: offset error 2 d
    wrong = dict(flipped, plane_offset=d)
    (seg,) = run(truth, [rep_seg(0, 5, "point_on_plane", wrong)]).segments
    assert seg.errors["plane_offset_mm"] == pytest.approx(2 * d * 1e3)
    assert seg.errors["plane_normal_world_deg"] == pytest.approx(0.0, abs=1e-9)


def test_plane_offset_error_vectorised() -> None:
    n_true = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    n_rep = np.array([[0.0, 0.0, -2.0], [1.0, 0.0, 0.0]])
    err = plane_offset_error(n_true, np.array([1.0, 0.5]), n_rep, np.array([-2.2, 0.4]))
    np.testing.assert_allclose(err, [0.1, 0.1], atol=1e-12)


@pytest.mark.parametrize("angle_deg", [0.01, 3.0, 27.5, 89.0])
@pytest.mark.parametrize("flip", [1.0, -1.0])
def test_axis_rotated_by_known_angle(angle_deg: float, flip: float) -> None:
    true_axis = np.array([1.0, 2.0, 2.0]) / 3.0
    perp = np.array([2.0, -1.0, 0.0]) / math.sqrt(5.0)  # orthogonal to true_axis
    a = math.radians(angle_deg)
    rotated = flip * (math.cos(a) * true_axis + math.sin(a) * perp)
    truth_params = dict(PARAMS["axial_rotation"], axis_direction_world=list(true_axis))
    rep_params = dict(truth_params, axis_direction_world=list(rotated))
    (seg,) = run(
        [truth_seg(0, 5, "axial_rotation", truth_params)],
        [rep_seg(0, 5, "axial_rotation", rep_params)],
    ).segments
    assert seg.errors["axis_direction_world_deg"] == pytest.approx(angle_deg, rel=1e-9, abs=1e-9)
    assert seg.errors["radius_mm"] == pytest.approx(0.0, abs=1e-12)


def test_direction_angle_up_to_sign_is_at_most_90() -> None:
    a = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    b = np.array([[-1.0, 1.0, 0.0], [0.0, 0.0, 5.0], [0.0, -2.0, 0.0]])
    np.testing.assert_allclose(direction_angle_deg(a, b), [45.0, 90.0, 0.0], atol=1e-12)


def test_axis_shifted_by_known_distance() -> None:
    axis = np.array([0.0, 0.0, 1.0])
    point = np.array([0.3, 0.1, 0.0])
    shift_perp = 0.004 * np.array([0.6, 0.8, 0.0])  # 4 mm across the axis
    shift_along = np.array([0.0, 0.0, 0.05])  # 50 mm along it: the same line
    truth_params = {"axis_direction_world": list(axis), "axis_point_world": list(point)}
    cases = [
        (shift_perp, 4.0, 4.0),
        (shift_along, 50.0, 0.0),
        (shift_perp + shift_along, math.hypot(4.0, 50.0), 4.0),
    ]
    for shift, point_mm, line_mm in cases:
        rep_params = dict(truth_params, axis_point_world=list(point + shift))
        (seg,) = run(
            [truth_seg(0, 5, "prismatic", truth_params)],
            [rep_seg(0, 5, "prismatic", rep_params)],
        ).segments
        assert seg.errors["axis_point_world_mm"] == pytest.approx(point_mm)
        assert seg.errors["axis_line_distance_mm"] == pytest.approx(line_mm, abs=1e-9)


def test_point_line_distance_by_hand() -> None:
    d = point_line_distance(
        np.array([[1.0, 1.0, 7.0], [0.0, 0.0, 0.0]]),
        np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]),
        np.array([[0.0, 0.0, 2.0], [1.0, 1.0, 1.0]]),
    )
    np.testing.assert_allclose(d, [math.sqrt(2.0), 0.0], atol=1e-12)


def test_point_and_radius_errors_in_mm() -> None:
    truth_params = PARAMS["fixed_point"]
    rep_params = {"point_world": [0.4, -0.1, 0.303], "point_body": [0.0, 0.004, 0.12]}
    (seg,) = run(
        [truth_seg(0, 5, "fixed_point", truth_params)], [rep_seg(0, 5, "fixed_point", rep_params)]
    ).segments
    assert seg.errors["point_world_mm"] == pytest.approx(3.0)
    assert seg.errors["point_body_mm"] == pytest.approx(4.0)
    rep_rot = dict(PARAMS["axial_rotation"], radius=0.2035)
    (seg,) = run(
        [truth_seg(0, 5, "axial_rotation", PARAMS["axial_rotation"])],
        [rep_seg(0, 5, "axial_rotation", rep_rot)],
    ).segments
    assert seg.errors["radius_mm"] == pytest.approx(6.5)


# --------------------------------------------------------------------------- Table 1


def test_fit_error_statistics_by_hand() -> None:
    fits = [0.001, 0.002, 0.0045]
    truth = [truth_seg(10 * k, 10 * k + 5, "prismatic") for k in range(4)]
    report = [rep_seg(10 * k, 10 * k + 5, "prismatic", fit_mean=f) for k, f in enumerate(fits)]
    report.append(rep_seg(30, 35, "planar", fit_mean=1.0))  # misclassified: excluded
    result = run(truth, report)
    fit = only_type(result, "prismatic").fit_error
    assert fit is not None
    assert fit.n == 3
    assert fit.mean == pytest.approx(sum(fits) / 3)
    assert fit.sd == pytest.approx(pystats.stdev(fits))
    assert fit.min == pytest.approx(0.001)
    assert fit.max == pytest.approx(0.0045)
    assert only_type(result, "prismatic").accuracy == 0.75

    # one segment: s.d. undefined
    result = run([truth_seg(0, 1, "planar")], [rep_seg(0, 1, "planar", fit_mean=0.002)])
    fit = only_type(result, "planar").fit_error
    assert fit is not None
    assert (fit.n, fit.sd, fit.mean) == (1, None, 0.002)


def test_geometric_error_statistics_over_segments() -> None:
    truth_params = {"point_world": [0.0, 0.0, 0.0]}
    offsets_mm = [1.0, 2.0, 6.0]
    truth = [truth_seg(10 * k, 10 * k + 5, "fixed_point", truth_params) for k in range(3)]
    report = [
        rep_seg(10 * k, 10 * k + 5, "fixed_point", {"point_world": [0.0, mm / 1e3, 0.0]})
        for k, mm in enumerate(offsets_mm)
    ]
    stats = only_type(run(truth, report), "fixed_point").errors["point_world_mm"]
    assert stats.n == 3
    assert stats.mean == pytest.approx(3.0)
    assert stats.median == pytest.approx(2.0)
    assert stats.max == pytest.approx(6.0)


def test_point_on_line_errors() -> None:
    """The line's direction up to sign, its point nearest the origin, and the true point's
    distance from the reported line; the body point."""
    truth_params = {"line_direction_world": [0.0, 0.0, 1.0], "line_point_world": [0.1, 0.0, 0.0],
                    "point_body": [0.0, 0.0, 0.05]}
    tilt = np.radians(2.0)
    reported = {"line_direction_world": [0.0, -np.sin(tilt), -np.cos(tilt)],  # flipped sign
                "line_point_world": [0.1, 0.003, 0.0], "point_body": [0.0, 0.001, 0.05]}
    truth = [truth_seg(0, 5, "point_on_line", truth_params)]
    report = [rep_seg(0, 5, "point_on_line", reported)]
    errors = only_type(run(truth, report), "point_on_line").errors
    assert errors["line_direction_world_deg"].mean == pytest.approx(2.0)
    assert errors["line_point_world_mm"].mean == pytest.approx(3.0)
    assert errors["line_distance_mm"].mean == pytest.approx(3.0 * np.cos(tilt))
    assert errors["point_body_mm"].mean == pytest.approx(1.0)


def test_screw_pitch_error_is_the_lead_error() -> None:
    truth_params = {"axis_direction_world": [0.0, 0.0, 1.0], "axis_point_world": [0.1, 0.0, 0.0],
                    "pitch_m_per_rad": 0.001}
    reported = dict(truth_params, pitch_m_per_rad=0.0011)
    truth = [truth_seg(0, 5, "screw", truth_params)]
    report = [rep_seg(0, 5, "screw", reported)]
    errors = only_type(run(truth, report), "screw").errors
    assert errors["pitch_mm_per_turn"].mean == pytest.approx(2 * np.pi * 0.1)
    assert errors["axis_direction_world_deg"].mean == pytest.approx(0.0)


# --------------------------------------------------------------------------- parsing


def test_unknown_keys_and_parameters_are_ignored() -> None:
    base_truth = [truth_seg(0, 5, "axial_rotation", PARAMS["axial_rotation"])]
    base_report = [rep_seg(0, 5, "axial_rotation", PARAMS["axial_rotation"], fit_mean=0.001)]
    plain = run(base_truth, base_report)

    noisy_truth_seg = dict(base_truth[0], noise=12, params=dict(PARAMS["axial_rotation"], k=[1]))
    noisy_report_seg = dict(
        base_report[0],
        dof=1,
        votes={"planar": 3},
        candidates=[{"constraint": "planar"}],
        parameters=dict(PARAMS["axial_rotation"], something_new="x"),
    )
    truth = parse_truth(
        [{"file": "recs/take_01.mcap", "config": "c.yaml", "tool": "t", "weather": "fine",
          "segments": [noisy_truth_seg]}]
    )  # fmt: skip
    report = parse_report(
        {"schema_version": 1, "future_key": {"a": 1}, "segments": [noisy_report_seg]}
    )
    noisy = evaluate(truth, {"take_01": report})
    assert noisy.segments == plain.segments
    assert noisy.confusion == plain.confusion


def test_unknown_types_are_compared_as_strings() -> None:
    result = run(
        [truth_seg(0, 5, "gear_mesh", {"ratio": 3}), truth_seg(10, 15, "gear_mesh")],
        [rep_seg(0, 5, "gear_mesh"), rep_seg(10, 15, "planar")],
    )
    assert only_type(result, "gear_mesh").accuracy == 0.5
    assert result.confusion["gear_mesh"]["planar"] == 1


@pytest.mark.parametrize(
    ("document", "fragment"),
    [
        ({"file": "a"}, "top level: expected a list"),
        ([{"segments": []}], "[0]: missing key 'file'"),
        ([{"file": "a.mcap"}], "[0]: missing key 'segments'"),
        ([{"file": "a.mcap", "segments": {}}], "[0].segments: expected a list"),
        ([{"file": "a.mcap", "segments": [{"end": 1, "type": "planar"}]}], "missing key 'start'"),
        ([{"file": "a.mcap", "segments": [{"start": "x", "end": 1, "type": "planar"}]}],
         "[0].segments[0].start: expected a number"),
        ([{"file": "a.mcap", "segments": [{"start": 2, "end": 1, "type": "planar"}]}],
         "before start"),
        ([{"file": "a.mcap", "segments": [{"start": 0, "end": 1, "type": "planar",
                                           "params": {"plane_normal_world": [0, 0]}}]}],
         "[0].segments[0].params.plane_normal_world: expected a list of 3 numbers"),
        ([{"file": "a.mcap", "segments": [{"start": 0, "end": 1, "type": "planar",
                                           "params": {"plane_normal_world": [0, 0, 0]}}]}],
         "cannot be zero"),
        ([{"file": "a.mcap", "segments": [{"start": 0, "end": float("nan"), "type": "p"}]}],
         "not a finite number"),
        ([{"file": "x/a.mcap", "segments": []}, {"file": "y/a.bag", "segments": []}],
         "stem 'a' also used by [0]"),
    ],
)  # fmt: skip
def test_malformed_truth_names_the_key(document: object, fragment: str) -> None:
    with pytest.raises(EvaluationDataError) as info:
        parse_truth(document)
    assert fragment in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("document", "fragment"),
    [
        ([], "top level: expected an object"),
        ({"recording": "a"}, "top level: missing key 'segments'"),
        ({"segments": [{"start": 0, "end": 1}]}, "segments[0]: missing key 'constraint'"),
        ({"segments": [{"start": 0, "end": 1, "constraint": "planar",
                        "fit_error": {"mean": "big"}}]}, "segments[0].fit_error.mean"),
        ({"segments": [{"start": 0, "end": 1, "constraint": "planar",
                        "parameters": {"radius": True}}]}, "segments[0].parameters.radius"),
    ],
)  # fmt: skip
def test_malformed_report_names_the_key(document: object, fragment: str) -> None:
    with pytest.raises(EvaluationDataError, match=None) as info:
        parse_report(document)
    assert fragment in str(info.value)


def test_recording_stem() -> None:
    assert recording_stem("data/take_07.mcap") == "take_07"
    assert recording_stem("/abs/take_07.bag") == "take_07"
    assert recording_stem("bags/rosbag2_2024_01_01/") == "rosbag2_2024_01_01"
    assert recording_stem("C:\\rec\\take_03.csv") == "take_03"
    assert recording_stem("take.v2.mcap") == "take.v2"
