"""The Python API (``cgi_infer.api``: ``infer``, ``load``, ``run_inference``) on the
bundled sample recordings: the report's documented keys, its round trips, option
overrides, and the per-sample arrays behind the votes."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

import cgi_infer
from cgi_infer import api
from cgi_infer.api import InferenceRun, PipelineError, load, run_inference
from cgi_infer.core.options import InferenceOptions
from cgi_infer.errors import CgiError
from cgi_infer.report import Report
from tests.contract import CONTRACT_PARAMETERS

SAMPLE_DATA = Path(__file__).resolve().parents[1] / "sample_data"
TONGS = SAMPLE_DATA / "tongs_demo.mcap"
PRISMATIC = SAMPLE_DATA / "prismatic.mcap"
TRUTH = {e["file"]: e for e in json.loads((SAMPLE_DATA / "truth.json").read_text("utf-8"))}

# docs/format.md (parameters) and the README's DOF column
PARAMS = CONTRACT_PARAMETERS
DOF = {"fixed_point": 3, "point_on_plane": 5, "concentric_cylinder": 2, "planar": 3,
       "prismatic": 1, "axial_rotation": 1, "point_on_line": 4, "screw": 1, "free": 6,
       "rigid": 0}
REPORT_KEYS = {"schema_version", "generated_by", "recording", "config", "tool", "segments"}
SEGMENT_KEYS = {"start", "end", "n_samples", "constraint", "dof", "parameters", "fit_error",
                "votes", "candidates"}
CANDIDATE_KEYS = {"constraint", "eligible", "position_ok", "force_ok", "moment_ok",
                  "parameters", "fit_error"}


@pytest.fixture(scope="module")
def tongs_run() -> InferenceRun:
    return run_inference(load(TONGS))


@pytest.fixture(scope="module")
def tongs_report() -> Report:
    return api.infer(TONGS)


def test_package_level_infer() -> None:
    # the README's `import cgi_infer; cgi_infer.infer(...)`
    report = cgi_infer.infer(PRISMATIC)
    assert isinstance(report, Report)
    assert report.to_dict() == api.infer(PRISMATIC).to_dict()


def test_report_has_the_contract_keys(tongs_report: Report) -> None:
    doc = tongs_report.to_dict()
    json.dumps(doc, allow_nan=False)  # plain JSON values only
    assert set(doc) >= REPORT_KEYS
    assert doc["schema_version"] == 1
    assert doc["generated_by"] == f"cgi {cgi_infer.__version__}"
    assert doc["recording"] == str(TONGS)
    assert doc["config"] == str(SAMPLE_DATA / "tongs_demo.yaml")
    assert doc["tool"] == yaml.safe_load((SAMPLE_DATA / "tongs_demo.yaml").read_text())["tool"]
    segs = doc["segments"]
    assert [s["constraint"] for s in segs] == [
        s["type"] for s in TRUTH["tongs_demo.mcap"]["segments"]
    ]
    times = [t for s in segs for t in (s["start"], s["end"])]
    assert times == sorted(times)  # in time order, not overlapping
    for seg in segs:
        assert set(seg) >= SEGMENT_KEYS
        kind = seg["constraint"]
        assert seg["dof"] == DOF[kind]
        assert set(seg["parameters"]) == PARAMS[kind]
        assert isinstance(seg["n_samples"], int) and seg["n_samples"] > 0
        assert 0 <= seg["fit_error"]["mean"] <= seg["fit_error"]["max"]
        assert set(seg["votes"]) == set(PARAMS)
        cands = {c["constraint"]: c for c in seg["candidates"]}
        assert set(cands) == set(PARAMS)
        for name, cand in cands.items():
            assert set(cand) >= CANDIDATE_KEYS
            assert set(cand["parameters"]) == PARAMS[name]
            assert seg["votes"][name] == cand["eligible"]
            assert cand["eligible"] <= min(cand["position_ok"], cand["force_ok"],
                                           cand["moment_ok"]) <= seg["n_samples"]
            assert 0 <= cand["fit_error"]["mean"] <= cand["fit_error"]["max"]
        # the winner: most eligible samples, ties to fewer degrees of freedom
        # (among the models that can win: a type cgi adds the motion does not support is
        # excluded)
        best = max((c for c in cands.values() if "excluded" not in c),
                   key=lambda c: (c["eligible"], -DOF[c["constraint"]]))
        assert kind == best["constraint"]
        assert seg["parameters"] == cands[kind]["parameters"]
        assert seg["fit_error"] == cands[kind]["fit_error"]


def test_report_round_trips(tongs_report: Report) -> None:
    doc = tongs_report.to_dict()
    assert Report.from_dict(doc).to_dict() == doc
    assert Report.from_dict(json.loads(tongs_report.to_json())).to_dict() == doc
    assert json.loads(tongs_report.to_json()) == doc
    assert yaml.safe_load(tongs_report.to_yaml()) == doc
    # the dataclass view agrees with the document
    for seg, d in zip(tongs_report.segments, doc["segments"], strict=True):
        assert (seg.start, seg.end, seg.n_samples, seg.constraint) == (
            d["start"], d["end"], d["n_samples"], d["constraint"])


def test_selection_override_kinematics() -> None:
    forced = api.infer(PRISMATIC).to_dict()
    kin = api.infer(PRISMATIC, options=InferenceOptions(selection="kinematics")).to_dict()
    assert forced["selection"] == "force"
    assert kin["selection"] == "kinematics"
    assert all(s["selection"] == "kinematics" for s in kin["segments"])
    assert [s["constraint"] for s in kin["segments"]] == ["prismatic"]
    # kinematics-only voting counts position-passing samples
    for cand in kin["segments"][0]["candidates"]:
        assert kin["segments"][0]["votes"][cand["constraint"]] == cand["position_ok"]


def test_whole_and_windows(tongs_run: InferenceRun) -> None:
    t_ns = tongs_run.loaded.samples.t_ns
    whole = api.infer(TONGS, whole=True)
    (seg,) = whole.segments
    assert seg.n_samples == len(t_ns)
    assert seg.start == pytest.approx(t_ns[0] * 1e-9, abs=1e-6)
    assert seg.end == pytest.approx(t_ns[-1] * 1e-9, abs=1e-6)
    # the drawer interaction, relative to the first sample
    drawer = TRUTH["tongs_demo.mcap"]["segments"][1]
    t0 = t_ns[0] * 1e-9
    w = (drawer["start"] + 0.3 - t0, drawer["end"] - 0.3 - t0)
    (seg,) = api.infer(TONGS, windows=[w], relative_windows=True).segments
    assert seg.constraint == drawer["type"]
    inside = (t_ns >= t_ns[0] + w[0] * 1e9) & (t_ns <= t_ns[0] + w[1] * 1e9)
    assert seg.n_samples == int(inside.sum())
    with pytest.raises(PipelineError, match="end must be after start"):
        api.infer(TONGS, windows=[(w[1], w[0])], relative_windows=True)


def test_per_sample_arrays_match_the_report(tongs_run: InferenceRun) -> None:
    report = tongs_run.report.to_dict()
    samples = tongs_run.loaded.samples
    thresholds = tongs_run.loaded.config.thresholds
    assert len(tongs_run.segments) == len(tongs_run.results) == len(report["segments"]) == 3
    for seg, result, doc in zip(tongs_run.segments, tongs_run.results, report["segments"],
                                strict=True):
        n = doc["n_samples"]
        assert n == result.n_samples == seg.end_index - seg.start_index
        assert doc["start"] == pytest.approx(samples.t_ns[seg.start_index] * 1e-9, abs=1e-6)
        assert doc["end"] == pytest.approx(samples.t_ns[seg.end_index - 1] * 1e-9, abs=1e-6)
        assert result.constraint == doc["constraint"]
        assert {c.constraint for c in result.candidates} == set(PARAMS)
        for cand in result.candidates:
            name = cand.constraint
            assert cand.force_ok is not None and cand.moment_ok is not None
            for arr in (cand.kinematic_error, cand.position_ok, cand.force_ok, cand.moment_ok):
                assert arr.shape == (n,)
            assert cand.criteria is not None
            assert cand.criteria.f_error.shape == cand.criteria.n_error.shape == (n,)
            assert cand.criteria.f_react.shape == cand.criteria.f_residual.shape == (n, 3)
            # the votes from the arrays, recomputed here
            ok = cand.kinematic_error <= thresholds[name].position
            np.testing.assert_array_equal(cand.position_ok, ok)
            np.testing.assert_array_equal(cand.force_ok,
                                          cand.criteria.f_error <= thresholds[name].force)
            np.testing.assert_array_equal(cand.moment_ok,
                                          cand.criteria.n_error <= thresholds[name].moment)
            votes = int(np.count_nonzero(ok & cand.force_ok & cand.moment_ok))
            assert doc["votes"][name] == votes
            entry = next(c for c in doc["candidates"] if c["constraint"] == name)
            assert entry["position_ok"] == int(ok.sum())
            assert entry["fit_error"]["mean"] == pytest.approx(cand.kinematic_error.mean())
            assert entry["fit_error"]["max"] == pytest.approx(cand.kinematic_error.max())


def test_parallel_segments_give_the_same_report(tongs_run: InferenceRun) -> None:
    parallel = run_inference(load(TONGS), jobs=2)
    assert parallel.report.to_dict() == tongs_run.report.to_dict()


def test_load_accepts_a_tool_config_object(tmp_path: Path) -> None:
    cfg = load(PRISMATIC).config  # the sibling prismatic.yaml
    copy = tmp_path / "elsewhere.mcap"
    copy.write_bytes(PRISMATIC.read_bytes())
    report = api.infer(copy, cfg)
    assert report.config == str(SAMPLE_DATA / "prismatic.yaml")
    assert report.recording == str(copy)
    assert [s.constraint for s in report.segments] == ["prismatic"]


def test_bad_inputs_raise_cgi_errors(tmp_path: Path) -> None:
    with pytest.raises(CgiError, match=re.escape("missing.mcap")):
        api.infer(tmp_path / "missing.mcap")
    bad = tmp_path / "bad.mcap"
    bad.write_text("hello\n", "utf-8")
    with pytest.raises(CgiError, match=re.escape("bad.mcap")):
        load(bad)
    with pytest.raises(CgiError, match="no_such_tool"):
        load(PRISMATIC, tool="no_such_tool")


def test_a_window_in_which_nothing_moves_is_static(tongs_run: InferenceRun) -> None:
    """The lead-in (tongs open, object resting): every model would explain it; the report
    says static instead of a fewest-DOF type, and the paper's option classifies it."""
    run = run_inference(tongs_run.loaded, windows=[(0.05, 0.8)], relative_windows=True)
    (seg,) = run.report.segments
    assert seg.constraint == "static"
    assert seg.dof is None and seg.votes == {} and seg.candidates == () and seg.parameters is None
    assert seg.to_dict()["parameters"] == {} and seg.to_dict()["candidates"] == []
    paper = replace(tongs_run.loaded.config.inference, min_motion_m=0.0, undecided_ties=False)
    loaded = replace(tongs_run.loaded,
                     config=replace(tongs_run.loaded.config, inference=paper))
    (typed,) = run_inference(loaded, windows=[(0.05, 0.8)], relative_windows=True).report.segments
    assert typed.constraint not in ("static", "unknown")
    top = max(typed.votes.values())
    assert sum(v == top for v in typed.votes.values()) >= 3  # a tie-break, not evidence


def test_typed_records_of_a_report() -> None:
    """A segment's parameters as the model's frozen record and its candidates as typed
    records; both convert back to the report's JSON exactly."""
    from cgi_infer.core.models.axial_rotation import AxialRotationParameters
    from cgi_infer.report import CandidateRecord

    report = cgi_infer.infer(SAMPLE_DATA / "tongs_demo.mcap")
    hinge = report.segments[0]
    assert hinge.constraint == "axial_rotation"
    record = hinge.parameters
    assert isinstance(record, AxialRotationParameters) and record.radius > 0.0
    entry = hinge.to_dict()
    assert record.to_report() == entry["parameters"]
    winner = hinge.candidate("axial_rotation")
    assert isinstance(winner, CandidateRecord) and winner.fit.success and winner.excluded is None
    assert isinstance(winner.fit.message, str) and winner.fit.nfev > 0
    assert [c.to_dict() for c in hinge.candidates] == entry["candidates"]
    # the JSON of the file, read back, gives the same records and the same document
    again = type(hinge).from_dict(json.loads(json.dumps(entry)))
    assert again == hinge and again.to_dict() == entry
