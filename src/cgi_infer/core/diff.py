"""Regression comparison of two sets of reports (``cgi diff EXPECTED_DIR ACTUAL_DIR``).

For every recording of the expected set, its segments are matched one to one with the
actual report's by temporal IoU (as ``cgi eval`` matches truth), and each pair is
compared: type, boundaries (seconds), parameters (``geometric_errors``: angles in
degrees, distances in millimetres; an axis point is compared through the distance from
the other axis line), votes and confidence. A regression is a missing report, a segment
lost or added, a type changed, a boundary moved more than ``seconds``, a parameter moved
more than ``deg`` / ``mm``; vote and confidence shifts are listed, never regressions.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cgi_infer.core.evaluate import (
    EvalSegment,
    geometric_errors,
    iou_matrix,
    match_segments,
    parse_report,
)
from cgi_infer.core.timebase import seconds_to_ns


@dataclass(frozen=True)
class Tolerances:
    """What may move before a change is a regression: angles (deg), distances (mm),
    segment boundaries (s), and the IoU two segments need to be the same one."""

    deg: float = 0.5
    mm: float = 1.0
    seconds: float = 0.1
    min_iou: float = 0.5


@dataclass(frozen=True)
class Change:
    """One difference: the recording, the segment (expected index, or actual index for
    an added one), what changed, the expected and actual values, and whether it is a
    regression."""

    recording: str
    segment: int | None
    what: str
    expected: Any
    actual: Any
    regression: bool

    def to_dict(self) -> dict[str, Any]:
        return {"recording": self.recording, "segment": self.segment, "what": self.what,
                "expected": self.expected, "actual": self.actual,
                "regression": self.regression}


@dataclass(frozen=True)
class DiffResult:
    """Every change, the recordings compared and the count of regressions."""

    recordings: tuple[str, ...]
    changes: tuple[Change, ...] = field(default_factory=tuple)

    @property
    def regressions(self) -> int:
        return sum(c.regression for c in self.changes)

    def to_dict(self, tolerances: Tolerances) -> dict[str, Any]:
        return {"recordings": list(self.recordings), "regressions": self.regressions,
                "tolerances": {"deg": tolerances.deg, "mm": tolerances.mm,
                               "seconds": tolerances.seconds, "min_iou": tolerances.min_iou},
                "changes": [c.to_dict() for c in self.changes]}


def _intervals(segments: Sequence[EvalSegment]) -> np.ndarray:
    return np.array([[s.start_ns, s.end_ns] for s in segments], dtype=np.int64).reshape(-1, 2)


def _segment_extras(document: Mapping[str, Any]) -> list[tuple[dict[str, int], float | None]]:
    out = []
    for seg in document.get("segments", []):
        conf = seg.get("confidence") or {}
        out.append((dict(seg.get("votes") or {}), conf.get("probability")))
    return out


def compare_reports(recording: str, expected: Mapping[str, Any], actual: Mapping[str, Any],
                    tol: Tolerances) -> list[Change]:
    """The changes from the ``expected`` report document to the ``actual`` one."""
    exp, act = parse_report(expected), parse_report(actual)
    exp_extra, act_extra = _segment_extras(expected), _segment_extras(actual)
    pairs = dict(match_segments(iou_matrix(_intervals(exp), _intervals(act)), tol.min_iou))
    changes: list[Change] = []
    for i, e in enumerate(exp):
        j = pairs.get(i)
        if j is None:
            changes.append(Change(recording, i, "segment lost", e.type, None, True))
            continue
        a = act[j]
        if a.type != e.type:
            changes.append(Change(recording, i, "type", e.type, a.type, True))
            continue
        for name, te, ta in (("start", e.start_ns, a.start_ns), ("end", e.end_ns, a.end_ns)):
            if abs(ta - te) > seconds_to_ns(tol.seconds):
                changes.append(Change(recording, i, f"{name} (s)", te * 1e-9, ta * 1e-9, True))
        errors = geometric_errors(e.params, a.params)
        if "axis_line_distance_mm" in errors:
            errors.pop("axis_point_world_mm", None)  # a convention point along the axis
        for metric, value in errors.items():
            limit = tol.deg if metric.endswith("_deg") else tol.mm
            if value > limit:
                changes.append(Change(recording, i, metric, 0.0, round(value, 6), True))
        (ve, pe), (va, pa) = exp_extra[i], act_extra[j]
        if ve != va:
            moved = {k: (ve.get(k), va.get(k)) for k in sorted(set(ve) | set(va))
                     if ve.get(k) != va.get(k)}
            changes.append(Change(recording, i, "votes", {k: v[0] for k, v in moved.items()},
                                  {k: v[1] for k, v in moved.items()}, False))
        if pe is not None and pa is not None and abs(pe - pa) > 1e-6:
            changes.append(Change(recording, i, "confidence", pe, pa, False))
    matched = set(pairs.values())
    for j, a in enumerate(act):
        if j not in matched:
            changes.append(Change(recording, j, "segment added", None, a.type, True))
    return changes


def compare_sets(expected: Mapping[str, Mapping[str, Any]],
                 actual: Mapping[str, Mapping[str, Any] | None], tol: Tolerances) -> DiffResult:
    """Compare report documents by recording stem; a stem of ``expected`` that ``actual``
    lacks (or maps to None) is a regression; stems only ``actual`` has are listed as
    added recordings (not regressions)."""
    changes: list[Change] = []
    for stem in sorted(expected):
        other = actual.get(stem)
        if other is None:
            changes.append(Change(stem, None, "report missing", "present", None, True))
            continue
        changes.extend(compare_reports(stem, expected[stem], other, tol))
    for stem in sorted(set(actual) - set(expected)):
        changes.append(Change(stem, None, "report added", None, "present", False))
    return DiffResult(recordings=tuple(sorted(expected)), changes=tuple(changes))
