"""Start-up of the ``cgi`` console script: ``--version`` and ``--help`` answer without
importing the library (numpy, scipy), ``-h`` is ``--help``, the light copies of the
library's constants that the command modules use agree with the originals, and numpy's
BLAS runs on one thread.

The start-up time (target < 0.3 s wall) is a benchmark figure, not a test:
``benchmarks/bench_pipeline.py --only startup`` prints it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cgi_infer.cli.main import main

SRC = Path(__file__).resolve().parents[2] / "src"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    return env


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


_BLAS_PROBE = (
    "import os, sys\n"
    "from cgi_infer.cli.main import BLAS_THREAD_VARIABLES, one_blas_thread\n"
    "if sys.argv[1] == 'numpy-first':\n"
    "    import numpy\n"
    "one_blas_thread()\n"
    "print(','.join(os.environ.get(k, '-') for k in BLAS_THREAD_VARIABLES))\n"
)


@pytest.mark.parametrize(("preset", "order", "expected"), [
    ({}, "cgi-first", "1,1,1"),
    ({"OPENBLAS_NUM_THREADS": "4"}, "cgi-first", "4,1,1"),  # the user's choice stands
    ({}, "numpy-first", "-,-,-"),  # too late: numpy has loaded its BLAS
])
def test_one_blas_thread_unless_told_otherwise(preset: dict[str, str], order: str,
                                               expected: str) -> None:
    env = {k: v for k, v in _env().items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env.update(preset)
    done = subprocess.run([sys.executable, "-c", _BLAS_PROBE, order], env=env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == expected


def test_the_console_script_sets_one_blas_thread_before_numpy_loads() -> None:
    """In a fresh interpreter the console script sets one BLAS thread before the command
    modules (which load numpy) are imported."""
    probe = ("import os, sys\n"
             "from cgi_infer.cli import main as m\n"
             "real = m._register\n"
             "def spy():\n"
             "    import numpy  # noqa: F401  (the commands load it)\n"
             "    print('blas', os.environ.get('OPENBLAS_NUM_THREADS'))\n"
             "    return real()\n"
             "m._register = spy\n"
             "sys.exit(m.main(['--help']))\n")
    env = {k: v for k, v in _env().items() if k != "OPENBLAS_NUM_THREADS"}
    done = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "blas 1" in done.stdout
