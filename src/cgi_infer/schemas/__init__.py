"""JSON Schemas of cgi's output files, shipped as package data.

``report_schema()`` is the JSON Schema (draft 2020-12) of the report ``cgi infer`` writes
(``schema_version`` 1; ``docs/format.md`` describes every field and its unit)::

    import jsonschema
    from cgi_infer.schemas import report_schema

    jsonschema.validate(report, report_schema())
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

#: The report schema's file name inside this package.
REPORT_SCHEMA = "report.schema.json"


@cache
def _text(name: str) -> str:
    return resources.files(__name__).joinpath(name).read_text(encoding="utf-8")


def report_schema() -> dict[str, Any]:
    """The report's JSON Schema as a fresh dict (callers may change it)."""
    schema: dict[str, Any] = json.loads(_text(REPORT_SCHEMA))
    return schema
