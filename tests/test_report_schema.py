"""The report's JSON Schema (``cgi_infer/schemas/report.schema.json``) and its documentation
(``docs/format.md``): the goldens and fresh reports of every kind validate (force and
kinematics-only selection, a ``--whole`` static segment, YAML), a report with a field of
the wrong type does not, every numeric field of the schema states its unit, and the doc
names every key the goldens carry."""

from __future__ import annotations

import copy
import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
import yaml

from cgi_infer.cli.main import main
from cgi_infer.core.constraint_types import CONSTRAINT_TYPES
from cgi_infer.schemas import report_schema
from tests.contract import CONTRACT_PARAMETERS

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_DATA = ROOT / "sample_data"
GOLDENS = sorted((SAMPLE_DATA / "expected").glob("*.json"))
FORMAT_DOC = (ROOT / "docs" / "format.md").read_text(encoding="utf-8")
KINEMATICS_ONLY = "tool: kinematics_only\nobject_pose_topic: unused\nsensors: []\n"


@pytest.fixture(scope="module")
def validator() -> jsonschema.Draft202012Validator:
    schema = report_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def errors(validator: jsonschema.Draft202012Validator, report: Any) -> list[str]:
    return [f"{'/'.join(map(str, e.absolute_path))}: {e.message}"
            for e in validator.iter_errors(report)]


def infer_stdout(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    capsys.readouterr()
    code = main(["infer", *argv, "-q", "-j", "1"])
    out, err = capsys.readouterr()
    assert code == 0, err
    return out


def test_the_schema_is_package_data_and_a_2020_12_schema() -> None:
    schema = report_schema()
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["properties"]["schema_version"]["const"] == 1
    report_schema()["title"] = "changed"  # a fresh copy each call
    assert report_schema()["title"] != "changed"


def test_the_schema_types_the_parameters_of_every_constraint_type() -> None:
    defs = report_schema()["$defs"]
    assert set(CONSTRAINT_TYPES) == set(CONTRACT_PARAMETERS)
    for name, keys in CONTRACT_PARAMETERS.items():
        entry = defs[f"parameters_{name}"]
        assert set(entry["required"]) == keys == set(entry["properties"]), name


def _numeric_schemas(node: Any, where: str = "") -> Iterator[tuple[str, dict[str, Any]]]:
    if isinstance(node, dict):
        kinds = node.get("type")
        kinds = kinds if isinstance(kinds, list) else [kinds]
        if "number" in kinds or "integer" in kinds:
            yield where, node
        for key, value in node.items():
            yield from _numeric_schemas(value, f"{where}/{key}")
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _numeric_schemas(value, f"{where}/{i}")


UNIT = re.compile(r"\b(m|m\^2|s|N|N m|N/min|kg|rad|deg|Hz|nats|count|fraction|0-1|unitless)\b"
                  r"|count of samples|in margin_unit|an integer")


def test_every_numeric_field_states_its_unit() -> None:
    found = list(_numeric_schemas(report_schema()))
    assert len(found) > 60
    for where, node in found:
        if where.endswith("/items") and "description" not in node:
            continue  # the items of a described vector
        assert UNIT.search(node.get("description", "")), f"{where}: no unit in its description"


@pytest.mark.parametrize("golden", GOLDENS, ids=[g.stem for g in GOLDENS])
def test_every_golden_validates(golden: Path, validator: jsonschema.Draft202012Validator) -> None:
    report = json.loads(golden.read_text(encoding="utf-8"))
    assert errors(validator, report) == []


def test_cgi_infer_stdout_validates(capsys: pytest.CaptureFixture[str],
                                    validator: jsonschema.Draft202012Validator) -> None:
    out = infer_stdout([str(SAMPLE_DATA / "fixed_point.mcap"), "--format", "json"], capsys)
    report = json.loads(out)
    assert report["selection"] == "force" and report["segments"]
    assert errors(validator, report) == []


def test_a_kinematics_only_report_validates(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            validator: jsonschema.Draft202012Validator) -> None:
    """The wide CSV without its six wrench columns, with a config with ``sensors: []``."""
    rows = (SAMPLE_DATA / "eraser_wide.csv").read_text(encoding="utf-8").splitlines()
    csv = tmp_path / "kinematic.csv"
    csv.write_text("\n".join(",".join(r.split(",")[:8]) for r in rows) + "\n", encoding="utf-8")
    (tmp_path / "kinematic.yaml").write_text(KINEMATICS_ONLY, encoding="utf-8")
    report = json.loads(infer_stdout([str(csv)], capsys))
    assert report["selection"] == "kinematics" and report["segments"]
    seg = report["segments"][0]
    assert "kinematic_selection" in seg
    assert all(c["force_ok"] is None and "description_length" in c for c in seg["candidates"])
    assert errors(validator, report) == []


def test_a_whole_static_report_validates_as_yaml(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str],
                                                 validator: jsonschema.Draft202012Validator
                                                 ) -> None:
    """An object resting (0.1 mm of noise) for 3 s: ``--whole`` reports it ``static``."""
    rng = np.random.default_rng(0)
    lines = ["t,px,py,pz,qx,qy,qz,qw"]
    for i in range(300):
        p = np.array([0.1, 0.2, 0.3]) + rng.normal(0.0, 1e-4, 3)
        lines.append(f"{1700000000 + i / 100:.2f},{p[0]:.9f},{p[1]:.9f},{p[2]:.9f},0,0,0,1")
    csv = tmp_path / "still.csv"
    csv.write_text("\n".join(lines) + "\n", encoding="utf-8")
    (tmp_path / "still.yaml").write_text(KINEMATICS_ONLY, encoding="utf-8")
    report = yaml.safe_load(infer_stdout([str(csv), "--whole", "--format", "yaml"], capsys))
    (seg,) = report["segments"]
    assert seg["constraint"] == "static" and seg["candidates"] == [] and seg["dof"] is None
    assert report["segmentation"] == {"method": "whole", "n_segments": 1}
    assert errors(validator, report) == []


def _golden() -> dict[str, Any]:
    data: dict[str, Any] = json.loads((SAMPLE_DATA / "expected" / "tongs_demo.json")
                                      .read_text(encoding="utf-8"))
    return data


@pytest.mark.parametrize("change", [
    "start is a string", "n_samples is a float", "a vote is a string", "radius is a list",
    "axis has two numbers", "dof does not match the type", "a parameter is missing",
    "fit_error.mean is missing", "probability is a string", "force_ok is a bool",
    "schema_version 2", "segments is a mapping", "a static segment with parameters",
])
def test_a_wrong_report_fails_validation(change: str,
                                         validator: jsonschema.Draft202012Validator) -> None:
    report = _golden()
    seg = report["segments"][0]
    assert seg["constraint"] == "axial_rotation"
    if change == "start is a string":
        seg["start"] = str(seg["start"])
    elif change == "n_samples is a float":
        seg["n_samples"] = 441.5
    elif change == "a vote is a string":
        seg["votes"]["planar"] = "129"
    elif change == "radius is a list":
        seg["parameters"]["radius"] = [seg["parameters"]["radius"]]
    elif change == "axis has two numbers":
        seg["parameters"]["axis_direction_world"] = seg["parameters"]["axis_direction_world"][:2]
    elif change == "dof does not match the type":
        seg["dof"] = 2
    elif change == "a parameter is missing":
        del seg["candidates"][0]["parameters"]["point_body"]
    elif change == "fit_error.mean is missing":
        del seg["fit_error"]["mean"]
    elif change == "probability is a string":
        seg["confidence"]["probability"] = "high"
    elif change == "force_ok is a bool":
        seg["candidates"][0]["force_ok"] = True
    elif change == "schema_version 2":
        report["schema_version"] = 2
    elif change == "segments is a mapping":
        report["segments"] = {"0": seg}
    elif change == "a static segment with parameters":
        seg["constraint"] = "static"
    assert errors(validator, report), change


def test_unknown_keys_are_allowed(validator: jsonschema.Draft202012Validator) -> None:
    """Fields may be added within schema_version 1."""
    report = copy.deepcopy(_golden())
    report["a_later_field"] = {"x": 1}
    report["segments"][0]["another"] = [1, 2]
    report["segments"][0]["candidates"][0]["fit"]["more"] = "yes"
    assert errors(validator, report) == []


def _keys(goldens: list[Path]) -> tuple[set[str], set[str], set[str]]:
    top: set[str] = set()
    segment: set[str] = set()
    candidate: set[str] = set()
    for path in goldens:
        report = json.loads(path.read_text(encoding="utf-8"))
        top |= set(report)
        for seg in report["segments"]:
            segment |= set(seg)
            for cand in seg["candidates"]:
                candidate |= set(cand)
    return top, segment, candidate


def test_the_format_doc_names_every_key_of_the_goldens() -> None:
    top, segment, candidate = _keys(GOLDENS)
    assert {"schema_version", "segments", "streams"} <= top
    assert {"start", "constraint", "confidence", "parameters_se"} <= segment
    for key in sorted(top | segment | candidate):
        assert re.search(rf"`{re.escape(key)}`", FORMAT_DOC), f"docs/format.md lacks `{key}`"


def test_the_format_doc_names_every_schema_property() -> None:
    """Every key the schema types (outside the per-type parameters) is in the doc."""
    missing = set()

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            for key in node.get("properties", {}):
                if not re.search(rf"`({re.escape(key)}[`.]|[\w.]+\.{re.escape(key)}`)", FORMAT_DOC):
                    missing.add(key)
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(report_schema())
    assert not missing, f"docs/format.md does not name {sorted(missing)}"
