"""Fixtures shared by the CLI tests."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from cgi_infer.cli.main import main
from tests.plot.test_figures import write_short_demo


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(recording, report): a short simulated recording and ``cgi infer``'s report of it."""
    folder = tmp_path_factory.mktemp("clidemo")
    recording = write_short_demo(folder, stem="take")
    report = folder / "take.json"
    assert main(["infer", str(recording), "--out", str(report), "--quiet"]) == 0
    return recording, report


def digest(path: Path) -> str:
    """SHA-256 of a file's bytes (inputs must stay untouched)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()
