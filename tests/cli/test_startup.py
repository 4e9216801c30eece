"""Start-up of the ``cgi`` console script: ``--version`` and ``--help`` answer without
importing the library (numpy, scipy), ``-h`` is ``--help``, and the light copies of the
library's constants that the command modules use agree with the originals.

The target is < 0.3 s wall; the test allows 0.5 s (shared, noisy machines) and
``benchmarks/bench_pipeline.py`` prints the figures."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cgi_infer.cli.main import main

SRC = Path(__file__).resolve().parents[2] / "src"
ENTRY = "import sys; from cgi_infer.cli.main import main; sys.exit(main(sys.argv[1:]))"
LIMIT_S = 0.5


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def best_of(args: list[str], n: int = 3) -> float:
    """The fastest of ``n`` runs of ``cgi ARGS`` in a fresh interpreter (wall, s)."""
    best = float("inf")
    for _ in range(n):
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-c", ENTRY, *args], env=_env(),
                              capture_output=True, text=True, timeout=60)
        best = min(best, time.perf_counter() - t0)
        assert done.returncode == 0, done.stderr
    return best


@pytest.mark.parametrize("args", [["--version"], ["--help"], ["-h"]])
def test_start_up_is_quick(args: list[str]) -> None:
    elapsed = best_of(args)
    assert elapsed < LIMIT_S, f"cgi {' '.join(args)} took {elapsed:.2f} s (target 0.3 s)"


def test_building_the_app_imports_no_library() -> None:
    code = ("import sys; from cgi_infer.cli.main import _register; _register(); "
            "heavy = [m for m in ('numpy', 'scipy', 'yaml', 'cgi_infer.api', 'cgi_infer.batch',"
            " 'cgi_infer.io.config', 'cgi_infer.io.readers') if m in sys.modules]; "
            "print(','.join(heavy))")
    done = subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "", f"imported at start-up: {done.stdout.strip()}"


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from cgi_infer import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"cgi {__version__}\n"


@pytest.mark.parametrize("command", [[], ["infer"], ["batch"], ["eval"], ["inspect"],
                                     ["simulate"], ["plot"], ["calibrate"]])
def test_dash_h_is_help(command: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*command, "--help"]) == 0
    long = capsys.readouterr().out
    assert main([*command, "-h"]) == 0
    short = capsys.readouterr().out
    assert short == long and "Usage" in short


def test_light_constants_agree_with_the_library() -> None:
    from cgi_infer.cli import choices
    from cgi_infer.core.constraint_types import CONSTRAINT_TYPES
    from cgi_infer.core.sim import CONSTRAINT_TYPES as SIM_TYPES
    from cgi_infer.core.sim.demonstration import TOOLS
    from cgi_infer.io.config import BUILTIN_CONFIGS, canonical_tool_name
    from cgi_infer.io.demonstrations import RECORDING_FORMATS
    from cgi_infer.io.evaluation import OUTPUT_SUFFIXES
    from cgi_infer.io.report import REPORT_FORMATS

    assert choices.CONSTRAINT_TYPES == CONSTRAINT_TYPES == tuple(SIM_TYPES)
    assert choices.SIM_TOOLS == TOOLS
    assert choices.RECORDING_FORMATS == RECORDING_FORMATS
    assert choices.REPORT_FORMATS == REPORT_FORMATS
    assert choices.EVAL_OUTPUT_SUFFIXES == OUTPUT_SUFFIXES
    from cgi_infer.cli.simulate import _TOOL_ALIASES

    for alias, name in _TOOL_ALIASES.items():
        assert alias in BUILTIN_CONFIGS and canonical_tool_name(alias) == name
