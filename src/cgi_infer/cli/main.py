"""The ``cgi`` console script: a thin typer layer over the library.

Each command lives in its own module and is registered on :data:`app` here.
Errors derived from :class:`cgi_infer.errors.CgiError` become a one-line message on
stderr and exit code 1 (CONTRACT section 4); usage errors exit 2.
"""

from __future__ import annotations

import sys

import typer

from cgi_infer import __version__
from cgi_infer.errors import CgiError

app = typer.Typer(
    name="cgi",
    help="Infer geometric constraints (hinges, drawers, collars, pen on paper, ...) "
    "from recorded human demonstrations.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"cgi {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Print the version."
    ),
) -> None:
    """cgi: constraint inference from demonstrations."""


def _register() -> None:
    # Command modules register themselves on `app` when imported.
    from cgi_infer.cli import commands  # noqa: F401


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    _register()
    try:
        app(args=argv, prog_name="cgi")
    except SystemExit as ex:  # typer's standalone mode: help, usage errors (2), typer.Exit
        code = ex.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    except CgiError as err:
        print(f"cgi: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("cgi: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
