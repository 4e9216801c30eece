"""Seeded mutation fuzzing of the sample recordings: bytes flipped, the file truncated,
8-byte fields overwritten with extreme values, CSV cells replaced by absurd text.

Every mutant must end cleanly: exit 0 with a finite report on disk, or exit 1 with one
line ``cgi: error: <file>: ...`` on stderr and no report; never an exception out of
``main`` (which would be a traceback on the command line). The CLI runs in-process on real
files; each recording is inferred on one short window so inference does not dominate.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from cgi_infer.cli.main import main

SAMPLES = Path(__file__).resolve().parents[2] / "sample_data"
MUTANTS = 200
EXTREMES = [2**63, 2**63 - 1, 2**64 - 1, 2**40, 2**32 - 16, 2**32, 0]
CSV_CELLS = ["1e308", "-1e308", "nan", "inf", "9" * 20, "1e20", "", "-", "0x1p3", "1e-400",
             "0." + "0" * 5000, "1,2"]


def _finite(value: object) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(_finite(v) for v in value)
    return True


def _mutate_bytes(data: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(data)
    kind = int(rng.integers(4))
    n = len(b)
    # Half of the positions near the ends: headers, summaries, indexes, footers live there.
    def pos() -> int:
        if rng.random() < 0.5:
            return int(rng.integers(n))
        edge = int(rng.integers(min(4096, n)))
        return edge if rng.random() < 0.5 else n - 1 - edge

    if kind == 0:  # flip a few bytes
        for _ in range(int(rng.integers(1, 17))):
            b[pos()] ^= int(rng.integers(1, 256))
    elif kind == 1:  # truncate
        del b[int(rng.integers(1, n)):]
    elif kind == 2:  # an extreme 8-byte or 4-byte field
        value = EXTREMES[int(rng.integers(len(EXTREMES)))]
        at = min(pos(), n - 8)
        width = 8 if rng.random() < 0.6 else 4
        b[at:at + width] = (value % (1 << (8 * width))).to_bytes(width, "little")
    else:  # a run of bytes overwritten
        at = pos()
        length = int(rng.integers(1, 64))
        b[at:at + length] = bytes(rng.integers(0, 256, min(length, n - at), dtype=np.uint8))
    return bytes(b)


def _mutate_csv(text: str, rng: np.random.Generator) -> bytes:
    if rng.random() < 0.5:
        return _mutate_bytes(text.encode(), rng)
    lines = text.split("\n")
    for _ in range(int(rng.integers(1, 4))):
        i = int(rng.integers(len(lines)))
        cells = lines[i].split(",")
        cells[int(rng.integers(len(cells)))] = CSV_CELLS[int(rng.integers(len(CSV_CELLS)))]
        lines[i] = ",".join(cells)
    return "\n".join(lines).encode()


def _check(path: Path, config: Path, window: str, capsys: pytest.CaptureFixture[str],
           label: str) -> str:
    out = path.with_name("report.json")
    out.unlink(missing_ok=True)
    code = main(["infer", str(path), "--config", str(config), "--window", window, "-q",
                 "-j", "1", "--out", str(out)])
    _, err = capsys.readouterr()
    lines = err.splitlines()
    if code == 0:
        assert out.is_file(), label
        assert _finite(json.loads(out.read_text("utf-8"))), label
        return "ok"
    assert code == 1, (label, code, err)
    assert len(lines) == 1 and lines[0].startswith("cgi: error: "), (label, err)
    assert path.name in lines[0], (label, err)
    assert not out.exists(), label
    return "error"


@pytest.mark.parametrize(("sample", "window"), [
    ("planar.mcap", "+1:+1.4"),
    ("hinge_ros1.bag", "+1:+1.4"),
    ("eraser_wide.csv", "+1:+1.4"),
])
def test_mutants_end_cleanly(sample: str, window: str, tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    source = SAMPLES / sample
    config = tmp_path / "config.yaml"
    shutil.copy(source.with_suffix(".yaml"), config)
    rng = np.random.default_rng(int(os.environ.get("CGI_FUZZ_SEED", "20261214")))
    data = source.read_bytes()
    if sample.endswith(".csv"):  # 3 s of the recording: the window is all inference sees
        data = "\n".join(data.decode().split("\n")[:300]).encode() + b"\n"
    path = tmp_path / f"mutant{source.suffix}"
    path.write_bytes(data)
    assert _check(path, config, window, capsys, "unmutated") == "ok"
    outcomes = []
    for k in range(MUTANTS):
        mutant = (_mutate_csv(data.decode(), rng) if sample.endswith(".csv")
                  else _mutate_bytes(data, rng))
        path.write_bytes(mutant)
        outcomes.append(_check(path, config, window, capsys, f"{sample} mutant {k}"))
    assert "error" in outcomes  # the mutations do reach the readers' checks
