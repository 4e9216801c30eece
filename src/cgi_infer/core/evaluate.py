"""Scoring constraint reports against ground truth (``cgi eval``), pure numerics.

Inputs are the parsed JSON documents of the report and truth formats (docs/format.md);
outputs are plain result records (:class:`EvaluationResult`) that the I/O layer renders
as a table, JSON or Markdown. Nothing here reads or writes files.

Conventions:
- Times come in as float seconds (the recording's clock) and are held as int64
  nanoseconds (:func:`seconds_to_ns`); boundary errors go out as float seconds,
  ``reported - truth`` (positive = the report starts/ends later than the truth).
- A truth segment and a reported segment of the same recording match when their
  temporal IoU is at least ``min_iou`` (default 0.5); the one-to-one assignment
  maximises the summed IoU of the valid pairs (Hungarian method).
- Directions (axes, normals) are compared up to sign: the error is the angle between
  the lines, in [0, 90] degrees. ``plane_offset`` is compared after flipping the reported
  normal *and* offset to the truth's side, both planes normalised to unit normals.
- Distances are reported in millimetres, angles in degrees.
- Unknown keys, unknown parameters and unknown constraint types are ignored (types are
  compared as strings; geometric errors are computed for the parameters both segments
  carry).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import PurePosixPath, PureWindowsPath
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.confidence import calibration_table
from cgi_infer.core.constraint_types import CONSTRAINT_TYPES
from cgi_infer.core.errors import CoreError
from cgi_infer.core.rotations import matrices_from_rotvecs, rotvecs_from_matrices
from cgi_infer.core.timebase import ns_to_seconds, seconds_to_ns

#: The constraint types (docs/format.md), in the order tables list them.
KNOWN_TYPES: tuple[str, ...] = CONSTRAINT_TYPES
#: Reported type of a segment no model explains.
UNKNOWN = "unknown"
#: Reported type of a truth segment no reported segment matches.
MISSED = "missed"

#: Parameters that are 3-vectors, and the scalar ones (docs/format.md, Report).
VECTOR_PARAMETERS: frozenset[str] = frozenset(
    {
        "point_world",
        "point_body",
        "axis_direction_world",
        "axis_point_world",
        "plane_normal_world",
        "normal_body",
        "line_direction_world",
        "line_point_world",
        "position_world",
        "rotation_vector_world",
    }
)
SCALAR_PARAMETERS: frozenset[str] = frozenset({"plane_offset", "radius", "pitch_m_per_rad"})
#: Direction parameters (non-zero, compared up to sign).
DIRECTION_PARAMETERS: frozenset[str] = frozenset(
    {"axis_direction_world", "plane_normal_world", "normal_body", "line_direction_world"}
)

#: Geometric error metrics, in the order tables list them: name -> unit.
METRICS: dict[str, str] = {
    "axis_direction_world_deg": "deg",
    "axis_point_world_mm": "mm",
    "axis_line_distance_mm": "mm",
    "plane_normal_world_deg": "deg",
    "plane_offset_mm": "mm",
    "normal_body_deg": "deg",
    "point_world_mm": "mm",
    "point_body_mm": "mm",
    "radius_mm": "mm",
    "line_direction_world_deg": "deg",
    "line_point_world_mm": "mm",
    "line_distance_mm": "mm",
    "pitch_mm_per_turn": "mm",
    "position_world_mm": "mm",
    "orientation_deg": "deg",
}



class EvaluationDataError(CoreError):
    """A truth or report document does not have the structure docs/format.md gives it.

    The message names the offending key path (e.g. ``[2].segments[0].start``); the I/O
    layer prefixes the file name.
    """


# --------------------------------------------------------------------------- records


@dataclass(frozen=True)
class EvalSegment:
    """One constrained segment, of the truth or of a report.

    Attributes:
        start_ns, end_ns: int64 nanoseconds on the recording's clock, ``start <= end``.
        type: constraint type name (``"unknown"`` for an unexplained reported segment).
        params: known parameters only: 3-vectors as ``(3,)`` float64 arrays, scalars as
            floats (metres for lengths, unitless for directions).
        fit_error_mean: the report's ``fit_error.mean`` (m); None for truth segments or
            when absent.
        confidence: the report's ``confidence.probability``; None for truth segments or
            when absent.
    """

    start_ns: int
    end_ns: int
    type: str
    params: Mapping[str, FloatArray | float] = field(default_factory=dict)
    fit_error_mean: float | None = None
    confidence: float | None = None


@dataclass(frozen=True)
class TruthEntry:
    """One recording of the truth file: its ``file`` (as written) and segments."""

    file: str
    segments: tuple[EvalSegment, ...]

    @property
    def stem(self) -> str:
        """Stem of ``file``, the name of its report (``<stem>.json``)."""
        return recording_stem(self.file)


@dataclass(frozen=True)
class Statistics:
    """Summary of n values: mean, sample s.d. (N-1; None when n < 2), min, median, max."""

    n: int
    mean: float
    sd: float | None
    min: float
    median: float
    max: float


@dataclass(frozen=True)
class SegmentResult:
    """The outcome for one truth segment.

    Attributes:
        file: the truth entry's ``file``.
        truth_index: index of the segment in the truth entry.
        report_index: index of the matched reported segment, None when missed.
        truth_type: the truth's type.
        reported_type: the matched segment's type, or ``"missed"``.
        truth_start, truth_end: float seconds.
        iou: temporal IoU with the matched segment (None when missed).
        start_error_s, end_error_s: reported minus truth boundary (s), None when missed.
        correct: matched and ``reported_type == truth_type``.
        errors: geometric errors (keys of :data:`METRICS`) for correct segments.
        fit_error_mean: the matched segment's ``fit_error.mean`` (m) when correct.
        confidence: the matched segment's stated ``confidence.probability`` (None when
            missed or not stated).
    """

    file: str
    truth_index: int
    report_index: int | None
    truth_type: str
    reported_type: str
    truth_start: float
    truth_end: float
    iou: float | None
    start_error_s: float | None
    end_error_s: float | None
    correct: bool
    errors: Mapping[str, float]
    fit_error_mean: float | None
    confidence: float | None = None


@dataclass(frozen=True)
class InventedSegment:
    """A reported segment that matches no truth segment."""

    file: str
    report_index: int
    reported_type: str
    start: float
    end: float


@dataclass(frozen=True)
class TypeSummary:
    """Scores of one truth type.

    Attributes:
        type: the truth type.
        n_truth: truth segments of this type.
        n_found: of those, matched to a reported segment.
        n_correct: of those, matched and classified as this type.
        accuracy: n_correct / n_truth (missed segments count as wrong).
        accuracy_found: n_correct / n_found (None when nothing was found).
        errors: per metric, statistics over the correct segments carrying it.
        fit_error: statistics of ``fit_error.mean`` (m) over the correct segments
            (the paper's Table 1), None when no correct segment has one.
    """

    type: str
    n_truth: int
    n_found: int
    n_correct: int
    accuracy: float
    accuracy_found: float | None
    errors: Mapping[str, Statistics]
    fit_error: Statistics | None


@dataclass(frozen=True)
class SegmentationSummary:
    """Segmentation scores over all recordings.

    Attributes:
        n_truth, found, missed, invented: segment counts.
        iou: statistics of the IoU of the matched pairs.
        start_error_s, end_error_s: statistics of the signed boundary errors (s).
        abs_start_error_s, abs_end_error_s: statistics of their absolute values (s).
    """

    n_truth: int
    found: int
    missed: int
    invented: int
    iou: Statistics | None
    start_error_s: Statistics | None
    end_error_s: Statistics | None
    abs_start_error_s: Statistics | None
    abs_end_error_s: Statistics | None


@dataclass(frozen=True)
class EvaluationResult:
    """Everything ``cgi eval`` reports.

    Attributes:
        min_iou: the IoU a match needed.
        files: the truth entries' ``file`` values, in truth order.
        missing_reports: those of ``files`` that had no report.
        types: truth types (rows), known types first in :data:`KNOWN_TYPES` order.
        reported_types: confusion-matrix columns: every type seen, then ``"unknown"``
            and ``"missed"``.
        confusion: ``confusion[truth_type][reported_type]`` counts (all columns present).
        per_type: one summary per truth type, in ``types`` order.
        segmentation: the segmentation scores.
        segments: one result per truth segment, in truth order.
        invented: the unmatched reported segments.
        n_truth, n_correct: totals; accuracy = n_correct / n_truth (None when no truth
            segment), accuracy_found = n_correct / found (None when none found).
        calibration: accuracy against stated confidence over the matched segments that
            state one (:func:`~cgi_infer.core.confidence.calibration_table`); empty when
            none does.
    """

    min_iou: float
    files: tuple[str, ...]
    missing_reports: tuple[str, ...]
    types: tuple[str, ...]
    reported_types: tuple[str, ...]
    confusion: Mapping[str, Mapping[str, int]]
    per_type: tuple[TypeSummary, ...]
    segmentation: SegmentationSummary
    segments: tuple[SegmentResult, ...]
    invented: tuple[InventedSegment, ...]
    n_truth: int
    n_correct: int
    accuracy: float | None
    accuracy_found: float | None
    calibration: tuple[Mapping[str, Any], ...] = ()


# --------------------------------------------------------------------------- parsing


def recording_stem(file: str) -> str:
    """Stem of a recording path as written in a truth file (``a/take_07.mcap`` ->
    ``take_07``); POSIX or Windows separators, a trailing slash (bag folder) allowed."""
    name = PureWindowsPath(file).name if "\\" in file else PurePosixPath(file).name
    return PurePosixPath(name).stem if name else ""


def _finite_number(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise EvaluationDataError(f"{where}: expected a number, got {type(value).__name__}")
    number = float(value)
    if not math.isfinite(number):
        raise EvaluationDataError(f"{where}: not a finite number ({value})")
    return number


def _mapping(value: object, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise EvaluationDataError(f"{where}: expected an object, got {type(value).__name__}")
    return value


def _key(data: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in data:
        raise EvaluationDataError(f"{where}: missing key '{key}'")
    return data[key]


def _parse_params(value: object, where: str) -> dict[str, FloatArray | float]:
    raw = _mapping(value, where)
    params: dict[str, FloatArray | float] = {}
    for name, item in raw.items():
        key_where = f"{where}.{name}"
        if name in VECTOR_PARAMETERS:
            if not isinstance(item, list | tuple) or len(item) != 3:
                raise EvaluationDataError(f"{key_where}: expected a list of 3 numbers")
            vector = np.array(
                [_finite_number(x, f"{key_where}[{i}]") for i, x in enumerate(item)],
                dtype=np.float64,
            )
            if name in DIRECTION_PARAMETERS and not np.any(vector):
                raise EvaluationDataError(f"{key_where}: a direction cannot be zero")
            params[name] = vector
        elif name in SCALAR_PARAMETERS:
            params[name] = _finite_number(item, key_where)
        # any other parameter is not scored: ignored
    return params


def _parse_segment(value: object, where: str, type_key: str, params_key: str) -> EvalSegment:
    data = _mapping(value, where)
    start = _finite_number(_key(data, "start", where), f"{where}.start")
    end = _finite_number(_key(data, "end", where), f"{where}.end")
    if end < start:
        raise EvaluationDataError(f"{where}: end {end} is before start {start}")
    kind = _key(data, type_key, where)
    if not isinstance(kind, str) or not kind:
        raise EvaluationDataError(f"{where}.{type_key}: expected a constraint type name")
    params = _parse_params(data[params_key], f"{where}.{params_key}") if params_key in data else {}
    fit_error_mean: float | None = None
    if type_key == "constraint" and data.get("fit_error") is not None:
        fit = _mapping(data["fit_error"], f"{where}.fit_error")
        if fit.get("mean") is not None:
            fit_error_mean = _finite_number(fit["mean"], f"{where}.fit_error.mean")
    confidence: float | None = None
    if type_key == "constraint" and data.get("confidence") is not None:
        conf = _mapping(data["confidence"], f"{where}.confidence")
        if conf.get("probability") is not None:
            confidence = _finite_number(conf["probability"], f"{where}.confidence.probability")
    return EvalSegment(seconds_to_ns(start), seconds_to_ns(end), kind, params, fit_error_mean,
                   confidence)


def _segment_list(value: object, where: str) -> list[Any]:
    if not isinstance(value, list):
        raise EvaluationDataError(f"{where}: expected a list, got {type(value).__name__}")
    return value


def parse_truth(data: object) -> list[TruthEntry]:
    """Parse a truth document (docs/format.md, Truth file): a list of
    ``{"file", "segments": [{"start", "end", "type", "params"}]}``; other keys ignored.

    Raises:
        EvaluationDataError: wrong structure; the message names the key path.
    """
    if not isinstance(data, list):
        raise EvaluationDataError(f"top level: expected a list, got {type(data).__name__}")
    entries: list[TruthEntry] = []
    seen: dict[str, int] = {}
    for i, item in enumerate(data):
        where = f"[{i}]"
        entry = _mapping(item, where)
        file = _key(entry, "file", where)
        if not isinstance(file, str) or not file:
            raise EvaluationDataError(f"{where}.file: expected a non-empty string")
        raw_segments = _segment_list(_key(entry, "segments", where), f"{where}.segments")
        segments = tuple(
            _parse_segment(s, f"{where}.segments[{j}]", "type", "params")
            for j, s in enumerate(raw_segments)
        )
        parsed = TruthEntry(file, segments)
        if parsed.stem in seen:
            raise EvaluationDataError(
                f"{where}.file: stem '{parsed.stem}' also used by [{seen[parsed.stem]}]; "
                "reports are matched by stem"
            )
        seen[parsed.stem] = i
        entries.append(parsed)
    return entries


def parse_report(data: object) -> list[EvalSegment]:
    """Parse a report document (docs/format.md, Report) into its segments; only ``start``,
    ``end``, ``constraint``, ``parameters`` and ``fit_error.mean`` are read.

    Raises:
        EvaluationDataError: wrong structure; the message names the key path.
    """
    report = _mapping(data, "top level")
    raw_segments = _segment_list(_key(report, "segments", "top level"), "segments")
    return [
        _parse_segment(s, f"segments[{j}]", "constraint", "parameters")
        for j, s in enumerate(raw_segments)
    ]


# --------------------------------------------------------------------------- geometry


def iou_matrix(truth_ns: NDArray[np.int64], reported_ns: NDArray[np.int64]) -> FloatArray:
    """Temporal intersection over union of intervals.

    Args:
        truth_ns: ``(n, 2)`` int64 [start, end] nanoseconds.
        reported_ns: ``(m, 2)`` int64 [start, end] nanoseconds.

    Returns:
        ``(n, m)`` IoU in [0, 1]; 0 where the union has zero length.
    """
    t = np.asarray(truth_ns, dtype=np.int64).reshape(-1, 2)
    r = np.asarray(reported_ns, dtype=np.int64).reshape(-1, 2)
    lo = np.maximum(t[:, None, 0], r[None, :, 0])
    hi = np.minimum(t[:, None, 1], r[None, :, 1])
    inter = np.clip(hi - lo, 0, None).astype(np.float64)
    union = ((t[:, 1] - t[:, 0])[:, None] + (r[:, 1] - r[:, 0])[None, :]).astype(np.float64) - inter
    out: FloatArray = np.zeros_like(inter)
    np.divide(inter, union, out=out, where=union > 0)
    return out


def match_segments(iou: FloatArray, min_iou: float = 0.5) -> list[tuple[int, int]]:
    """One-to-one matching of truth rows to reported columns maximising summed IoU.

    Args:
        iou: ``(n, m)`` IoU matrix (:func:`iou_matrix`).
        min_iou: a pair needs at least this IoU.

    Returns:
        ``(truth_index, reported_index)`` pairs, sorted by truth index.
    """
    if iou.size == 0:
        return []
    gain = np.where(iou >= min_iou, iou, 0.0)
    from scipy.optimize import linear_sum_assignment  # here: scipy costs a second to import

    rows, cols = linear_sum_assignment(gain, maximize=True)
    return sorted((int(i), int(j)) for i, j in zip(rows, cols, strict=True) if iou[i, j] >= min_iou)


def _unit(v: FloatArray) -> FloatArray:
    result: FloatArray = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return result


def direction_angle_deg(a: FloatArray, b: FloatArray) -> FloatArray:
    """Angle between the lines spanned by directions a and b, up to sign (degrees).

    Args:
        a, b: ``(..., 3)`` non-zero vectors (need not be unit).

    Returns:
        ``(...)`` angles in [0, 90] deg, computed as ``atan2(|a x b|, |a . b|)``
        (accurate for small and near-right angles).
    """
    ua, ub = _unit(np.asarray(a, np.float64)), _unit(np.asarray(b, np.float64))
    cross = np.linalg.norm(np.cross(ua, ub), axis=-1)
    dot = np.abs(np.einsum("...i,...i->...", ua, ub))
    result: FloatArray = np.degrees(np.arctan2(cross, dot))
    return result


def point_distance(p: FloatArray, q: FloatArray) -> FloatArray:
    """Euclidean distance ``(...)`` between points ``(..., 3)`` (same unit as inputs)."""
    result: FloatArray = np.linalg.norm(np.asarray(p) - np.asarray(q), axis=-1)
    return result


def point_line_distance(p: FloatArray, line_point: FloatArray, line_dir: FloatArray) -> FloatArray:
    """Distance ``(...)`` of points p from the lines through ``line_point`` along
    ``line_dir`` (all ``(..., 3)``; ``line_dir`` non-zero, need not be unit)."""
    d = _unit(np.asarray(line_dir, np.float64))
    w = np.asarray(p, np.float64) - np.asarray(line_point, np.float64)
    result: FloatArray = np.linalg.norm(np.cross(w, d), axis=-1)
    return result


def plane_offset_error(
    n_true: FloatArray, d_true: FloatArray, n_rep: FloatArray, d_rep: FloatArray
) -> FloatArray:
    """Offset error ``(...)`` of planes ``{x : n . x = d}`` up to the normal's sign.

    Both planes are normalised to unit normals (d divided by ``|n|``); the reported
    normal and offset are flipped together when the normal points away from the
    truth's, then ``|d_rep - d_true|`` is returned (unit of d).

    Args:
        n_true, n_rep: ``(..., 3)`` non-zero normals.
        d_true, d_rep: ``(...)`` offsets.
    """
    nt = np.asarray(n_true, np.float64)
    nr = np.asarray(n_rep, np.float64)
    dt = np.asarray(d_true, np.float64) / np.linalg.norm(nt, axis=-1)
    dr = np.asarray(d_rep, np.float64) / np.linalg.norm(nr, axis=-1)
    sign = np.where(np.einsum("...i,...i->...", nt, nr) < 0.0, -1.0, 1.0)
    result: FloatArray = np.abs(sign * dr - dt)
    return result


def geometric_errors(
    truth: Mapping[str, FloatArray | float], reported: Mapping[str, FloatArray | float]
) -> dict[str, float]:
    """The metrics of :data:`METRICS` computable from the parameters both carry.

    Angles in degrees, distances in millimetres. ``axis_line_distance_mm`` is the distance
    of the true ``axis_point_world`` from the reported axis line, ``line_distance_mm``
    that of the true ``line_point_world`` from the reported line (point_on_line),
    ``orientation_deg`` the angle of the turn between the true and the reported fixed
    orientation (rigid).
    """
    out: dict[str, float] = {}

    def both(*names: str) -> bool:
        return all(n in truth and n in reported for n in names)

    def vec(params: Mapping[str, FloatArray | float], name: str) -> FloatArray:
        value: FloatArray = np.asarray(params[name], dtype=np.float64)
        return value

    for name in ("axis_direction_world", "plane_normal_world", "normal_body",
                 "line_direction_world"):
        if both(name):
            out[f"{name}_deg"] = float(direction_angle_deg(vec(truth, name), vec(reported, name)))
    for name in ("axis_point_world", "point_world", "point_body", "line_point_world"):
        if both(name):
            out[f"{name}_mm"] = 1e3 * float(point_distance(vec(truth, name), vec(reported, name)))
    if both("axis_point_world") and "axis_direction_world" in reported:
        out["axis_line_distance_mm"] = 1e3 * float(
            point_line_distance(
                vec(truth, "axis_point_world"),
                vec(reported, "axis_point_world"),
                vec(reported, "axis_direction_world"),
            )
        )
    if both("line_point_world") and "line_direction_world" in reported:
        out["line_distance_mm"] = 1e3 * float(
            point_line_distance(
                vec(truth, "line_point_world"),
                vec(reported, "line_point_world"),
                vec(reported, "line_direction_world"),
            )
        )
    if both("plane_offset", "plane_normal_world"):
        out["plane_offset_mm"] = 1e3 * float(
            plane_offset_error(
                vec(truth, "plane_normal_world"),
                vec(truth, "plane_offset"),
                vec(reported, "plane_normal_world"),
                vec(reported, "plane_offset"),
            )
        )
    if both("pitch_m_per_rad"):  # the error of the lead, the advance per turn
        out["pitch_mm_per_turn"] = 1e3 * 2.0 * math.pi * abs(
            float(reported["pitch_m_per_rad"]) - float(truth["pitch_m_per_rad"]))
    if both("position_world"):  # rigid
        out["position_world_mm"] = 1e3 * float(
            point_distance(vec(truth, "position_world"), vec(reported, "position_world")))
    if both("rotation_vector_world"):  # rigid: the angle of the relative rotation
        rel = matrices_from_rotvecs(vec(reported, "rotation_vector_world")) @ \
            matrices_from_rotvecs(vec(truth, "rotation_vector_world")).T
        out["orientation_deg"] = float(np.degrees(np.linalg.norm(rotvecs_from_matrices(rel))))
    if both("radius"):
        out["radius_mm"] = 1e3 * abs(float(reported["radius"]) - float(truth["radius"]))
    return {k: out[k] for k in METRICS if k in out}


# --------------------------------------------------------------------------- scoring


def statistics(values: Sequence[float]) -> Statistics | None:
    """Mean, sample s.d. (N-1, None for one value), min, median, max; None if empty."""
    if not values:
        return None
    a = np.asarray(values, dtype=np.float64)
    sd = float(np.std(a, ddof=1)) if a.size > 1 else None
    return Statistics(
        n=int(a.size),
        mean=float(np.mean(a)),
        sd=sd,
        min=float(np.min(a)),
        median=float(np.median(a)),
        max=float(np.max(a)),
    )


def _ordered(types: set[str]) -> tuple[str, ...]:
    known = [t for t in KNOWN_TYPES if t in types]
    others = sorted(t for t in types if t not in KNOWN_TYPES and t not in (UNKNOWN, MISSED))
    return (*known, *others)


def _intervals(segments: Sequence[EvalSegment]) -> NDArray[np.int64]:
    return np.array([[s.start_ns, s.end_ns] for s in segments], dtype=np.int64).reshape(-1, 2)


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def evaluate(
    truth: Sequence[TruthEntry],
    reports: Mapping[str, Sequence[EvalSegment] | None],
    min_iou: float = 0.5,
) -> EvaluationResult:
    """Score reports against truth.

    Args:
        truth: the truth entries (:func:`parse_truth`).
        reports: reported segments by recording stem (:attr:`TruthEntry.stem`); a stem
            absent or mapped to None means the report is missing (all its truth
            segments are missed). Stems no truth entry has are ignored.
        min_iou: IoU a match needs, in (0, 1].

    Returns:
        The :class:`EvaluationResult`.
    """
    if not 0.0 < min_iou <= 1.0:
        raise CoreError(f"min_iou must be in (0, 1], got {min_iou}")
    results: list[SegmentResult] = []
    invented: list[InventedSegment] = []
    missing: list[str] = []
    for entry in truth:
        reported = reports.get(entry.stem)
        if reported is None:
            missing.append(entry.file)
            reported = ()
        iou = iou_matrix(_intervals(entry.segments), _intervals(reported))
        pairs = dict(match_segments(iou, min_iou))
        for i, seg in enumerate(entry.segments):
            j = pairs.get(i)
            start, end = ns_to_seconds(seg.start_ns), ns_to_seconds(seg.end_ns)
            if j is None:
                results.append(
                    SegmentResult(
                        entry.file, i, None, seg.type, MISSED, start, end,
                        None, None, None, False, {}, None,
                    )
                )  # fmt: skip
                continue
            rep = reported[j]
            correct = rep.type == seg.type
            results.append(
                SegmentResult(
                    file=entry.file,
                    truth_index=i,
                    report_index=j,
                    truth_type=seg.type,
                    reported_type=rep.type,
                    truth_start=start,
                    truth_end=end,
                    iou=float(iou[i, j]),
                    start_error_s=ns_to_seconds(rep.start_ns - seg.start_ns),
                    end_error_s=ns_to_seconds(rep.end_ns - seg.end_ns),
                    correct=correct,
                    errors=geometric_errors(seg.params, rep.params) if correct else {},
                    fit_error_mean=rep.fit_error_mean if correct else None,
                    confidence=rep.confidence,
                )
            )
        matched = set(pairs.values())
        invented.extend(
            InventedSegment(
                entry.file, j, rep.type, ns_to_seconds(rep.start_ns), ns_to_seconds(rep.end_ns)
            )
            for j, rep in enumerate(reported)
            if j not in matched
        )

    types = _ordered({r.truth_type for r in results})
    seen_reported = {r.reported_type for r in results} | {s.reported_type for s in invented}
    columns = (*_ordered(seen_reported | set(types)), UNKNOWN, MISSED)
    confusion: dict[str, dict[str, int]] = {t: dict.fromkeys(columns, 0) for t in types}
    for r in results:
        confusion[r.truth_type][r.reported_type] += 1

    per_type = []
    for t in types:
        rows = [r for r in results if r.truth_type == t]
        found = [r for r in rows if r.report_index is not None]
        correct_rows = [r for r in rows if r.correct]
        errors = {}
        for metric in METRICS:
            stats = statistics([r.errors[metric] for r in correct_rows if metric in r.errors])
            if stats is not None:
                errors[metric] = stats
        fits = [r.fit_error_mean for r in correct_rows if r.fit_error_mean is not None]
        per_type.append(
            TypeSummary(
                type=t,
                n_truth=len(rows),
                n_found=len(found),
                n_correct=len(correct_rows),
                accuracy=len(correct_rows) / len(rows),
                accuracy_found=_ratio(len(correct_rows), len(found)),
                errors=errors,
                fit_error=statistics(fits),
            )
        )

    found_rows = [r for r in results if r.report_index is not None]
    starts = [r.start_error_s for r in found_rows if r.start_error_s is not None]
    ends = [r.end_error_s for r in found_rows if r.end_error_s is not None]
    segmentation = SegmentationSummary(
        n_truth=len(results),
        found=len(found_rows),
        missed=len(results) - len(found_rows),
        invented=len(invented),
        iou=statistics([r.iou for r in found_rows if r.iou is not None]),
        start_error_s=statistics(starts),
        end_error_s=statistics(ends),
        abs_start_error_s=statistics([abs(x) for x in starts]),
        abs_end_error_s=statistics([abs(x) for x in ends]),
    )
    n_correct = sum(r.correct for r in results)
    stated = [r for r in found_rows if r.confidence is not None]
    return EvaluationResult(
        min_iou=min_iou,
        files=tuple(e.file for e in truth),
        missing_reports=tuple(missing),
        types=types,
        reported_types=columns,
        confusion=confusion,
        per_type=tuple(per_type),
        segmentation=segmentation,
        segments=tuple(results),
        invented=tuple(invented),
        n_truth=len(results),
        n_correct=n_correct,
        accuracy=_ratio(n_correct, len(results)),
        accuracy_found=_ratio(n_correct, len(found_rows)),
        calibration=tuple(calibration_table(np.array([r.confidence for r in stated]),
                                            np.array([r.correct for r in stated])))
        if stated else (),
    )
