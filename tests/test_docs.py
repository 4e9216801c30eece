"""docs/config.md lists every option of the config sections with its default."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest
import yaml

from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.segment import SegmentationParams
from cgi_infer.io.sync import SyncOptions

DOC = (Path(__file__).resolve().parents[1] / "docs" / "config.md").read_text(encoding="utf-8")


def _section_rows(class_name: str) -> dict[str, object]:
    """Key -> documented default in the table under the heading naming ``class_name``."""
    heading = re.search(rf"^#### .*{class_name}.*$", DOC, flags=re.MULTILINE)
    assert heading is not None, f"no section for {class_name}"
    body = DOC[heading.end():]
    nxt = re.search(r"^#{2,4} ", body, flags=re.MULTILINE)
    body = body[: nxt.start()] if nxt else body
    rows = re.findall(r"^\| `(\w+)` \| ([^|]+) \|", body, flags=re.MULTILINE)
    return {k: yaml.safe_load(v.strip()) for k, v in rows}


def _same(doc: object, code: object) -> bool:
    if isinstance(code, tuple):
        return isinstance(doc, list) and len(doc) == len(code) and all(
            _same(d, c) for d, c in zip(doc, code, strict=True))
    if isinstance(code, bool) or code is None or isinstance(code, str):
        return doc == code
    return isinstance(doc, int | float) and float(doc) == float(code)  # type: ignore[arg-type]


@pytest.mark.parametrize("cls", [SyncOptions, SegmentationParams, InferenceOptions])
def test_every_option_is_documented_with_its_default(cls: type) -> None:
    rows = _section_rows(cls.__name__)
    for f in dataclasses.fields(cls):
        assert f.name in rows, f"docs/config.md does not document {cls.__name__}.{f.name}"
        assert _same(rows[f.name], f.default), (
            f"{cls.__name__}.{f.name}: docs say {rows[f.name]!r}, code has {f.default!r}")
    assert set(rows) == {f.name for f in dataclasses.fields(cls)}, "docs list unknown keys"
