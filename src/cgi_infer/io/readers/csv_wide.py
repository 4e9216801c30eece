"""The wide CSV of ``docs/format.md``: already synchronised object samples.

Header ``t,px,py,pz,qx,qy,qz,qw`` plus, optionally, all six of ``fx,fy,fz,mx,my,mz``
(columns in any order, other columns ignored). ``t`` is seconds; it becomes int64 ns by
exact decimal parsing of the text (rounded to the nearest ns, never truncated; exponent
notation goes through float64 and ``rint``). The pose comes back under key ``"object"``
whatever source is asked, the wrench (if any) as a WrenchStream under key ``"object"``
with ``object_frame_wrench = True`` (world axes, about the object origin).
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cgi_infer.core.arrays import IntArray
from cgi_infer.errors import describe, show
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.readers._base import check_path
from cgi_infer.io.streams import PoseSource, PoseStream, RecordingStreams, TopicInfo
from cgi_infer.io.streams import WrenchStream as _Wrench

POSE_COLUMNS = ("px", "py", "pz", "qx", "qy", "qz", "qw")
WRENCH_COLUMNS = ("fx", "fy", "fz", "mx", "my", "mz")
OBJECT = "object"
WIDE_MSGTYPE = "cgi/WideCsvSample"


#: The largest |stamp| in seconds: int64 nanoseconds end at 9.22e9 s (year 2262).
MAX_STAMP_S = 9_223_372_035
#: The longest cell read as a number or a stamp (longer ones are not numbers).
MAX_NUMBER_CHARS = 100


class StampError(ValueError):
    """A stamp that cannot be int64 nanoseconds; ``row`` is its data row (from 0)."""

    def __init__(self, row: int, text: str, why: str) -> None:
        super().__init__(f"row {row}: {text!r}: {why}")
        self.row, self.text, self.why = row, text, why


def seconds_text_to_ns(text: np.ndarray[Any, Any]) -> IntArray:
    """Decimal seconds (array of str) -> int64 ns, rounded half away from zero.

    Plain decimals are parsed exactly; values in exponent notation go through float64.
    Raises :class:`StampError` for a stamp beyond +-:data:`MAX_STAMP_S` seconds (or not
    finite), ``ValueError`` for text that is not a decimal number.
    """
    s = np.char.strip(np.asarray(text, dtype=str)).reshape(-1)
    out = np.zeros(s.shape[0], dtype=np.int64)
    if s.shape[0] == 0:
        return out
    out_of_range = f"out of range (stamps lie within +-{MAX_STAMP_S:.3g} s)"
    has_exp = np.char.find(np.char.lower(s), "e") >= 0
    if bool(np.any(has_exp)):
        seconds = s[has_exp].astype(np.float64)
        bad = ~(np.abs(seconds) <= MAX_STAMP_S)  # also NaN
        if bool(np.any(bad)):
            row = int(np.flatnonzero(has_exp)[np.argmax(bad)])
            raise StampError(row, str(s[row]), out_of_range)
        out[has_exp] = np.rint(seconds * 1e9).astype(np.int64)
    plain = s[~has_exp]
    if plain.shape[0]:
        neg = np.char.startswith(plain, "-")
        parts = np.char.partition(np.char.lstrip(plain, "+-"), ".")
        ip_text, fp_text = parts[..., 0], parts[..., 2]
        ip_text = np.where(np.char.str_len(ip_text) > 0, ip_text, "0")
        if not bool(np.all(np.char.isdigit(ip_text))):
            raise ValueError("not a decimal number")
        # Compared as text first: 20 digits would overflow the int64 conversion itself.
        long = np.char.str_len(np.char.lstrip(ip_text, "0")) > len(str(MAX_STAMP_S))
        ip = np.where(long, "0", ip_text).astype(np.int64)
        bad = long | (ip > MAX_STAMP_S)
        if bool(np.any(bad)):
            row = int(np.flatnonzero(~has_exp)[np.argmax(bad)])
            raise StampError(row, str(s[row]), out_of_range)
        fp10 = np.char.ljust(fp_text, 10, "0").astype("U10")  # first 10 fraction digits
        digits = fp10.view("U1").reshape(-1, 10)
        if not bool(np.all(np.char.isdigit(digits))):
            raise ValueError("not a decimal number")
        d = digits.astype(np.int64)
        frac = d[:, :9] @ (10 ** np.arange(8, -1, -1, dtype=np.int64))
        ns = ip * 1_000_000_000 + frac + (d[:, 9] >= 5)
        out[~has_exp] = np.where(neg, -ns, ns)
    return out


def read_csv_table(path: Path) -> tuple[list[str], np.ndarray[Any, Any]]:
    """Header and the data rows of a comma-separated file: a 2-D array of the cells
    (``str`` objects, so one long cell does not widen every cell; columns are taken as
    text with :func:`text_column`)."""
    check_path(path, directory=False)
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise RecordingError(f"{path}: cannot read CSV: {describe(err)}") from err
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if not rows:
        raise RecordingError(f"{path}: empty CSV, no header")
    header = [h.strip() for h in rows[0]]
    width = len(header)
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != width:
            raise RecordingError(f"{path}: line {i}: {len(r)} fields, header has {width}")
    table = np.empty((len(rows) - 1, width), dtype=object)
    for i, r in enumerate(rows[1:]):
        table[i] = r
    return header, table


def text_column(path: Path, header: list[str], table: np.ndarray[Any, Any], name: str,
                limit: int = MAX_NUMBER_CHARS) -> np.ndarray[Any, Any]:
    """Column ``name`` as a fixed-width str array of at most ``limit`` characters a
    cell: a longer cell (``0.000...0`` with 60,000 zeros) is replaced by the shortest text
    of its float value, so one cell cannot widen the whole array; a long cell that is not
    a number raises :class:`RecordingError` naming its line."""
    col = table[:, header.index(name)]
    if col.shape[0]:
        lengths = np.fromiter((len(c) for c in col), dtype=np.int64, count=col.shape[0])
        long = np.flatnonzero(lengths > limit)
        if long.size:
            col = col.copy()
            for i in long.tolist():
                try:
                    col[i] = repr(float(col[i]))
                except ValueError as err:
                    raise RecordingError(
                        f"{show(path)}: line {i + 2}: column {show(name)}: not a number "
                        f"(a cell of {int(lengths[i])} characters)") from err
    return col.astype(str)


def stamp_column(path: Path, header: list[str], table: np.ndarray[Any, Any],
                 name: str) -> IntArray:
    """Column ``name`` (decimal seconds) as int64 ns; bad stamps name their line."""
    try:
        return seconds_text_to_ns(text_column(path, header, table, name))
    except StampError as err:
        raise RecordingError(f"{show(path)}: line {err.row + 2}: column {show(name)}: "
                             f"{show(err.text, 40)} s is {err.why}") from err
    except ValueError as err:
        raise RecordingError(f"{show(path)}: column {show(name)}: not a time in seconds"
                             ) from err


def float_columns(path: Path, header: list[str], table: np.ndarray[Any, Any],
                  names: Sequence[str]) -> np.ndarray[Any, np.dtype[np.float64]]:
    """The named columns as float64 (n, len(names)); a bad value names its line."""
    sub = np.stack([text_column(path, header, table, c) for c in names], axis=1) if (
        table.shape[0]) else np.zeros((0, len(names)), dtype=str)
    try:
        return sub.astype(np.float64)
    except ValueError:
        for i, row in enumerate(sub, start=2):
            for name, v in zip(names, row, strict=True):
                try:
                    float(v)
                except ValueError as err:
                    raise RecordingError(
                        f"{path}: line {i}: column {name}: not a number: {v!r}"
                    ) from err
        raise


class WideCsvReader:
    """Reader of the wide CSV (one file)."""

    format = "csv"

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        check_path(self.path)
        self._table: tuple[list[str], np.ndarray[Any, Any]] | None = None

    def _load(self) -> tuple[list[str], np.ndarray[Any, Any]]:
        if self._table is None:
            header, table = read_csv_table(self.path)
            missing = [c for c in ("t", *POSE_COLUMNS) if c not in header]
            if missing:
                raise RecordingError(
                    f"{self.path}: not a wide CSV: missing column(s) {', '.join(missing)}"
                )
            some = [c for c in WRENCH_COLUMNS if c in header]
            if some and len(some) != len(WRENCH_COLUMNS):
                lack = [c for c in WRENCH_COLUMNS if c not in header]
                raise RecordingError(f"{self.path}: wrench column(s) {', '.join(lack)} missing")
            self._table = (header, table)
        return self._table

    def topics(self) -> dict[str, TopicInfo]:
        _header, table = self._load()
        return {OBJECT: TopicInfo(OBJECT, WIDE_MSGTYPE, int(table.shape[0]))}

    def read(self, poses: Sequence[PoseSource], wrenches: Sequence[str]) -> RecordingStreams:
        """The object pose (and wrench, when present) whatever is asked."""
        header, table = self._load()
        t_ns = stamp_column(self.path, header, table, "t")
        pose = float_columns(self.path, header, table, POSE_COLUMNS)
        out = RecordingStreams(str(self.path), self.format, self.topics(),
                               object_frame_wrench=True)
        out.poses[OBJECT] = PoseStream(OBJECT, t_ns, pose[:, :3].copy(), pose[:, 3:].copy(),
                                       frame_id="world")
        if WRENCH_COLUMNS[0] in header:
            w = float_columns(self.path, header, table, WRENCH_COLUMNS)
            out.wrenches[OBJECT] = _Wrench(OBJECT, t_ns.copy(), w[:, :3].copy(),
                                           w[:, 3:].copy(), frame_id="world")
        return out
