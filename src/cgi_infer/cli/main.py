"""The ``cgi`` console script: a thin typer layer over the library.

Each command lives in its own module and is registered on the typer app
(:mod:`cgi_infer.cli.app`, also reachable as ``cgi_infer.cli.main.app``). Errors derived
from :class:`cgi_infer.errors.CgiError` become a one-line message on stderr and exit
code 1 (``docs/format.md``, "Exit codes"); usage errors exit 2; Ctrl-C exits 130 with one line.

This module imports nothing heavy at import time: the console script imports it before
:func:`main` runs, and a Ctrl-C during a slow import would otherwise end in a traceback.
"""

from __future__ import annotations

import sys

TYPE_CHECKING = False
if TYPE_CHECKING:
    from typing import Any


def _register() -> Any:
    # Command modules register themselves on `app` when imported.
    from cgi_infer.cli import commands  # noqa: F401
    from cgi_infer.cli.app import app

    return app


def __getattr__(name: str) -> Any:
    if name == "app":
        return _register()
    raise AttributeError(f"module 'cgi_infer.cli.main' has no attribute {name!r}")


def error_line(message: object) -> str:
    """``cgi: error: <message>`` as one printable line of bounded length."""
    from cgi_infer.errors import one_line

    return f"cgi: error: {one_line(str(message))}"


#: Thread-count variables of the BLAS libraries numpy may load.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """Run numpy's BLAS on one thread in this process (and the workers it forks), unless
    the environment already says otherwise or numpy is loaded (too late to change).

    cgi's matrices are small (a segment's normal equations are 10 x 10, its per-sample
    solves 6 x 6); a BLAS thread per core only contends with the other processes of
    ``--jobs`` and ``cgi batch``, which parallelise over segments and recordings. On this
    2-core machine under load one thread made a segment's inference 1.5-1.7 times faster
    (``benchmarks/bench_core.py``).
    """
    import os

    if "numpy" in sys.modules:
        return
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")


def _run(argv: list[str] | None) -> int:
    import warnings

    one_blas_thread()
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--version"]:  # answered before typer and the commands are imported
        from cgi_infer import __version__

        print(f"cgi {__version__}")
        return 0

    from cgi_infer.errors import CgiError

    app = _register()
    with warnings.catch_warnings():
        # numpy's overflow / invalid-value warnings on absurd input are not for the
        # user: the data checks turn such input into one error line naming the file.
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            app(args=argv, prog_name="cgi")
        except SystemExit as ex:  # typer's standalone mode: help, usage errors (2), Exit
            code = ex.code
            return code if isinstance(code, int) else (0 if code is None else 1)
        except CgiError as err:
            print(error_line(err), file=sys.stderr)
            return 1
        except MemoryError:
            print(error_line("out of memory (the input is too large for this machine)"),
                  file=sys.stderr)
            return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    try:
        code = _run(argv)
    except KeyboardInterrupt:
        print("cgi: interrupted", file=sys.stderr)
        code = 130
    if argv is None:  # the program itself: a Ctrl-C now must not replace its exit code
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
