"""The typed report of one recording (``docs/format.md``, "Report") and its serialisation."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from cgi_infer import __version__
from cgi_infer.errors import describe

if TYPE_CHECKING:
    from cgi_infer.core.models.base import ReportParameters

SCHEMA_VERSION = 1


def _document(value: dict[str, Any]) -> dict[str, Any]:
    """``value`` with plain JSON types only (see :func:`_jsonable`)."""
    out: dict[str, Any] = _jsonable(value)
    return out


def _jsonable(value: Any) -> Any:
    """Plain Python values (numpy scalars and arrays turned into floats and lists)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return _jsonable(value.tolist())
    if isinstance(value, float) and value != value:  # NaN is not JSON
        return None
    return value


_SEGMENT_KEYS = frozenset({"start", "end", "n_samples", "constraint", "dof", "parameters",
                           "fit_error", "votes", "selection", "candidates"})


@dataclass(frozen=True)
class FitRecord:
    """A candidate's fit record (scipy.optimize-style): ``cost`` is the sum of squares of
    the fit's rows at the solution (velocity rows with their weight), ``scale`` the
    robust scale of the pose residuals (m)."""

    success: bool
    message: str
    cost: float
    nfev: int
    n_fit_samples: int
    loss: str
    scale: float

    @staticmethod
    def from_dict(data: dict[str, Any]) -> FitRecord:
        return FitRecord(success=bool(data["success"]), message=str(data["message"]),
                         cost=float(data["cost"]), nfev=int(data["nfev"]),
                         n_fit_samples=int(data["n_fit_samples"]), loss=str(data["loss"]),
                         scale=float(data["scale"]))

    def to_dict(self) -> dict[str, Any]:
        return {"success": self.success, "message": self.message, "cost": self.cost,
                "nfev": self.nfev, "n_fit_samples": self.n_fit_samples, "loss": self.loss,
                "scale": self.scale}


_CANDIDATE_KEYS = frozenset({"constraint", "dof", "eligible", "position_ok", "force_ok",
                             "moment_ok", "fit", "excluded"})


@dataclass(frozen=True)
class CandidateRecord:
    """One candidate model of a segment, typed: its votes (samples passing each
    criterion, ``force_ok`` / ``moment_ok`` None without wrenches), its fit record,
    why it cannot win (``excluded``, None when it can), and every other entry
    (``parameters``, ``fit_error``, ``outliers``, ``gravity``, ...) in ``details``."""

    constraint: str
    dof: int
    eligible: int
    position_ok: int
    force_ok: int | None
    moment_ok: int | None
    fit: FitRecord
    excluded: str | None = None
    details: dict[str, Any] = field(default_factory=dict)

    @staticmethod
    def from_dict(data: dict[str, Any]) -> CandidateRecord:
        return CandidateRecord(
            constraint=str(data["constraint"]), dof=int(data["dof"]),
            eligible=int(data["eligible"]), position_ok=int(data["position_ok"]),
            force_ok=None if data.get("force_ok") is None else int(data["force_ok"]),
            moment_ok=None if data.get("moment_ok") is None else int(data["moment_ok"]),
            fit=FitRecord.from_dict(data["fit"]), excluded=data.get("excluded"),
            details={k: v for k, v in data.items() if k not in _CANDIDATE_KEYS})

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"constraint": self.constraint, "dof": self.dof,
                               "eligible": self.eligible, "position_ok": self.position_ok,
                               "force_ok": self.force_ok, "moment_ok": self.moment_ok,
                               **self.details, "fit": self.fit.to_dict()}
        if self.excluded is not None:
            out["excluded"] = self.excluded
        return out


@dataclass(frozen=True)
class SegmentReport:
    """One constrained segment: its times (float s on the recording's clock), the
    selected constraint with its parameters as the model's frozen record, and every
    candidate as a typed record. ``to_dict`` gives the report's JSON entry."""

    start: float
    end: float
    n_samples: int
    constraint: str
    dof: int | None
    #: The selected model's frozen parameter record
    #: (:class:`~cgi_infer.core.models.base.ReportParameters` subclass, e.g.
    #: ``AxialRotationParameters`` with ``.radius``); None for an ``unknown`` or
    #: ``static`` segment (``{}`` in the JSON).
    parameters: ReportParameters | None
    fit_error: dict[str, float] | None
    votes: dict[str, int]
    selection: str
    candidates: tuple[CandidateRecord, ...]
    #: Further per-segment entries (e.g. ``kinematic_selection``, ``motion_extent_m``).
    details: dict[str, Any] = field(default_factory=dict)

    def candidate(self, constraint: str) -> CandidateRecord | None:
        """The candidate record of model ``constraint``; None when it was not fitted."""
        return next((c for c in self.candidates if c.constraint == constraint), None)

    def to_dict(self) -> dict[str, Any]:
        return _document(
            {
                **self.details,
                "start": self.start,
                "end": self.end,
                "n_samples": self.n_samples,
                "constraint": self.constraint,
                "dof": self.dof,
                "parameters": {} if self.parameters is None else self.parameters.to_report(),
                "fit_error": self.fit_error,
                "votes": self.votes,
                "selection": self.selection,
                "candidates": [c.to_dict() for c in self.candidates],
            }
        )

    @staticmethod
    def from_dict(data: dict[str, Any]) -> SegmentReport:
        from cgi_infer.core.models import MODELS  # numpy: not at import (start-up)

        constraint = str(data["constraint"])
        values = data.get("parameters") or {}
        model = MODELS.get(constraint)
        return SegmentReport(
            start=float(data["start"]),
            end=float(data["end"]),
            n_samples=int(data["n_samples"]),
            constraint=constraint,
            dof=data.get("dof"),
            parameters=None if model is None or not values
            else model.parameters_type.from_report(values),
            fit_error=data.get("fit_error"),
            votes=dict(data.get("votes") or {}),
            selection=str(data.get("selection", "")),
            candidates=tuple(CandidateRecord.from_dict(c) for c in data.get("candidates") or []),
            details={k: v for k, v in data.items() if k not in _SEGMENT_KEYS},
        )


def _segments(entries: list[dict[str, Any]]) -> list[SegmentReport]:
    """The typed segments; a bad entry raises ``ValueError`` naming its index."""
    out = []
    for i, entry in enumerate(entries):
        try:
            out.append(SegmentReport.from_dict(entry))
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"segments[{i}]: {describe(err)}") from err
    return out


@dataclass(frozen=True)
class Report:
    """The report of one recording. ``to_dict`` is the JSON document of ``docs/format.md``.

    Beyond the original report keys it carries ``selection`` (force or kinematics-only),
    ``thresholds`` used, ``streams`` (topics, counts, rates, dropped/gap samples),
    ``segmentation`` (how segments were found) and ``warnings``.
    """

    recording: str
    config: str
    tool: str
    segments: tuple[SegmentReport, ...]
    selection: str
    thresholds: dict[str, dict[str, float]]
    streams: dict[str, Any]
    segmentation: dict[str, Any]
    warnings: tuple[str, ...] = ()
    generated_by: str = field(default=f"cgi {__version__}")
    schema_version: int = SCHEMA_VERSION
    #: Stamp (float s, the recording's clock) of its first valid sample: tables show
    #: segment times relative to it; the JSON keeps the absolute stamps.
    recording_start: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return _document(
            {
                "schema_version": self.schema_version,
                "generated_by": self.generated_by,
                "recording": self.recording,
                "config": self.config,
                "tool": self.tool,
                "recording_start": self.recording_start,
                "selection": self.selection,
                "segments": [s.to_dict() for s in self.segments],
                "thresholds": self.thresholds,
                "segmentation": self.segmentation,
                "streams": self.streams,
                "warnings": list(self.warnings),
            }
        )

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False) + "\n"

    def to_yaml(self) -> str:
        import yaml

        return str(yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None))

    @staticmethod
    def from_dict(data: dict[str, Any]) -> Report:
        return Report(
            recording=str(data["recording"]),
            config=str(data["config"]),
            tool=str(data.get("tool", "")),
            segments=tuple(_segments(data.get("segments", []))),
            selection=str(data.get("selection", "")),
            thresholds=dict(data.get("thresholds") or {}),
            streams=dict(data.get("streams") or {}),
            segmentation=dict(data.get("segmentation") or {}),
            warnings=tuple(data.get("warnings") or ()),
            generated_by=str(data.get("generated_by", "")),
            schema_version=int(data.get("schema_version", SCHEMA_VERSION)),
            recording_start=(None if data.get("recording_start") is None
                             else float(data["recording_start"])),
        )
