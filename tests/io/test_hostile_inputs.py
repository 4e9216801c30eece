"""Hostile and damaged inputs end as one line ``cgi: error: <file>: ...``, exit 1, no
report written, bounded memory and time.

Most cases are rebuilt in ``tmp_path`` from the sample recordings, so each test says what
was crafted; the files of the shared hostile-input collection (``../shared/hostile_inputs``
beside the repository, or where ``CGI_SHARED`` says) are run as found, skipped when absent.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import zstandard

from cgi_infer.cli.main import main
from cgi_infer.errors import describe, escape_controls, show
from cgi_infer.io.readers import _mcap_fast as fast

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_data"
SHARED = Path(os.environ.get("CGI_SHARED", ROOT.parent / "shared")) / "hostile_inputs"
MAX_RSS_MB = 512


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_error(code: int, err: str, name: str) -> str:
    """Exit 1 and exactly one stderr line, ``cgi: error: `` then the file's name."""
    lines = err.splitlines()
    assert code == 1, err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"cgi: error: {escape_controls(name)}"), err
    assert "Traceback" not in err
    return lines[0]


def infer_fails(path: Path, config: Path, tmp_path: Path,
                capsys: pytest.CaptureFixture[str], *extra: str) -> str:
    """``cgi infer`` of ``path`` ends in one error line naming it, with no report."""
    out = tmp_path / "report.json"
    code, stdout, err = run(["infer", str(path), "--config", str(config), "-q", "-j", "1",
                             "--out", str(out), *extra], capsys)
    line = assert_one_error(code, err, str(path))
    assert not out.exists() and stdout == ""
    assert not list(tmp_path.glob(".report.json.*"))  # no temporary file left either
    return line


# --------------------------------------------------------------------- MCAP crafting
def mcap_copy(tmp_path: Path, name: str = "planar") -> tuple[Path, Path, bytearray]:
    rec = tmp_path / f"{name}.mcap"
    shutil.copy(SAMPLES / f"{name}.mcap", rec)
    cfg = tmp_path / "tool.yaml"
    shutil.copy(SAMPLES / f"{name}.yaml", cfg)
    return rec, cfg, bytearray(rec.read_bytes())


def summary_records(data: bytes) -> list[tuple[int, int]]:
    """(opcode, offset) of the summary section's records."""
    foot = len(data) - len(fast.MAGIC) - 29
    _, sum_start, _ = struct.unpack_from("<QQQ", data, foot + 1)
    assert sum_start, "the sample has a summary section"
    out, pos = [], sum_start
    while pos < foot:
        op, ln = struct.unpack_from("<BQ", data, pos)
        out.append((op, pos))
        pos += 9 + ln
    return out


def first_chunk_index(data: bytes) -> int:
    """Offset of the body of the first chunk index record."""
    return next(pos for op, pos in summary_records(data) if op == fast.OP_CHUNK_INDEX) + 9


def first_message_index(data: bytes) -> int:
    """File offset of the message index record the first chunk index entry points at."""
    body = first_chunk_index(data)
    (offset,) = struct.unpack_from("<Q", data, body + 36 + 2)
    return int(offset)


def test_chunk_index_start_past_the_file(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    rec, cfg, data = mcap_copy(tmp_path)
    struct.pack_into("<Q", data, first_chunk_index(data) + 16, 2**40)  # chunk_start_offset
    rec.write_bytes(data)
    assert "points outside the file" in infer_fails(rec, cfg, tmp_path, capsys)


def test_chunk_index_message_index_offset_past_the_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec, cfg, data = mcap_copy(tmp_path)
    struct.pack_into("<Q", data, first_chunk_index(data) + 36 + 2, 2**40)
    rec.write_bytes(data)
    assert "outside the file" in infer_fails(rec, cfg, tmp_path, capsys)


def test_message_index_array_length_past_the_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec, cfg, data = mcap_copy(tmp_path)
    struct.pack_into("<I", data, first_message_index(data) + 11, 2**32 - 16)
    rec.write_bytes(data)
    assert "past the end" in infer_fails(rec, cfg, tmp_path, capsys)


def test_message_index_entry_offset_2p63(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    rec, cfg, data = mcap_copy(tmp_path)
    struct.pack_into("<Q", data, first_message_index(data) + 15 + 8, 2**63 + 100)
    rec.write_bytes(data)
    assert "of a chunk of" in infer_fails(rec, cfg, tmp_path, capsys)


def test_chunk_length_2p40_has_a_detail(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    """A chunk record whose length claims 2^40 bytes: the message says so (the library
    reader's empty message used to give ``damaged MCAP file: ``)."""
    rec, cfg, data = mcap_copy(tmp_path)
    (chunk_at,) = struct.unpack_from("<Q", data, first_chunk_index(data) + 16)
    struct.pack_into("<Q", data, chunk_at + 1, 2**40)
    rec.write_bytes(data)
    line = infer_fails(rec, cfg, tmp_path, capsys)
    assert not line.rstrip().endswith(":"), line


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _s(text: str) -> bytes:
    raw = text.encode()
    return struct.pack("<I", len(raw)) + raw


def bomb_mcap(path: Path, compressed: bytes, declared: int, compression: str = "zstd") -> None:
    """An MCAP without summary (read by the linear scan): header, one chunk holding
    ``compressed`` that says it expands to ``declared`` bytes, data end, empty footer."""
    header = _record(fast.OP_HEADER, _s("ros2") + _s("hostile-test"))
    chunk = _record(fast.OP_CHUNK, struct.pack("<QQQI", 0, 0, declared, 0) + _s(compression)
                    + struct.pack("<Q", len(compressed)) + compressed)
    end = _record(fast.OP_DATA_END, struct.pack("<I", 0))
    footer = _record(fast.OP_FOOTER, struct.pack("<QQI", 0, 0, 0))
    path.write_bytes(fast.MAGIC + header + chunk + end + footer + fast.MAGIC)


def lying_zstd_frame(content_size: int) -> bytes:
    """A zstd frame header declaring ``content_size`` bytes (single segment, 8-byte
    content size) followed by one raw block of zeros."""
    block = 1000
    return (struct.pack("<IB", 0xFD2FB528, 0xE0) + struct.pack("<Q", content_size)
            + (1 | (block << 3)).to_bytes(3, "little") + bytes(block))


def _cli_in_subprocess(args: list[str]) -> tuple[subprocess.CompletedProcess[str], float, float]:
    """Run ``cgi`` in a child process: (result, seconds, the child's peak RSS in MB)."""
    code = textwrap.dedent("""
        import resource, subprocess, sys, time
        start = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "cgi_infer", *sys.argv[1:]],
                           capture_output=True, text=True)
        took = time.perf_counter() - start
        rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        sys.stdout.write(f"{r.returncode}\\n{took}\\n{rss}\\n")
        sys.stderr.write(r.stderr)
    """)
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                       env=env, timeout=120)
    rc, took, rss = r.stdout.split()
    return subprocess.CompletedProcess(args, int(rc), "", r.stderr), float(took), float(rss)


def assert_bomb_fails_fast(rec: Path, cfg: Path, tmp_path: Path) -> str:
    out = tmp_path / "bomb.json"
    r, took, rss = _cli_in_subprocess(["infer", str(rec), "--config", str(cfg), "-q",
                                       "--out", str(out)])
    line = assert_one_error(r.returncode, r.stderr, str(rec))
    assert rss < MAX_RSS_MB, f"peak RSS {rss:.0f} MB"
    assert took < 30, f"{took:.1f} s"
    assert not out.exists()
    return line


def test_zstd_bomb_lying_chunk_size(tmp_path: Path) -> None:
    """The chunk says 485 KB, its zstd frame declares 4 GiB: refused from the frame
    header, nothing decompressed."""
    rec = tmp_path / "bomb_lie.mcap"
    bomb_mcap(rec, lying_zstd_frame(4 << 30), declared=485_462)
    cfg = tmp_path / "tool.yaml"
    shutil.copy(SAMPLES / "planar.yaml", cfg)
    assert "compression bomb" in assert_bomb_fails_fast(rec, cfg, tmp_path)


def test_zstd_bomb_honest_chunk_size(tmp_path: Path) -> None:
    """The chunk honestly declares 4 GiB: more than any chunk may hold, refused."""
    rec = tmp_path / "bomb_honest.mcap"
    bomb_mcap(rec, lying_zstd_frame(4 << 30), declared=4 << 30)
    cfg = tmp_path / "tool.yaml"
    shutil.copy(SAMPLES / "planar.yaml", cfg)
    assert "MiB a chunk may hold" in assert_bomb_fails_fast(rec, cfg, tmp_path)


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_bomb_without_declared_size_stops_at_the_chunk_size(
        compression: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """64 MiB of zeros in a frame that does not declare its size, in a chunk that says
    1 MiB: decompression stops one byte past 1 MiB."""
    zeros = bytes(64 << 20)
    if compression == "zstd":
        payload = zstandard.ZstdCompressor(write_content_size=False).compress(zeros)
    else:
        import lz4.frame

        payload = lz4.frame.compress(zeros)
    rec = tmp_path / f"bomb_{compression}.mcap"
    bomb_mcap(rec, payload, declared=1 << 20, compression=compression)
    cfg = tmp_path / "tool.yaml"
    shutil.copy(SAMPLES / "planar.yaml", cfg)
    assert "more than 1048576 bytes" in infer_fails(rec, cfg, tmp_path, capsys)


# --------------------------------------------------------------------- CSV crafting
def csv_copy(tmp_path: Path, column: str, value: str, row: int = 300,
             name: str = "eraser_wide.csv") -> tuple[Path, Path]:
    lines = (SAMPLES / "eraser_wide.csv").read_text("utf-8").split("\n")
    header = lines[0].split(",")
    cells = lines[row].split(",")
    cells[header.index(column)] = value
    lines[row] = ",".join(cells)
    rec = tmp_path / name
    rec.write_text("\n".join(lines), "utf-8")
    cfg = tmp_path / "tool.yaml"
    shutil.copy(SAMPLES / "eraser_wide.yaml", cfg)
    return rec, cfg


@pytest.mark.parametrize("stamp", ["1e20", "1e308", "99999999999999999999", "-1e300"])
def test_csv_absurd_stamps(stamp: str, tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    rec, cfg = csv_copy(tmp_path, "t", stamp)
    line = infer_fails(rec, cfg, tmp_path, capsys)
    assert "line 301: column t" in line and "out of range" in line


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_csv_force_1e308_writes_no_infinite_report(
        suffix: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec, cfg = csv_copy(tmp_path, "fx", "1e308")
    out = tmp_path / f"report{suffix}"
    code, _, err = run(["infer", str(rec), "--config", str(cfg), "-q", "-j", "1", "--whole",
                        "--out", str(out)], capsys)
    assert "infinite number" in assert_one_error(code, err, str(rec))
    assert not out.exists()
    code, stdout, err = run(["infer", str(rec), "--config", str(cfg), "-q", "-j", "1",
                             "--whole"], capsys)  # nor on stdout
    assert_one_error(code, err, str(rec))
    assert stdout == ""


def test_csv_position_1e308_names_the_file_and_warns_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """With the outlier rule off the 1e308 position reaches the velocities: the core's
    non-finite error names the file, and numpy's RuntimeWarnings stay off stderr."""
    rec, cfg = csv_copy(tmp_path, "px", "1e308")
    text = cfg.read_text("utf-8").replace("thresholds:", "sync:\n  pose_outliers: false\n"
                                          "thresholds:", 1)
    cfg.write_text(text, "utf-8")
    line = infer_fails(rec, cfg, tmp_path, capsys, "--whole")
    assert "NaN or infinite" in line


def test_csv_position_1e308_is_an_outlier_by_default(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec, cfg = csv_copy(tmp_path, "px", "1e308")
    code, out, err = run(["infer", str(rec), "--config", str(cfg), "-j", "1", "--whole"],
                         capsys)
    assert code == 0, err
    assert "1 pose outliers dropped" in err and "RuntimeWarning" not in err
    json.loads(out)


def test_csv_long_numeric_cell_is_read_alone(tmp_path: Path) -> None:
    """A 60 KB cell holding 0.000...0 no longer widens every cell of the table (3.7 GB
    before): the report is written within the memory bound."""
    rec, cfg = csv_copy(tmp_path, "pz", "0." + "0" * 60_000)
    out = tmp_path / "r.json"
    r, took, rss = _cli_in_subprocess(["infer", str(rec), "--config", str(cfg), "-q",
                                       "--whole", "--out", str(out)])
    assert r.returncode == 0, r.stderr
    assert rss < MAX_RSS_MB and took < 60
    assert out.is_file()


def test_csv_long_text_cell(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec, cfg = csv_copy(tmp_path, "pz", "x" * 60_000)
    line = infer_fails(rec, cfg, tmp_path, capsys)
    assert "line 301: column pz: not a number (a cell of 60000 characters)" in line


# --------------------------------------------------------------------- configs, parsers
def test_deeply_nested_yaml_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "deep.yaml"
    cfg.write_text("tool: x\nthresholds: " + "[" * 1000 + "]" * 1000 + "\n", "utf-8")
    code, _, err = run(["infer", str(SAMPLES / "planar.mcap"), "--config", str(cfg), "-q"],
                       capsys)
    assert "nested too deeply" in assert_one_error(code, err, str(cfg))


def test_ros1_bag_with_a_bad_message_definition(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One byte of the pose type's message definition changed in every connection record
    holding it: the parser's 25-line message becomes one line."""
    data = (SAMPLES / "hinge_ros1.bag").read_bytes()
    assert b"geometry_msgs/Pose pose" in data
    rec = tmp_path / "bad_msgdef.bag"
    rec.write_bytes(data.replace(b"geometry_msgs/Pose pose", b"geometr}_msgs/Pose pose"))
    cfg = tmp_path / "tool.yaml"
    shutil.copy(SAMPLES / "hinge_ros1.yaml", cfg)
    assert "not a readable ros1bag" in infer_fails(rec, cfg, tmp_path, capsys)


def test_describe_is_one_bounded_line() -> None:
    assert describe(MemoryError()) == "out of memory (MemoryError)"
    assert describe(ValueError("")) == "ValueError"
    text = describe(ValueError("line 1\n  line 2\x1b[31m\x00" + "x" * 1000))
    assert "\n" not in text and "\x1b" not in text and len(text) <= 300


# --------------------------------------------------------------------- names, files
def test_control_characters_and_long_names_are_escaped(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = tmp_path / "take\n\x1b[2Jone.mcap"
    shutil.copy(SAMPLES / "planar.mcap", rec)
    cfg = tmp_path / "tool.yaml"
    text = (SAMPLES / "planar.yaml").read_text("utf-8")
    topic = "/mocap/object/pose"
    cfg.write_text(text.replace(topic, "/evil\\n\\e[31m\\0" + "x" * 1_000_000, 1), "utf-8")
    cfg.write_text(cfg.read_text("utf-8").replace("object_pose_topic: /evil",
                                                  'object_pose_topic: "/evil', 1)
                   .replace("x" * 1_000_000, "x" * 1_000_000 + '"', 1), "utf-8")
    code, _, err = run(["infer", str(rec), "--config", str(cfg), "-q"], capsys)
    line = assert_one_error(code, err, str(rec))
    assert "\x1b" not in line and "\x00" not in line
    assert "take\\n\\x1b[2Jone.mcap" in line
    assert len(line) < 2500
    assert show("y" * 1000).endswith("y") and len(show("y" * 1000)) == 200


def test_symlink_to_dev_zero_is_refused(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "tool.yaml"
    shutil.copy(SAMPLES / "planar.yaml", cfg)
    for name in ("zero.mcap", "zero.csv", "zero.bag"):
        rec = tmp_path / name
        rec.symlink_to("/dev/zero")
        assert "character device" in infer_fails(rec, cfg, tmp_path, capsys)


def test_fifo_is_refused_without_blocking(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "tool.yaml"
    shutil.copy(SAMPLES / "planar.yaml", cfg)
    rec = tmp_path / "pipe.mcap"
    os.mkfifo(rec)
    start = time.perf_counter()
    assert "FIFO" in infer_fails(rec, cfg, tmp_path, capsys)
    fifo_cfg = tmp_path / "pipe.yaml"
    os.mkfifo(fifo_cfg)
    code, _, err = run(["infer", str(SAMPLES / "planar.mcap"), "--config", str(fifo_cfg)],
                       capsys)
    assert "FIFO" in assert_one_error(code, err, str(fifo_cfg))
    assert time.perf_counter() - start < 10


# --------------------------------------------------------------------- the shared files
HOSTILE = [
    ("mcap_chunkidx_start_2p40.mcap", "mcap.yaml"),
    ("fuzz_mutants/1196_sabre_demo.mcap", "../../sample_data/sabre_demo.yaml"),
    ("mcap_chunkidx_msgidx_off_2p40.mcap", "mcap.yaml"),
    ("mcap_msgidx_arraylen_2p32m16.mcap", "mcap.yaml"),
    ("mcap_msgidx_offset_2p63.mcap", "mcap.yaml"),
    ("mcap_nocomp_msg_reclen_2p63.mcap", "mcap.yaml"),
    ("mcap_wrench_topic_no_messages.mcap", "mcap.yaml"),
    ("csv_t_20digits.csv", "csv.yaml"),
    ("csv_t_1e20.csv", "csv.yaml"),
    ("csv_t_1e308.csv", "csv.yaml"),
    ("csv_fx_1e308.csv", "csv.yaml"),
    ("csv_longcell_60k_x.csv", "csv.yaml"),
    ("bag_bad_msgdef.bag", "bag.yaml"),
    ("ros2_bad_metadata", "ros2.yaml"),
]
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason=f"{SHARED} not found")


def _shared_config(name: str) -> Path:
    return SAMPLES / Path(name).name if name.startswith("../") else SHARED / name


@needs_shared
@pytest.mark.parametrize(("name", "config"), HOSTILE)
def test_shared_hostile_file(name: str, config: str, tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    infer_fails(SHARED / name, _shared_config(config), tmp_path, capsys)


@needs_shared
def test_shared_deep_yaml(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = SHARED / "y_nested_list_1000.yaml"
    code, _, err = run(["infer", str(SAMPLES / "planar.mcap"), "--config", str(cfg), "-q"],
                       capsys)
    assert_one_error(code, err, str(cfg))


@needs_shared
@pytest.mark.parametrize("name", ["csv_px_1e308.csv", "fuzz_mutants/ros2_0225/demo"])
def test_shared_files_now_read_cleanly(name: str, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    """These two errored without naming the file; today the outlier and invalid-message
    rules drop the damaged samples with a warning and a finite report is written."""
    config = SHARED / ("csv.yaml" if name.endswith(".csv") else "ros2.yaml")
    out = tmp_path / "r.json"
    code, _, err = run(["infer", str(SHARED / name), "--config", str(config), "-j", "1",
                        "--whole", "--out", str(out)], capsys)
    if code == 1:
        assert_one_error(code, err, str(SHARED / name))
    else:
        assert code == 0 and "warning" in err and "RuntimeWarning" not in err
        json.loads(out.read_text("utf-8"))


@needs_shared
def test_shared_long_numeric_cell(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    r, took, rss = _cli_in_subprocess(["infer", str(SHARED / "csv_longcell_60k.csv"),
                                       "--config", str(SHARED / "csv.yaml"), "-q", "--whole",
                                       "--out", str(out)])
    assert r.returncode == 0, r.stderr
    assert rss < MAX_RSS_MB and took < 60


@needs_shared
@pytest.mark.parametrize("name", ["bomb4g_lie_small.mcap", "bomb4g_honest_nosummary.mcap"])
def test_shared_zstd_bombs(name: str, tmp_path: Path) -> None:
    assert_bomb_fails_fast(SHARED / name, SHARED / "mcap.yaml", tmp_path)
